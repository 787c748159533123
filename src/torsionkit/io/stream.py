"""Chunked trajectory reading and writing for the streaming jobs (prep, dihedrals).

mdtraj reads every format, but its ``iterload`` loads a whole PDB file before
cutting it into chunks, and its PDB parser reports a broken line as a bare
``could not convert string to float``. PDB input is therefore read here model by
model: the topology (and box) comes from mdtraj's reader on the first model, the
coordinates of every model are parsed from columns 31-54 and checked line by
line, so an error names the file and the line. Other formats go through
``mdtraj.iterload``.

Writing keeps one open mdtraj file object per output and appends each chunk,
with the unit conversions of ``mdtraj.Trajectory.save_*``; formats whose mdtraj
writer cannot append are collected and saved once at the end.
"""

from __future__ import annotations

import contextlib
import gzip
import os
import sys
import tempfile
import warnings
from collections.abc import Iterator
from pathlib import Path

import mdtraj as md
import numpy as np
from mdtraj.core.trajectory import _TOPOLOGY_EXTS, _get_extension
from mdtraj.formats.registry import FormatRegistry

from torsionkit.errors import FileFormatError, InputError, InputFileNotFoundError, MissingExtraError

__all__ = [
    "ChunkWriter",
    "PDBFormatError",
    "check_output_format",
    "describe_atom",
    "iter_chunks",
    "load_topology",
    "open_input",
]

_COORD_RECORDS = ("ATOM  ", "HETATM")
_PDB_EXTS = (".pdb", ".pdb.gz")


class PDBFormatError(FileFormatError):
    """A PDB line that cannot be read; the message names the file and the line."""


def describe_atom(topology: md.Topology, index: int) -> str:
    """``"12 (CA, ALA2)"``: index, name and residue of an atom, for messages."""
    atom = topology.atom(int(index))
    return f"{index} ({atom.name}, {atom.residue})"


def _extension(path: str | os.PathLike) -> str:
    return _get_extension(os.fspath(path)).lower()


def check_input_format(path: str | os.PathLike, name: str = "input") -> str:
    """Check that `path` exists and mdtraj reads its format; returns the extension."""
    path = os.fspath(path)
    if not os.path.exists(path):
        raise InputFileNotFoundError(f"{name} {path!r} does not exist")
    if os.path.isdir(path):
        raise InputError(f"{name} {path!r} is a directory, not a trajectory file")
    ext = _extension(path)
    if ext not in FormatRegistry.loaders:
        known = " ".join(sorted(FormatRegistry.loaders))
        raise InputError(
            f"{name} {path!r}: unknown format {ext or '(no extension)'!r}; mdtraj reads {known}"
        )
    return ext


def check_output_format(path: str | os.PathLike, name: str = "output") -> str:
    """Check that mdtraj writes the format of `path`; returns the extension."""
    ext = _extension(path)
    if ext not in ChunkWriter.streamed and ext not in _savers():
        known = " ".join(sorted(set(ChunkWriter.streamed) | set(_savers())))
        raise InputError(
            f"{name} {os.fspath(path)!r}: mdtraj cannot write format "
            f"{ext or '(no extension)'!r}; it writes {known}"
        )
    if ext in (".h5", ".lh5"):
        import importlib.util

        if importlib.util.find_spec("tables") is None:
            raise MissingExtraError(
                f"{name} {os.fspath(path)!r}: mdtraj writes {ext} with PyTables, "
                "which is not installed (pip install tables)"
            )
    return ext


def _savers() -> dict:
    # The saver table is built per instance; an empty trajectory is enough to ask.
    return md.Trajectory(np.zeros((0, 0, 3), np.float32), md.Topology())._savers()


# ---------------------------------------------------------------- PDB reading


def _open_text(path: str):
    if path.lower().endswith(".gz"):
        return gzip.open(path, "rt")
    return open(path)


def _coordinates(lines: list[str], linenos: list[int], path: str) -> np.ndarray:
    """Coordinates (n, 3) in nm, float32, of ATOM/HETATM lines; mdtraj's rounding."""
    try:
        angstrom = np.array([(s[30:38], s[38:46], s[46:54]) for s in lines], dtype=np.float64)
    except ValueError:
        angstrom = None
    if angstrom is None or not np.all(np.isfinite(angstrom)):
        for line, lineno in zip(lines, linenos, strict=True):
            _check_coordinate_line(line, lineno, path)
        raise PDBFormatError(f"{path}: unreadable coordinates")  # pragma: no cover
    # mdtraj parses to float64 Angstrom, converts to nm, then stores float32.
    return (angstrom / 10.0).astype(np.float32)


def _check_coordinate_line(line: str, lineno: int, path: str) -> None:
    body = line.rstrip("\r\n")
    record = body[:6].strip()
    if len(body) < 54:
        raise PDBFormatError(
            f"{path}, line {lineno}: {record} record is truncated after column {len(body)} "
            f"(x, y, z need columns 31-54): {body!r}"
        )
    for label, field in (("x", body[30:38]), ("y", body[38:46]), ("z", body[46:54])):
        try:
            value = float(field)
        except ValueError:
            value = None
        if value is None or not np.isfinite(value):
            raise PDBFormatError(
                f"{path}, line {lineno}: {record} record has an unreadable {label} coordinate "
                f"{field!r} in columns 31-54 {body[30:54]!r}"
            )


class _PDBModels:
    """Iterate over the models of a PDB file: (coordinate lines, their line numbers)."""

    def __init__(self, path: str):
        self.path = path
        self.header: list[str] = []  # every line before the first model ends

    def __iter__(self) -> Iterator[tuple[list[str], list[int], int]]:
        lines: list[str] = []
        linenos: list[int] = []
        in_first = True
        last = 0
        with _open_text(self.path) as handle:
            for lineno, line in enumerate(handle, start=1):
                last = lineno
                record = line[:6]
                if in_first:
                    self.header.append(line)
                if record in _COORD_RECORDS:
                    if len(line.rstrip("\r\n")) < 54:
                        _check_coordinate_line(line, lineno, self.path)
                    lines.append(line)
                    linenos.append(lineno)
                elif record.startswith("ENDMDL") or (record.startswith("MODEL") and lines):
                    if lines:
                        yield lines, linenos, lineno
                    lines, linenos = [], []
                    in_first = False
        if lines:
            yield lines, linenos, last


def _conect_lines(path: str, header: list[str]) -> list[str]:
    """CONECT records after the first model (files put them after the last one)."""
    skip = len(header)
    with _open_text(path) as handle:
        return [
            line
            for number, line in enumerate(handle)
            if number >= skip and line.startswith("CONECT")
        ]


def _load_first_model(header: list[str], path: str) -> md.Trajectory:
    """mdtraj's reading of the header and first model: topology, box, bonds."""
    header = header + _conect_lines(path, header)
    fd, tmp = tempfile.mkstemp(suffix=".pdb", prefix=".torsionkit-model1-")
    try:
        with os.fdopen(fd, "w") as handle:
            handle.writelines(header)
            handle.write("\nEND\n")
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return md.load_pdb(tmp)
    except ValueError as exc:
        raise PDBFormatError(f"{path}: mdtraj cannot read the first model: {exc}") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _scan_pdb(path: str) -> None:
    """Check every coordinate line of a PDB file; raises naming the first bad line."""
    with _open_text(path) as handle:
        for lineno, line in enumerate(handle, start=1):
            if line[:6] in _COORD_RECORDS:
                _check_coordinate_line(line, lineno, path)


def _iter_pdb(path: str, chunk: int) -> Iterator[md.Trajectory]:
    models = _PDBModels(path)
    iterator = iter(models)
    try:
        lines, linenos, _ = next(iterator)
    except StopIteration:
        raise PDBFormatError(f"{path}: no ATOM or HETATM records") from None
    xyz0 = _coordinates(lines, linenos, path)
    first = _load_first_model(models.header, path)
    n_atoms = first.n_atoms
    if first.n_atoms != len(lines) or not np.array_equal(first.xyz[0], xyz0):
        # Alternate locations or atoms out of residue order: mdtraj's reader
        # drops or reorders lines, so line-by-line parsing would not match it.
        # Check the lines, then let mdtraj read the whole file.
        iterator.close()
        _scan_pdb(path)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            traj = md.load_pdb(path)
        for start in range(0, traj.n_frames, chunk):
            yield traj[start : start + chunk]
        return
    topology = first.topology
    box = (first.unitcell_lengths, first.unitcell_angles)
    frames = [xyz0]
    n_models = 1

    def emit(frames, first_index):
        xyz = np.stack(frames)
        n = len(frames)
        return md.Trajectory(
            xyz,
            topology,
            time=np.arange(first_index, first_index + n, dtype=np.float64),
            unitcell_lengths=None if box[0] is None else np.repeat(box[0][:1], n, axis=0),
            unitcell_angles=None if box[1] is None else np.repeat(box[1][:1], n, axis=0),
        )

    emitted = 0
    for lines, linenos, end_line in iterator:
        n_models += 1
        if len(lines) != n_atoms:
            raise PDBFormatError(
                f"{path}, line {end_line}: model {n_models} has {len(lines)} atoms, "
                f"model 1 has {n_atoms}"
            )
        frames.append(_coordinates(lines, linenos, path))
        if len(frames) == chunk:
            yield emit(frames, emitted)
            emitted += len(frames)
            frames = []
    if frames:
        yield emit(frames, emitted)


# ---------------------------------------------------------------- input


def load_topology(path: str | os.PathLike, top=None, name: str = "input") -> md.Topology:
    """The topology of an input: its own if its format has one, else `top`'s.

    Raises
    ------
    FileNotFoundError, ValueError
        If a file is missing or unreadable, or `path` needs a topology and
        `top` is None.
    """
    path = os.fspath(path)
    ext = check_input_format(path, name)
    if ext in _PDB_EXTS:
        models = _PDBModels(path)
        for lines, linenos, _ in models:
            _coordinates(lines, linenos, path)
            break
        else:
            raise PDBFormatError(f"{path}: no ATOM or HETATM records")
        return _load_first_model(models.header, path).topology
    if ext in _TOPOLOGY_EXTS:
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                return md.load_topology(path)
        except (MemoryError, RecursionError):
            raise
        except Exception as exc:  # mdtraj's readers raise assorted types on a bad file
            text = str(exc).strip()
            raise InputError(
                f"{name} {path!r}: cannot read its topology, the file looks truncated or "
                f"corrupt ({type(exc).__name__}: {text.splitlines()[0] if text else 'no message'})"
            ) from exc
    if top is None:
        raise InputError(f"{name} {path!r} holds no topology: give one with top= (--top)")
    if isinstance(top, md.Trajectory):
        return top.topology
    if isinstance(top, md.Topology):
        return top
    return load_topology(top, name="top")


def open_input(path, top=None, name: str = "input") -> tuple[md.Topology, str]:
    """Validate an input file and return (topology, extension)."""
    topology = load_topology(path, top, name)
    return topology, _extension(path)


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
    ext = _extension(path)
    if ext in _PDB_EXTS:
        for traj in _iter_pdb(path, chunk):
            if traj.n_atoms != topology.n_atoms:
                raise InputError(
                    f"{path} has {traj.n_atoms} atoms, the topology has {topology.n_atoms}"
                )
            yield traj
        return
    kwargs = {} if ext in _TOPOLOGY_EXTS else {"top": topology}
    # The xdrfile C library prints "(xdrfile error) ..." on a cut XTC/TRR
    # file; the error raised afterwards says it, so keep stderr to one line.
    quiet = _quiet_c_stderr if ext in (".xtc", ".trr") else contextlib.nullcontext
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            chunks = md.iterload(path, chunk=chunk, **kwargs)
            while True:
                with quiet():
                    traj = next(chunks, None)
                if traj is None:
                    return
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
    except (MemoryError, RecursionError):
        raise
    except Exception as exc:
        # mdtraj's readers fail on a cut or corrupt file with RuntimeError
        # (XTC, TRR), bare Exception (GRO) and others: name the file instead.
        text = str(exc).strip()
        raise InputError(
            f"{path}: cannot read the frames, the file looks truncated or corrupt "
            f"({type(exc).__name__}: {text.splitlines()[0] if text else 'no message'})"
        ) from exc


@contextlib.contextmanager
def _quiet_c_stderr():
    """Send file descriptor 2 (what C code writes to) to /dev/null for the block."""
    try:
        sys.stderr.flush()
        saved = os.dup(2)
    except (OSError, ValueError, AttributeError):
        yield
        return
    devnull = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(devnull, 2)
        yield
    finally:
        os.dup2(saved, 2)
        os.close(saved)
        os.close(devnull)


def _atoms_in_file(path: str) -> int | None:
    with contextlib.suppress(Exception), md.open(path) as handle:
        xyz = handle.read(n_frames=1)
        xyz = xyz[0] if isinstance(xyz, tuple) else xyz
        return int(np.asarray(xyz).shape[1])
    return None


# ---------------------------------------------------------------- output


def _units(values, file_handle):
    from mdtraj.utils import in_units_of

    return in_units_of(values, md.Trajectory._distance_unit, file_handle.distance_unit)


class ChunkWriter:
    """Append trajectory chunks to one output file in any format mdtraj writes.

    Formats in `streamed` are written chunk by chunk through an open mdtraj
    file object; other formats are collected in memory and saved by
    ``Trajectory.save`` on close.
    """

    streamed = (
        ".xtc",
        ".trr",
        ".dcd",
        ".h5",
        ".nc",
        ".ncdf",
        ".netcdf",
        ".pdb",
        ".pdb.gz",
        ".gro",
        ".xyz",
        ".lammpstrj",
    )

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.ext = check_output_format(path)
        self.n_frames = 0
        self._handle = None
        self._held: list[md.Trajectory] = []

    def write(self, traj: md.Trajectory) -> None:
        """Append the frames of `traj` (its topology must be the output's)."""
        if traj.n_frames == 0:
            return
        if self.ext not in self.streamed:
            self._held.append(traj)
        elif self.ext in _PDB_EXTS and self._handle is None:
            # A single-frame PDB is written without MODEL records, as
            # mdtraj's save_pdb does; so hold frame 0 until a second comes.
            self._held.append(traj)
            if sum(t.n_frames for t in self._held) > 1:
                self._flush_held()
        else:
            self._append(traj)

    def _flush_held(self) -> None:
        held, self._held = self._held, []
        for traj in held:
            self._append(traj, multi=True)

    def _append(self, traj: md.Trajectory, multi: bool = True) -> None:
        from mdtraj.formats import (
            DCDTrajectoryFile,
            GroTrajectoryFile,
            HDF5TrajectoryFile,
            LAMMPSTrajectoryFile,
            NetCDFTrajectoryFile,
            PDBTrajectoryFile,
            TRRTrajectoryFile,
            XTCTrajectoryFile,
            XYZTrajectoryFile,
        )

        ext = self.ext
        path = os.fspath(self.path)
        if self._handle is None:
            opener = {
                ".xtc": XTCTrajectoryFile,
                ".trr": TRRTrajectoryFile,
                ".dcd": DCDTrajectoryFile,
                ".h5": HDF5TrajectoryFile,
                ".nc": NetCDFTrajectoryFile,
                ".ncdf": NetCDFTrajectoryFile,
                ".netcdf": NetCDFTrajectoryFile,
                ".pdb": PDBTrajectoryFile,
                ".pdb.gz": PDBTrajectoryFile,
                ".gro": GroTrajectoryFile,
                ".xyz": XYZTrajectoryFile,
                ".lammpstrj": LAMMPSTrajectoryFile,
            }[ext]
            try:
                self._handle = opener(path, "w", force_overwrite=True)
            except ImportError as exc:
                lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
                raise MissingExtraError(
                    f"writing {ext} files: {lines[0] if lines else 'a module is missing'}"
                ) from None
            if ext == ".h5":
                self._handle.topology = traj.topology
        f = self._handle
        box = traj.unitcell_vectors
        lengths, angles = traj.unitcell_lengths, traj.unitcell_angles
        if ext in (".xtc", ".trr"):
            f.write(xyz=_units(traj.xyz, f), time=traj.time, box=_units(box, f))
        elif ext == ".dcd" or ext == ".lammpstrj":
            f.write(xyz=_units(traj.xyz, f), cell_lengths=_units(lengths, f), cell_angles=angles)
        elif ext in (".h5", ".nc", ".ncdf", ".netcdf"):
            f.write(
                coordinates=_units(traj.xyz, f),
                time=traj.time,
                cell_lengths=_units(lengths, f),
                cell_angles=angles,
            )
        elif ext in _PDB_EXTS:
            for i in range(traj.n_frames):
                cell = (
                    {}
                    if lengths is None
                    else {"unitcell_lengths": _units(lengths[i], f), "unitcell_angles": angles[i]}
                )
                f.write(
                    _units(traj.xyz[i], f),
                    traj.topology,
                    modelIndex=self.n_frames if multi else None,
                    **cell,
                )
                self.n_frames += 1
            return
        elif ext == ".gro":
            f.write(traj.xyz, traj.topology, traj.time, box)
        elif ext == ".xyz":
            f.write(xyz=_units(traj.xyz, f), types=[a.name for a in traj.topology.atoms])
        self.n_frames += traj.n_frames

    def close(self) -> None:
        """Write what is held and close the file (also on the error path)."""
        try:
            if self._held and self.ext in _PDB_EXTS and self._handle is None:
                held, self._held = self._held, []
                if sum(t.n_frames for t in held) == 1:
                    self._append(held[0], multi=False)
                else:
                    for traj in held:
                        self._append(traj)
            elif self._held:
                held, self._held = self._held, []
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    md.join(held, check_topology=False).save(os.fspath(self.path))
                self.n_frames = sum(t.n_frames for t in held)
        finally:
            if self._handle is not None:
                self._handle.close()
                self._handle = None

    def abort(self) -> None:
        """Close without writing what is held (the run failed)."""
        self._held = []
        if self._handle is not None:
            with contextlib.suppress(Exception):
                self._handle.close()
            self._handle = None
