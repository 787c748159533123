"""Reporters: what a sampler does with each chunk of steps it has run.

A reporter is any object with ``report(chunk)`` taking a :class:`Chunk` and
``close(complete)``; the sampler calls ``report`` after every chunk and
``close`` once at the end, with ``complete=False`` when the run failed.
Built in:

- :class:`TrajectoryWriter` streams frames to any trajectory format mdtraj
  writes (DCD, XTC, TRR, H5, NetCDF, multi-model PDB, GRO, XYZ ...), holding
  no more than one chunk in memory;
- :class:`CSVLog` writes step, energy, acceptance and step size per frame;
- :class:`ProgressBar` shows a tqdm bar.

Files are written to a temporary name beside the target and renamed onto it
when the run ends. They are flushed after every chunk, and a run stopped by
KeyboardInterrupt (Ctrl-C) still closes and renames them, so the output is a
valid trajectory of the frames written so far. Only a run that fails with an
error removes its temporary files and leaves the target as it was.
"""

from __future__ import annotations

import contextlib
import csv
import importlib.util
import inspect
import os
import tempfile
from dataclasses import dataclass
from pathlib import Path

import mdtraj as md
import numpy as np
from mdtraj.formats import PDBxTrajectoryFile
from mdtraj.utils import in_units_of

from torsionkit.errors import InputError, InputFileNotFoundError, MissingExtraError

__all__ = ["CSVLog", "Chunk", "ProgressBar", "Reporter", "TrajectoryWriter", "writable_formats"]


@dataclass
class Chunk:
    """What a sampler ran since the last report.

    Attributes
    ----------
    step : int
        Production steps done in all, after this chunk.
    n_steps : int
        Production steps the run will do in all.
    frame_steps : int64 (F,)
        Step number of each stored frame.
    xyz : float64 (F, N, 3)
        The stored frames, nm.
    energies : float64 (F,)
        Their total energies, kJ/mol.
    acceptance : float
        Accepted fraction of all production steps so far.
    step_size : float
        Half-width of the random angle, degrees.
    """

    step: int
    n_steps: int
    frame_steps: np.ndarray
    xyz: np.ndarray
    energies: np.ndarray
    acceptance: float
    step_size: float


class Reporter:
    """Base class of reporters (optional: any object with these two methods works)."""

    def report(self, chunk: Chunk) -> None:
        """Handle one chunk."""

    def close(self, complete: bool = True) -> None:
        """Finish; `complete` is False when the run failed with an error."""


# Extensions mdtraj registers for writing that cannot hold a sampled
# trajectory, and why (their writers fail only at the first frame, or drop frames).
_UNSUITABLE = {
    ".arc": "mdtraj cannot write TINKER .arc files",
    ".dtr": "a DESMOND .dtr needs a periodic cell and times for every frame",
    ".lammpstrj": "a LAMMPS trajectory needs a periodic cell for every frame",
    ".inpcrd": "an Amber restart file holds one frame",
    ".rst7": "an Amber restart file holds one frame",
    ".restrt": "an Amber restart file holds one frame",
    ".ncrst": "an Amber NetCDF restart file holds one frame",
}

# Formats that need PyTables (an optional dependency of mdtraj).
_HDF5 = (".h5", ".hdf5", ".lh5")


def writable_formats() -> list[str]:
    """File extensions a sampler can stream frames to, e.g. ``['.dcd', '.h5', ...]``.

    Those of mdtraj's writers that can take many frames from a sampler (not
    single-frame restart files, nor formats that need a periodic cell).
    """
    from mdtraj.formats.registry import FormatRegistry

    return sorted(ext for ext in FormatRegistry.fileobjects if ext not in _UNSUITABLE)


class _TempTarget:
    """A temporary path beside `path`, renamed onto it by ``finish(keep=True)``."""

    def __init__(self, path: str | os.PathLike):
        self.target = Path(path)
        directory = self.target.parent if str(self.target.parent) else Path(".")
        if not directory.is_dir():
            raise InputFileNotFoundError(f"output directory {str(directory)!r} does not exist")
        suffix = "".join(self.target.suffixes) or ".tmp"
        fd, name = tempfile.mkstemp(prefix=f".{self.target.stem}.", suffix=suffix, dir=directory)
        os.close(fd)
        os.unlink(name)  # mdtraj will not overwrite an existing file
        self.tmp = Path(name)

    def finish(self, keep: bool) -> None:
        if keep and self.tmp.exists():
            os.replace(self.tmp, self.target)
        with contextlib.suppress(FileNotFoundError):
            self.tmp.unlink()


class TrajectoryWriter(Reporter):
    """Stream sampled frames to a trajectory file in any format mdtraj writes.

    Parameters
    ----------
    path : path-like
        Output file; its extension picks the format (``.dcd``, ``.xtc``,
        ``.h5``, ``.pdb`` for a multi-model PDB, ...).
    topology : mdtraj.Topology
        Topology of the frames (written into formats that hold one).

    Raises
    ------
    ValueError
        If mdtraj cannot write the extension of `path`, or the format cannot
        hold a sampled trajectory (Amber restart files, formats that need a
        periodic cell).
    ImportError
        For HDF5 (``.h5``) when PyTables is not installed.
    FileNotFoundError
        If the directory of `path` does not exist.
    """

    def __init__(self, path: str | os.PathLike, topology: md.Topology):
        name = str(path).lower()
        for ext, why in _UNSUITABLE.items():
            if name.endswith(ext):
                raise InputError(
                    f"output {str(path)!r}: {why}; pick a trajectory format such as .dcd, "
                    ".xtc, .nc or a multi-model .pdb"
                )
        if name.endswith(_HDF5) and importlib.util.find_spec("tables") is None:
            raise MissingExtraError(
                f"output {str(path)!r}: mdtraj writes HDF5 with PyTables, which is not "
                "installed (pip install tables), or pick .dcd, .xtc, .nc"
            )
        formats = writable_formats()
        if not any(name.endswith(ext) for ext in formats):
            raise InputError(
                f"output {str(path)!r}: mdtraj writes no format with this extension "
                f"(known: {' '.join(formats)})"
            )
        self.topology = topology
        self.n_frames = 0
        self._temp = _TempTarget(path)
        self._file = None
        self._per_frame = False
        try:
            self._file = md.open(str(self._temp.tmp), "w")
            self._kwargs = self._plan(self._file)
            self._scale = in_units_of(1.0, "nanometers", self._file.distance_unit)
        except BaseException:
            if self._file is not None:
                with contextlib.suppress(Exception):
                    self._file.close()
            self._temp.finish(keep=False)
            raise

    @property
    def path(self) -> Path:
        """The target path (the file appears there when the writer closes)."""
        return self._temp.target

    def _plan(self, handle) -> dict:
        params = inspect.signature(handle.write).parameters
        # PDB and PDBx/mmCIF write one model per call (PDBx keeps only the
        # first frame of a 3-D array, silently).
        self._model_index = "modelIndex" in params
        if "topology" in params and (self._model_index or isinstance(handle, PDBxTrajectoryFile)):
            self._per_frame = True
        plan = {}
        for name, param in list(params.items())[1:]:
            if name in ("topology", "time", "step", "types", "modelIndex"):
                plan[name] = True
            elif param.default is inspect.Parameter.empty:
                raise InputError(
                    f"output {str(self._temp.target)!r}: mdtraj's {type(handle).__name__} "
                    f"needs {name!r}, which a sampler does not have; pick another format"
                )
        if hasattr(handle, "topology") and "topology" not in params:
            handle.topology = self.topology  # HDF5 keeps the topology as an attribute
        return plan

    def write(self, xyz: np.ndarray, steps: np.ndarray) -> None:
        """Append frames xyz (F, N, 3) nm, taken at the given step numbers (F,)."""
        if xyz.shape[0] == 0:
            return
        coords = np.asarray(xyz, dtype=np.float32) * np.float32(self._scale)
        if self._per_frame:
            for f in range(coords.shape[0]):
                if self._model_index:
                    self._file.write(coords[f], self.topology, modelIndex=self.n_frames + f + 1)
                else:
                    self._file.write(coords[f], self.topology)
        else:
            kwargs = {}
            if "topology" in self._kwargs:
                kwargs["topology"] = self.topology
            if "time" in self._kwargs:
                kwargs["time"] = np.asarray(steps, dtype=np.float32)
            if "step" in self._kwargs:
                kwargs["step"] = np.asarray(steps, dtype=np.int32)
            if "types" in self._kwargs:
                kwargs["types"] = [
                    a.element.symbol if a.element is not None else a.name
                    for a in self.topology.atoms
                ]
            self._file.write(coords, **kwargs)
        self.n_frames += coords.shape[0]
        flush = getattr(self._file, "flush", None)
        if callable(flush):
            flush()

    def report(self, chunk: Chunk) -> None:
        self.write(chunk.xyz, chunk.frame_steps)

    def close(self, complete: bool = True) -> None:
        if self._file is None:
            return
        try:
            self._file.close()
        finally:
            self._file = None
            self._temp.finish(keep=complete)


class CSVLog(Reporter):
    """A CSV log with one row per stored frame: step, energy, acceptance, step_size.

    Parameters
    ----------
    path : path-like
        Output file (written beside, then renamed onto it).
    extra : dict, optional
        Further constant columns, e.g. ``{"temperature": 300.0}``.
    """

    columns = ("step", "energy_kj_mol", "acceptance", "step_size_deg")

    def __init__(self, path: str | os.PathLike, extra: dict | None = None):
        self._temp = _TempTarget(path)
        self._extra = dict(extra or {})
        self._handle = open(self._temp.tmp, "w", newline="")  # noqa: SIM115 - open across chunks
        self._writer = csv.writer(self._handle)
        self._writer.writerow([*self.columns, *self._extra])

    def report(self, chunk: Chunk) -> None:
        for step, energy in zip(chunk.frame_steps, chunk.energies, strict=True):
            self._writer.writerow(
                [
                    int(step),
                    repr(float(energy)),
                    f"{chunk.acceptance:.6f}",
                    f"{chunk.step_size:.6g}",
                    *self._extra.values(),
                ]
            )
        self._handle.flush()

    def close(self, complete: bool = True) -> None:
        if self._handle is None:
            return
        try:
            self._handle.close()
        finally:
            self._handle = None
            self._temp.finish(keep=complete)


class ProgressBar(Reporter):
    """A tqdm progress bar over the production steps.

    Parameters
    ----------
    total : int
        Steps of the whole run.
    initial : int, default 0
        Steps already done (a restarted run).
    disable : bool, default False
        Show nothing.
    desc : str, default "sampling"
        Label of the bar.
    """

    def __init__(self, total: int, initial: int = 0, disable: bool = False, desc="sampling"):
        from tqdm.auto import tqdm

        self._bar = tqdm(
            total=total, initial=initial, unit="step", unit_scale=True, disable=disable, desc=desc
        )
        self._done = initial

    def report(self, chunk: Chunk) -> None:
        self._bar.update(chunk.step - self._done)
        self._done = chunk.step
        self._bar.set_postfix(acc=f"{chunk.acceptance:.2f}", refresh=False)

    def close(self, complete: bool = True) -> None:
        self._bar.close()
