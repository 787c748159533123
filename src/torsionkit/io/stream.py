"""Streamed reading of trajectories: topologies, chunks of frames, concatenated inputs.

PDB files go through the line-checking reader of :mod:`torsionkit.io.pdb`;
other formats through ``mdtraj.iterload``. Every chunk is checked for
non-finite coordinates, and the atom count of XTC and DCD files is read from
their header before any frame is, so a mismatch with the topology is an
error naming both counts, not a failed allocation.
"""

from __future__ import annotations

import contextlib
import os
import re
import struct
import sys
import warnings
from collections.abc import Iterator, Sequence
from dataclasses import dataclass

import mdtraj as md
import numpy as np

from torsionkit import config
from torsionkit._validation import as_count, describe
from torsionkit.errors import FileFormatError, InputError, InputTypeError, TorsionkitError
from torsionkit.io import mdtraj_compat as compat
from torsionkit.io.formats import (
    PDB_EXTS,
    check_input_format,
    check_output_format,  # named here too: callers from before the split import it from here
    check_topology_format,
)
from torsionkit.io.pdb import iter_pdb, pdb_topology

__all__ = [
    "Resolved",
    "as_topology",
    "check_finite",
    "check_output_format",
    "describe_atom",
    "iter_chunks",
    "iter_frames",
    "load_topology",
    "open_input",
    "parse_frames",
    "resolve_inputs",
]


def describe_atom(topology: md.Topology, index: int) -> str:
    """``"12 (CA, ALA2)"``: index, name and residue of an atom, for messages."""
    atom = topology.atom(int(index))
    return f"{index} ({atom.name}, {atom.residue})"


def _read_topology(path: str, name: str) -> md.Topology:
    """``mdtraj.load_topology`` of a file whose format holds one (checked by the caller)."""
    if compat.extension(path) in PDB_EXTS:
        return pdb_topology(path)
    try:
        with warnings.catch_warnings(), _quiet_fd(1), _quiet_fd(2):
            warnings.simplefilter("ignore")
            return md.load_topology(path)
    except (MemoryError, RecursionError):
        raise
    except ImportError as exc:
        raise _missing_package(path, name, exc) from None
    except Exception as exc:  # mdtraj's readers raise assorted types on a bad file
        text = str(exc).strip()
        raise FileFormatError(
            f"{name} {path!r}: cannot read its topology, the file looks truncated or "
            f"corrupt ({type(exc).__name__}: {text.splitlines()[0] if text else 'no message'})"
        ) from exc


def _missing_package(path: str, name: str, exc: ImportError):
    from torsionkit.errors import MissingExtraError

    # mdtraj's delayed imports raise a banner that ends "# pip install X".
    found = re.search(r"pip install (\w+)", str(exc))
    module = getattr(exc, "name", None) or (found.group(1) if found else "a missing package")
    install = f"pip install {module}"
    if module == "tables" or "PyTables" in str(exc):
        module, install = "tables (PyTables)", "pip install 'torsionkit[hdf5]'"
    return MissingExtraError(
        f"{name} {path!r}: mdtraj reads {compat.extension(path)} files with {module}, which "
        f"is not installed ({install})"
    )


def load_topology(path: str | os.PathLike, top=None, name: str = "input") -> md.Topology:
    """The topology of an input: its own if its format has one, else `top`'s.

    Parameters
    ----------
    path : path-like
        A trajectory in any format mdtraj reads.
    top : path, mdtraj.Topology or mdtraj.Trajectory, optional
        Topology for formats without one: any file ``mdtraj.load_topology``
        reads (PSF, prmtop/parm7, GRO, MOL2, PDB, mmCIF, HDF5, ...).
    name : str
        What to call `path` in messages.

    Raises
    ------
    FileNotFoundError, ValueError
        If a file is missing or unreadable, `path` needs a topology and
        `top` is None, or `path` has its own and `top` has another atom count.
    """
    path = os.fspath(path)
    ext = check_input_format(path, name)
    if ext in compat.topology_extensions():
        own = _read_topology(path, name)
        # The file's own topology is used; a `top` of other atoms is a mistake
        # to say, not to ignore.
        other = None if top is None else as_topology(top)
        if other is not None and other.n_atoms != own.n_atoms:
            what = repr(os.fspath(top)) if isinstance(top, (str, os.PathLike)) else "given"
            raise InputError(
                f"top {what} has {other.n_atoms} atoms but {name} {path!r} has "
                f"{own.n_atoms} (and a topology of its own, which is used)"
            )
        return own
    if top is None:
        raise InputError(f"{name} {path!r} holds no topology: give one with top= (--top)")
    return as_topology(top)


def as_topology(top, name: str = "top") -> md.Topology:
    """A topology from a path (any format ``mdtraj.load_topology`` reads), Topology or Trajectory.

    Raises
    ------
    FileNotFoundError, ValueError, TypeError
        For a missing or unreadable file, or another type.
    """
    if isinstance(top, md.Trajectory):
        return top.topology
    if isinstance(top, md.Topology):
        return top
    if not isinstance(top, (str, os.PathLike)):
        raise InputTypeError(f"{name} must be a path or an mdtraj Topology, got {describe(top)}")
    path = os.fspath(top)
    check_topology_format(path, name)
    return _read_topology(path, name)


def open_input(path, top=None, name: str = "input") -> tuple[md.Topology, str]:
    """Validate an input file and return (topology, extension)."""
    topology = load_topology(path, top, name)
    return topology, compat.extension(path)


# ---------------------------------------------------------------- chunks


def iter_chunks(path, topology: md.Topology, chunk: int) -> Iterator[md.Trajectory]:
    """Frames of `path` in chunks of at most `chunk`, with `topology`.

    Raises
    ------
    PDBFormatError
        For a truncated or malformed PDB line (names the line).
    ValueError
        If the file's atom count differs from the topology's.
    """
    path = os.fspath(path)
    ext = compat.extension(path)
    if ext in PDB_EXTS:
        for traj in iter_pdb(path, chunk):
            if traj.n_atoms != topology.n_atoms:
                raise InputError(
                    f"{path} has {traj.n_atoms} atoms, the topology has {topology.n_atoms}"
                )
            yield traj
        return
    kwargs = {} if ext in compat.topology_extensions() else {"top": topology}
    # mdtraj's readers allocate `chunk` frames up front: never more than memory for
    # READ_CHUNK_BYTES (a --chunk of 1e12 frames would ask for petabytes)
    chunk = min(chunk, max(1, config.READ_CHUNK_BYTES // (12 * max(1, topology.n_atoms))))
    n_file = _header_atoms(path, ext)
    if n_file is not None and n_file != topology.n_atoms:
        raise InputError(
            f"{path} has {n_file} atoms per frame, the topology has {topology.n_atoms}"
        )
    offset = 0
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            # C readers print on their own: xdrfile "(xdrfile error) ..." on a
            # cut XTC/TRR (stderr), the DCD plugin "dcdplugin) ..." (stdout).
            with _quiet_fd(1), _quiet_fd(2):
                chunks = md.iterload(path, chunk=chunk, **kwargs)
            while True:
                with _quiet_fd(1), _quiet_fd(2):
                    traj = next(chunks, None)
                if traj is None:
                    return
                check_finite(traj.xyz, path, offset, topology)
                offset += traj.n_frames
                yield traj
    except ValueError as exc:
        text = str(exc)
        if "must be shape" in text or "n_atoms" in text or "atoms" in text:
            n_file = _atoms_in_file(path)
            raise InputError(
                f"{path} has {n_file if n_file is not None else 'a different number of'} atoms "
                f"per frame, the topology has {topology.n_atoms}"
            ) from exc
        raise InputError(f"{path}: {text.splitlines()[0] if text else 'unreadable'}") from exc
    except (MemoryError, RecursionError, TorsionkitError):
        raise
    except ImportError as exc:
        raise _missing_package(path, "input", exc) from None
    except Exception as exc:
        # mdtraj's readers fail on a cut or corrupt file with RuntimeError
        # (XTC, TRR), bare Exception (GRO) and others: name the file instead.
        text = str(exc).strip()
        raise InputError(
            f"{path}: cannot read the frames, the file looks truncated or corrupt "
            f"({type(exc).__name__}: {text.splitlines()[0] if text else 'no message'})"
        ) from exc


def check_finite(xyz: np.ndarray, path: str, first_frame: int, topology: md.Topology) -> None:
    """Raise naming the first frame and atom whose coordinates are NaN or infinite."""
    finite = np.isfinite(xyz)
    if finite.all():
        return
    frame, atom = (int(v) for v in np.argwhere(~finite.all(axis=2))[0])
    raise FileFormatError(
        f"{path}, frame {first_frame + frame}: atom {describe_atom(topology, atom)} has "
        f"non-finite coordinates {xyz[frame, atom].tolist()}"
    )


@contextlib.contextmanager
def _quiet_fd(fd: int):
    """Send file descriptor `fd` (what C code writes to) to /dev/null for the block."""
    stream = sys.stdout if fd == 1 else sys.stderr
    try:
        stream.flush()
        saved = os.dup(fd)
    except (OSError, ValueError, AttributeError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, fd)
        yield
    finally:
        with contextlib.suppress(OSError, ValueError):
            stream.flush()  # what Python code printed meanwhile goes to /dev/null too
        os.dup2(saved, fd)
        os.close(saved)
        os.close(devnull)


def _header_atoms(path: str, ext: str) -> int | None:
    """Atoms per frame from an XTC or DCD header (None for other formats or a bad header).

    Raises
    ------
    ValueError
        For a DCD file that ends inside a frame (the DCD reader would drop the
        cut frame and say so only on the C-level stdout).
    """
    try:
        with open(path, "rb") as handle:
            head = handle.read(512)
    except OSError:
        return None
    if ext == ".xtc" and len(head) >= 8:
        magic, n_atoms = struct.unpack(">ii", head[:8])
        if magic != _XTC_MAGIC:
            return None
        _check_xtc_frames(path, n_atoms)
        return n_atoms
    if ext == ".dcd" and len(head) >= 100:
        for order in "<>":
            (first,) = struct.unpack(order + "i", head[:4])
            if first == 84 and head[4:8] == b"CORD":
                return _dcd_atoms(path, head, order)
    return None


_XTC_MAGIC = 1995


def _check_xtc_frames(path: str, n_atoms: int) -> None:
    """Walk the XTC frame headers; refuse a frame whose sizes would overrun the C reader.

    xdrfile reads a frame's compressed coordinates into a buffer sized by the
    atom count, trusting the byte count the frame states: a damaged count
    corrupts the heap and the process aborts (SIGABRT), which no exception
    can catch. Other damage (a cut last frame, a bad magic number or
    precision index) is left to mdtraj's reader, which reports it.

    Raises
    ------
    FileFormatError
        Naming the frame and what it states.
    """
    if n_atoms <= 9:  # stored uncompressed, fixed size
        return
    capacity = 4 * (int(3 * n_atoms * 1.2) - 3)  # xdrfile's buffer, bytes
    size = os.path.getsize(path)
    with open(path, "rb") as handle:
        offset, frame = 0, 0
        while offset + 92 <= size:
            handle.seek(offset)
            head = handle.read(92)
            magic, atoms = struct.unpack(">ii", head[:8])
            if magic != _XTC_MAGIC or atoms != n_atoms:
                return
            (count,) = struct.unpack(">i", head[88:92])
            if not 0 <= count <= capacity:  # a count past the file's end reads short: reported
                raise FileFormatError(
                    f"{path}: XTC frame {frame} (at byte {offset}) is corrupt: it says its "
                    f"coordinates take {count} bytes, more than {n_atoms} atoms can"
                )
            offset += 92 + 4 * ((count + 3) // 4)
            frame += 1


def _dcd_atoms(path: str, head: bytes, order: str) -> int | None:
    control = struct.unpack(order + "20i", head[8:88])
    at = 4 + 84 + 4  # end of the first record
    (size,) = struct.unpack(order + "i", head[at : at + 4])
    at += 4 + size + 4  # the title record
    if at + 12 > len(head):
        return None
    marker, n_atoms = struct.unpack(order + "ii", head[at : at + 8])
    if marker != 4 or n_atoms <= 0:
        return None
    start = at + 12
    charmm = control[19] != 0
    frame = 3 * (8 + 4 * n_atoms)
    frame += (8 + 48) * (charmm and control[10] != 0)  # unit cell record
    frame += (8 + 4 * n_atoms) * (charmm and control[11] != 0)  # a fourth dimension
    whole, cut = divmod(os.path.getsize(path) - start, frame)
    if cut and control[1] == 0:  # fixed atoms change the first frame's size: not checked
        raise FileFormatError(
            f"{path}: the DCD file is truncated: it ends {cut} bytes into frame {whole} "
            f"(after {whole} whole frames of {n_atoms} atoms)"
        )
    return n_atoms


def _atoms_in_file(path: str) -> int | None:
    with contextlib.suppress(Exception), _quiet_fd(1), _quiet_fd(2), md.open(path) as handle:
        xyz = handle.read(n_frames=1)
        xyz = xyz[0] if isinstance(xyz, tuple) else xyz
        return int(np.asarray(xyz).shape[1])
    return None


# ---------------------------------------------------------------- concatenated inputs


def parse_frames(frames) -> tuple[int, int | None]:
    """Frame range as (start, stop) from None, "START:STOP", a slice or a pair.

    Either end may be empty (``":100"``, ``"10:"``); indices are zero-based,
    STOP exclusive, over the concatenated inputs.

    Raises
    ------
    ValueError
        For a negative index, STOP before START, a step in the slice, or text
        that is not ``START:STOP``.
    """
    if frames is None:
        return 0, None
    if isinstance(frames, str):
        parts = frames.split(":")
        if len(parts) != 2:
            raise InputError(f"frames must be START:STOP, got {frames!r}")
        try:
            start = int(parts[0]) if parts[0].strip() else 0
            stop = int(parts[1]) if parts[1].strip() else None
        except ValueError:
            raise InputError(f"frames must be START:STOP with integers, got {frames!r}") from None
    elif isinstance(frames, slice):
        if frames.step not in (None, 1):
            raise InputError("frames must be a slice without a step; use stride for the step")
        start = 0 if frames.start is None else frames.start
        stop = frames.stop
    elif isinstance(frames, Sequence) and len(frames) == 2:
        start, stop = frames
        start = 0 if start is None else start
    else:
        raise InputTypeError(
            f"frames must be 'START:STOP', a slice or (start, stop), got {describe(frames)}"
        )
    for label, value in (("start", start), ("stop", stop)):
        if value is not None and (
            isinstance(value, bool) or not isinstance(value, (int, np.integer))
        ):
            raise InputTypeError(f"frames {label} must be an integer, got {describe(value)}")
        if value is not None and value < 0:
            raise InputError(
                f"frames {label} must be >= 0 (the length of a streamed "
                f"trajectory is not known in advance), got {value}"
            )
    if stop is not None and stop < start:
        raise InputError(f"frames stop ({stop}) is before start ({start})")
    return int(start), None if stop is None else int(stop)


def _agree(reference: md.Topology, other: md.Topology, ref_name: str, name: str) -> None:
    """Raise naming the first atom where two topologies differ."""
    if reference.n_atoms != other.n_atoms:
        raise InputError(
            f"topologies disagree: {name} has {other.n_atoms} atoms, {ref_name} has "
            f"{reference.n_atoms}"
        )
    for a, b in zip(reference.atoms, other.atoms, strict=True):
        if a.name != b.name or a.residue.name != b.residue.name:
            raise InputError(
                f"topologies disagree at atom {a.index}: {describe_atom(reference, a.index)} "
                f"in {ref_name}, {describe_atom(other, b.index)} in {name}"
            )


@dataclass
class Resolved:
    """Input paths whose topologies were loaded and agree (no second reading)."""

    paths: list[str]
    topology: md.Topology


def resolve_inputs(inputs, top=None) -> Resolved:
    """Check every input and load its topology; they must agree.

    Parameters
    ----------
    inputs : path, sequence of paths, or Resolved
    top : path, mdtraj.Topology or mdtraj.Trajectory, optional
        Topology for inputs whose format has none.

    Raises
    ------
    FileNotFoundError, ValueError
        For a missing or unreadable input, no input, or topologies that
        disagree (names the first differing atom).
    """
    if isinstance(inputs, Resolved):
        return inputs
    if isinstance(inputs, (str, os.PathLike)):
        inputs = [inputs]
    paths = [os.fspath(p) for p in inputs]
    if not paths:
        raise InputError("inputs must name at least one trajectory file")
    if isinstance(top, (str, os.PathLike)):
        top = as_topology(top)  # once, not once per input
    topology = None
    for i, path in enumerate(paths):
        name = "input" if len(paths) == 1 else f"input {i + 1}"
        this = load_topology(path, top, name)
        if topology is None:
            topology = this
        else:
            _agree(topology, this, paths[0], path)
    return Resolved(paths, topology)


def iter_frames(
    inputs,
    top=None,
    stride: int = 1,
    frames=None,
    chunk: int = 1000,
    counter: dict | None = None,
) -> Iterator[tuple[md.Trajectory, np.ndarray]]:
    """Chunks of the concatenated inputs, after the frame range and stride.

    Yields (trajectory, frame indices in the concatenated input). Used by
    :func:`torsionkit.prep` and :func:`torsionkit.dihedral_table`.

    Parameters
    ----------
    inputs : path, sequence of paths, or Resolved
        A :class:`Resolved` (from :func:`resolve_inputs`) is not read again.
    top : path, mdtraj.Topology or mdtraj.Trajectory, optional
        Topology for inputs whose format has none (XTC, DCD, ...).
    stride : int
    frames : str, slice or (start, stop), optional
        See :func:`parse_frames`.
    chunk : int
        Frames read at a time.
    counter : dict, optional
        Filled with ``n_frames_in``, ``n_atoms_in``, ``n_chunks`` and ``topology``.

    Raises
    ------
    FileNotFoundError, ValueError
        As :func:`prep`.
    """
    stride = as_count(stride, "stride", 1)
    chunk = as_count(chunk, "chunk", 1)
    start, stop = parse_frames(frames)
    resolved = resolve_inputs(inputs, top)
    paths, topology = resolved.paths, resolved.topology
    counter = {} if counter is None else counter
    counter.update(n_frames_in=0, n_atoms_in=topology.n_atoms, n_chunks=0, topology=topology)
    offset = 0  # index of the chunk's first frame in the concatenated input
    for path in paths:
        for traj in iter_chunks(path, topology, chunk):
            counter["n_frames_in"] += traj.n_frames
            counter["n_chunks"] += 1
            index = np.arange(offset, offset + traj.n_frames)
            offset += traj.n_frames
            keep = (index >= start) & ((index - start) % stride == 0)
            if stop is not None:
                keep &= index < stop
            if keep.any():
                picked = np.flatnonzero(keep)
                sub = traj if picked.size == traj.n_frames else traj[picked]
                sub.topology = topology
                yield sub, index[picked]
            if stop is not None and offset >= stop:
                return
