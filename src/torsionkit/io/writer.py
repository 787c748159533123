"""The one trajectory writer: chunks of frames appended to a file in any format mdtraj writes.

Used by prep, set, scan results and the sampler's reporter. Formats in
:data:`~torsionkit.io.formats.STREAMED` are written chunk by chunk through an
open mdtraj file object, with the unit conversions of
``mdtraj.Trajectory.save_*``; other formats are collected in memory and saved
once by ``Trajectory.save`` on close. Before any frame reaches the file it is
checked against what the format can hold (see :func:`check_frames`), so a bad
frame is an error naming frame and atom, never a corrupt or half-written file.
"""

from __future__ import annotations

import contextlib
import os
import struct
import warnings
from pathlib import Path

import mdtraj as md
import numpy as np

from torsionkit.errors import InputError, MissingExtraError
from torsionkit.io import mdtraj_compat as compat
from torsionkit.io.formats import (
    NEEDS_BOX,
    PDB_EXTS,
    SINGLE_FRAME,
    STREAMED,
    check_output_format,
    needs_box_message,
    single_frame_message,
)
from torsionkit.io.stream import describe_atom

__all__ = ["ChunkWriter", "check_frames", "write_trajectory"]

# Coordinates (nm) a format stores: XTC packs x * 1000 into 32-bit integers;
# PDB and GRO have fixed columns (8.3f, in Angstrom and nm).
_XTC_MAX = (2**31 - 1) / 1000.0
_PDB = (-99.9999, 999.9999, "PDB columns hold -999.999 to 9999.999 Angstrom")
_LIMITS = {
    ".xtc": (-_XTC_MAX, _XTC_MAX, "XTC packs coordinates as 32-bit integers of 0.001 nm"),
    ".pdb": _PDB,
    ".pdb.gz": _PDB,
    ".gro": (-999.999, 9999.999, "GRO columns hold -999.999 to 9999.999 nm"),
}


def check_frames(
    xyz: np.ndarray, path, topology: md.Topology, first_frame: int = 0, ext: str | None = None
) -> None:
    """Refuse coordinates the format of `path` cannot hold, naming frame and atom.

    Non-finite values are refused for every format; XTC refuses |x| above
    about 2.1e6 nm (its integer packing overflows), PDB and GRO values their
    fixed columns cannot hold.

    Raises
    ------
    ValueError
        Naming the output, the frame (counted over the whole output), the atom
        and its coordinates.
    """
    ext = compat.extension(path) if ext is None else ext
    bad = ~np.isfinite(xyz)
    why = "non-finite coordinates"
    if not bad.any() and ext in _LIMITS:
        low, high, what = _LIMITS[ext]
        bad = (xyz < low) | (xyz > high)
        why = f"coordinates out of range ({what})"
    if not bad.any():
        return
    frame, atom = (int(v) for v in np.argwhere(bad.any(axis=2))[0])
    raise InputError(
        f"output {os.fspath(path)!r}: frame {first_frame + frame}, atom "
        f"{describe_atom(topology, atom)} has {why}: {xyz[frame, atom].tolist()} nm; "
        "nothing was written"
    )


_units = compat.to_file_units


class ChunkWriter:
    """Append trajectory chunks to one output file in any format mdtraj writes.

    Parameters
    ----------
    path : path-like
        The file written (often a temporary from :class:`torsionkit.io.Transaction`).
    label : path-like, optional
        The path to name in messages (the target the temporary becomes);
        default `path`.
    n_frames : int, optional
        Frames that will be written, when known: checked against the format
        before any work (restart files hold one).

    Raises
    ------
    ValueError, ImportError
        As :func:`torsionkit.io.formats.check_output_format`.
    """

    streamed = STREAMED

    def __init__(
        self,
        path: str | os.PathLike,
        label: str | os.PathLike | None = None,
        *,
        n_frames: int | None = None,
    ):
        self.path = Path(path)
        self.label = os.fspath(path if label is None else label)
        self.ext = check_output_format(self.label, n_frames=n_frames)
        if compat.extension(self.path) != self.ext:
            raise InputError(f"internal: temporary {self.path} lost the extension {self.ext}")
        self.n_frames = 0
        self._handle = None
        self._held: list[md.Trajectory] = []
        self._n_held = 0

    def write(self, traj: md.Trajectory, step=None) -> None:
        """Append the frames of `traj` (its topology must be the output's).

        `step` (int, one per frame) is the step number XTC and TRR store; by
        default the frame's index in the output, so the bytes never depend
        on how the frames were cut into chunks.

        Raises
        ------
        ValueError
            For coordinates the format cannot hold, frames without a periodic
            cell for a format that needs one, or a second frame for a restart
            format; nothing of `traj` is written then.
        """
        if traj.n_frames == 0:
            return
        done = self.n_frames + self._n_held
        if self.ext in SINGLE_FRAME and done + traj.n_frames > 1:
            raise InputError(single_frame_message(self.label, "output", done + traj.n_frames))
        if self.ext in NEEDS_BOX and traj.unitcell_vectors is None:
            raise InputError(needs_box_message(self.label, "output"))
        check_frames(traj.xyz, self.label, traj.topology, done, self.ext)
        if self.ext not in self.streamed:
            self._held.append(traj)
            self._n_held += traj.n_frames
        elif self.ext in PDB_EXTS and self._handle is None:
            # A single-frame PDB is written without MODEL records, as
            # mdtraj's save_pdb does; so hold frame 0 until a second comes.
            self._held.append(traj)
            self._n_held += traj.n_frames
            if self._n_held > 1:
                self._flush_held()
        else:
            self._append(traj, step=step)

    def write_xyz(self, xyz: np.ndarray, topology: md.Topology, time=None, step=None) -> None:
        """Append frames given as coordinates (F, N, 3) nm, with their times and steps."""
        xyz = np.asarray(xyz, dtype=np.float32)
        if xyz.shape[0] == 0:
            return
        time = None if time is None else np.asarray(time, dtype=np.float64)
        self.write(md.Trajectory(xyz, topology, time=time), step=step)

    def flush(self) -> None:
        """Push what the open file buffers to disk (a stopped run keeps it)."""
        flush = getattr(self._handle, "flush", None)
        if callable(flush):
            with contextlib.suppress(Exception):
                flush()

    def _flush_held(self) -> None:
        held, self._held, self._n_held = self._held, [], 0
        for traj in held:
            self._append(traj, multi=True)

    def _open(self, traj: md.Trajectory):
        opener = compat.file_classes()[self.ext]
        try:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                handle = opener(os.fspath(self.path), "w", force_overwrite=True)
        except ImportError as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip()]
            raise MissingExtraError(
                f"output {self.label!r}: writing {self.ext} files needs "
                f"{lines[0] if lines else 'a module that is missing'}"
            ) from None
        if self.ext == ".h5":
            handle.topology = traj.topology
        return handle

    def _append(self, traj: md.Trajectory, multi: bool = True, step=None) -> None:
        ext = self.ext
        if self._handle is None:
            self._handle = self._open(traj)
        f = self._handle
        box = traj.unitcell_vectors
        lengths, angles = traj.unitcell_lengths, traj.unitcell_angles
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            if ext in (".xtc", ".trr"):
                if step is None:
                    step = np.arange(self.n_frames, self.n_frames + traj.n_frames)
                f.write(
                    xyz=_units(traj.xyz, f),
                    time=traj.time,
                    step=np.asarray(step, dtype=np.int32),
                    box=_units(box, f),
                )
            elif ext in (".dcd", ".lammpstrj"):
                f.write(
                    xyz=_units(traj.xyz, f), cell_lengths=_units(lengths, f), cell_angles=angles
                )
            elif ext in (".mdcrd", ".crd"):
                f.write(xyz=_units(traj.xyz, f), cell_lengths=_units(lengths, f))
            elif ext in (".h5", ".nc", ".ncdf", ".netcdf"):
                f.write(
                    coordinates=_units(traj.xyz, f),
                    time=traj.time,
                    cell_lengths=_units(lengths, f),
                    cell_angles=angles,
                )
                if ext != ".h5" and self.n_frames == 0:
                    compat.fix_netcdf_title(f)
            elif ext in PDB_EXTS:
                for i in range(traj.n_frames):
                    cell = (
                        {}
                        if lengths is None
                        else {
                            "unitcell_lengths": _units(lengths[i], f),
                            "unitcell_angles": angles[i],
                        }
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
        """Write what is held and close the file (the handle also on the error path)."""
        try:
            if self._held and self.ext in PDB_EXTS and self._handle is None:
                held, self._held, self._n_held = self._held, [], 0
                if sum(t.n_frames for t in held) == 1:
                    self._append(held[0], multi=False)
                else:
                    for traj in held:
                        self._append(traj)
            elif self._held:
                held, self._held, self._n_held = self._held, [], 0
                joined = held[0] if len(held) == 1 else md.join(held, check_topology=False)
                try:
                    with warnings.catch_warnings():
                        warnings.simplefilter("ignore")
                        joined.save(os.fspath(self.path))
                except ImportError as exc:
                    raise MissingExtraError(
                        f"output {self.label!r}: writing {self.ext} files needs a package "
                        f"that is missing ({exc.name or str(exc).strip().splitlines()[0]})"
                    ) from None
                self.n_frames = joined.n_frames
        finally:
            if self._handle is not None:
                self._handle.close()
                self._handle = None
        if self.ext == ".dcd" and self.n_frames:
            _fixed_dcd_title(self.path)

    def abort(self) -> None:
        """Close without writing what is held (the run failed)."""
        self._held, self._n_held = [], 0
        if self._handle is not None:
            with contextlib.suppress(Exception):
                self._handle.close()
            self._handle = None

    def __enter__(self) -> ChunkWriter:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


# mdtraj's DCD writer (VMD's plugin) puts the date and minute in the second
# 80-byte title, followed by uninitialised bytes: the same frames would give
# different files. The title is replaced by a fixed one so the same run gives
# the same bytes.
_DCD_TITLE = b"REMARKS Created by torsionkit".ljust(80, b"\0")


def _fixed_dcd_title(path: Path) -> None:
    with open(path, "r+b") as f:
        head = f.read(100)
        if len(head) < 100 or head[4:8] != b"CORD":
            return
        order = "<" if struct.unpack("<i", head[:4])[0] == 84 else ">"
        size, n_titles = struct.unpack(order + "ii", head[92:100])
        if n_titles == 2 and size == 4 + 80 * n_titles:
            f.seek(100 + 80)
            f.write(_DCD_TITLE)


def write_trajectory(traj: md.Trajectory, path, label=None) -> int:
    """Write a whole trajectory through :class:`ChunkWriter`; returns frames written.

    `path` is written as is (give a temporary of a
    :class:`~torsionkit.io.Transaction` for all-or-nothing output); `label`
    names it in messages.
    """
    with ChunkWriter(path, label, n_frames=traj.n_frames) as writer:
        writer.write(traj)
    return writer.n_frames
