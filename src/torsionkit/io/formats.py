"""Format checks by file extension: what mdtraj reads, takes a topology from, and writes.

Each check runs before any work, so a bad name fails at once with a message
that lists what would work. The rules of output formats (which need a
periodic cell, which hold one frame, which need an optional package) live
here and nowhere else: every writer of trajectories applies them.
"""

from __future__ import annotations

import errno
import importlib.util
import os
import stat

from torsionkit.errors import InputError, InputFileNotFoundError, MissingExtraError
from torsionkit.io import mdtraj_compat as compat

__all__ = [
    "NEEDS_BOX",
    "PDB_EXTS",
    "SINGLE_FRAME",
    "STREAMED",
    "check_input_format",
    "check_output_format",
    "check_readable",
    "check_topology_format",
    "check_uncompressed",
    "needs_box_message",
    "single_frame_message",
    "writable_extensions",
]

PDB_EXTS = (".pdb", ".pdb.gz")

#: Written chunk by chunk through an open mdtraj file; other formats are
#: collected and written by ``Trajectory.save`` at the end.
STREAMED = tuple(sorted(compat.file_classes()))

#: Formats that store a periodic cell for every frame and refuse frames without one.
NEEDS_BOX = {
    ".lammpstrj": "a LAMMPS trajectory needs a periodic cell for every frame",
    ".dtr": "a DESMOND .dtr needs a periodic cell for every frame",
}

#: Restart files: one frame each.
SINGLE_FRAME = {
    ".rst7": "an Amber restart file holds one frame",
    ".ncrst": "an Amber NetCDF restart file holds one frame",
    ".inpcrd": "an Amber restart file holds one frame",
    ".restrt": "an Amber restart file holds one frame",
}

# Extension -> (module, what to install): writers that need an optional package.
_OPTIONAL = {
    ".h5": ("tables", "PyTables (pip install 'torsionkit[hdf5]')"),
    ".hdf5": ("tables", "PyTables (pip install 'torsionkit[hdf5]')"),
    ".lh5": ("tables", "PyTables (pip install 'torsionkit[hdf5]')"),
    ".gsd": ("gsd", "gsd (pip install gsd)"),
}

# Formats mdtraj reads that hold a topology and no coordinates.
_TOPOLOGY_ONLY = (".psf", ".prmtop", ".parm7", ".prm7")


def check_readable(path: str | os.PathLike, name: str = "input") -> str:
    """Check that `path` names an existing file (not a folder); returns it as a string.

    Raises
    ------
    FileNotFoundError
        If nothing is there (also for a dangling symbolic link, said so).
    ValueError
        For a folder, a loop of symbolic links, or a pipe, socket or device.
    """
    path = os.fspath(path)
    try:
        st = os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError(f"{name} {path!r} is a loop of symbolic links") from None
        if os.path.islink(path):
            raise InputFileNotFoundError(
                f"{name} {path!r} is a symbolic link to {os.readlink(path)!r}, which does not exist"
            ) from None
        if exc.errno == errno.ENOENT:
            raise InputFileNotFoundError(f"{name} {path!r} does not exist") from None
        raise
    if stat.S_ISDIR(st.st_mode):
        raise InputError(f"{name} {path!r} is a directory, not a file")
    if not stat.S_ISREG(st.st_mode):
        # Reading a named pipe would wait for a writer forever; a device never ends.
        raise InputError(f"{name} {path!r} is not a regular file (a pipe, socket or device)")
    return path


def check_uncompressed(path: str | os.PathLike, name: str = "input") -> None:
    """Refuse a compressed molecule file (``.sdf.gz``, ``.mol.gz``, ``.mol2.gz``, any case).

    Raises
    ------
    ValueError
        Saying to decompress it: RDKit reads molecule files uncompressed.
    """
    if os.fspath(path).lower().endswith((".sdf.gz", ".mol.gz", ".mol2.gz")):
        raise InputError(
            f"{name} {os.fspath(path)!r}: molecule files are read uncompressed (through "
            "RDKit); decompress it first (gunzip)"
        )


def check_input_format(path: str | os.PathLike, name: str = "input") -> str:
    """Check that `path` exists and mdtraj reads frames from it; returns the extension.

    Raises
    ------
    FileNotFoundError, ValueError
        For a missing file, a folder, or a format mdtraj does not read.
    """
    path = check_readable(path, name)
    ext = compat.extension(path)
    if ext in _TOPOLOGY_ONLY:
        raise InputError(
            f"{name} {path!r} is a topology without coordinates: give it as the topology "
            "(--top, top=) of a trajectory"
        )
    check_uncompressed(path, name)
    if ext not in compat.loader_extensions():
        known = " ".join(sorted(compat.loader_extensions()))
        raise InputError(
            f"{name} {path!r}: unknown format {ext or '(no extension)'!r}; mdtraj reads {known}"
        )
    return ext


def check_topology_format(path: str | os.PathLike, name: str = "top") -> str:
    """Check that `path` exists and ``mdtraj.load_topology`` reads it; returns the extension.

    PSF, prmtop/parm7, GRO, MOL2, PDB, mmCIF, HDF5 and the other formats of
    mdtraj's topology loader are accepted.

    Raises
    ------
    FileNotFoundError, ValueError
        For a missing file, a folder, or a format without a topology.
    """
    path = check_readable(path, name)
    ext = compat.extension(path)
    if ext not in compat.topology_extensions():
        known = " ".join(sorted(compat.topology_extensions()))
        raise InputError(
            f"{name} {path!r}: mdtraj reads no topology from {ext or '(no extension)'!r} "
            f"files; it reads one from {known}"
        )
    return ext


def writable_extensions() -> list[str]:
    """Every extension a trajectory can be written to."""
    return sorted(set(STREAMED) | compat.saver_extensions())


def check_output_format(
    path: str | os.PathLike,
    name: str = "output",
    *,
    n_frames: int | None = None,
    has_box: bool | None = None,
    also: str = "",
) -> str:
    """Check that a trajectory can be written to `path`; returns the extension.

    Parameters
    ----------
    path : path-like
        The format follows the extension.
    name : str
        What to call the path in messages.
    n_frames : int, optional
        Frames that will be written, when known: restart formats hold one.
    has_box : bool, optional
        Whether the frames have a periodic cell, when known: LAMMPS and
        DESMOND files need one.
    also : str
        Other outputs the caller writes, added to the message on an unknown
        format (the command line's ".sdf (through RDKit)").

    Raises
    ------
    ValueError
        For a format mdtraj does not write, or one that cannot hold these frames.
    ImportError
        If the format's writer needs a package that is not installed.
    """
    path = os.fspath(path)
    ext = compat.extension(path)
    if ext not in writable_extensions():
        raise InputError(
            f"{name} {path!r}: mdtraj cannot write format {ext or '(no extension)'!r}; "
            f"it writes {' '.join(writable_extensions())}" + (f"; and {also}" if also else "")
        )
    if ext in _OPTIONAL:
        module, what = _OPTIONAL[ext]
        if importlib.util.find_spec(module) is None:
            raise MissingExtraError(
                f"{name} {path!r}: mdtraj writes {ext} files with {what}, which is not "
                "installed; or pick .dcd, .xtc or .nc"
            )
    if n_frames is not None and n_frames > 1 and ext in SINGLE_FRAME:
        raise InputError(single_frame_message(path, name, n_frames))
    if has_box is False and ext in NEEDS_BOX:
        raise InputError(needs_box_message(path, name))
    return ext


def single_frame_message(path, name: str, n_frames) -> str:
    """Why a restart format cannot take `n_frames` frames (one wording for every writer)."""
    ext = compat.extension(path)
    return (
        f"{name} {os.fspath(path)!r}: {SINGLE_FRAME[ext]}, this run writes {n_frames}; "
        "pick a trajectory format such as .dcd, .xtc or .nc"
    )


def needs_box_message(path, name: str) -> str:
    """Why a LAMMPS/DESMOND output cannot take frames without a box (one wording)."""
    ext = compat.extension(path)
    return (
        f"{name} {os.fspath(path)!r}: {NEEDS_BOX[ext]} and these frames have none; "
        "pick .dcd, .xtc or .nc"
    )
