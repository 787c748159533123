"""Reporters: what a sampler does with each chunk of steps it has run.

A reporter is any object with ``report(chunk)`` taking a :class:`Chunk` and
``close(complete)``; the sampler calls ``report`` after every chunk and
``close`` once at the end, with ``complete=False`` when the run failed.
Built in:

- :class:`TrajectoryWriter` streams frames to any trajectory format mdtraj
  writes (DCD, XTC, TRR, H5, NetCDF, multi-model PDB, GRO, XYZ ...) through
  :class:`torsionkit.io.ChunkWriter`, the writer prep, set and scan use;
- :class:`CSVLog` writes step, energy, acceptance and step size per frame;
- :class:`ProgressBar` shows a tqdm bar.

Files are written to a temporary name beside the target and renamed onto it
when the run ends. They are flushed after every chunk, and a run stopped by
KeyboardInterrupt (Ctrl-C) still closes and renames them, so the output is a
valid trajectory of the frames written so far. Only a run that fails with an
error removes its temporary files and leaves the target as it was.

The file sinks of one run share one :class:`torsionkit.io.Transaction`
(``transaction=``): ``close`` then only finishes the file, and the owner of
the transaction (:meth:`MonteCarlo.run`) renames them all together once every
sink closed, so the trajectory and the log are both new or both as before.
Without one, each sink renames its own file when it closes.
"""

from __future__ import annotations

import csv
import os
import time
from dataclasses import dataclass
from pathlib import Path

import mdtraj as md
import numpy as np

from torsionkit.errors import InputError
from torsionkit.io import formats
from torsionkit.io.atomic import Transaction
from torsionkit.io.writer import ChunkWriter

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


def writable_formats() -> list[str]:
    """File extensions a sampler can stream frames to, e.g. ``['.dcd', '.h5', ...]``.

    Every format :class:`torsionkit.io.ChunkWriter` writes, except restart
    files (one frame) and formats that need a periodic cell (sampled frames
    have none).
    """
    return [
        ext
        for ext in formats.writable_extensions()
        if ext not in formats.SINGLE_FRAME and ext not in formats.NEEDS_BOX
    ]


class TrajectoryWriter(Reporter):
    """Stream sampled frames to a trajectory file (a Reporter over the one writer).

    Parameters
    ----------
    path : path-like
        Output file; its extension picks the format (``.dcd``, ``.xtc``,
        ``.h5``, ``.pdb`` for a multi-model PDB, ...), with the rules every
        writer of torsionkit applies.
    topology : mdtraj.Topology
        Topology of the frames (written into formats that hold one).
    transaction : torsionkit.io.Transaction, optional
        Shared with the other outputs of the run, which its owner commits;
        by default the writer renames its file itself when it closes.

    Raises
    ------
    ValueError
        If mdtraj cannot write the extension of `path`, or the format cannot
        hold a sampled trajectory (Amber restart files hold one frame; LAMMPS
        and DESMOND files need a periodic cell, which sampled frames lack).
    ImportError
        For HDF5 (``.h5``) when PyTables is not installed.
    FileNotFoundError
        If the directory of `path` does not exist.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        topology: md.Topology,
        *,
        transaction: Transaction | None = None,
    ):
        target = os.fspath(path)
        ext = formats.check_output_format(target, has_box=False)
        if ext in formats.SINGLE_FRAME:
            raise InputError(
                f"output {target!r}: {formats.SINGLE_FRAME[ext]}, a sampler writes a frame "
                "every stride steps; pick a trajectory format such as .dcd, .xtc or .nc"
            )
        self.topology = topology
        self._target = Path(target)
        self._own = transaction is None
        self._transaction = Transaction() if self._own else transaction
        self._writer = ChunkWriter(self._transaction.add(target), target)
        self.n_frames = 0

    @property
    def path(self) -> Path:
        """The target path (the file appears there when the writer closes)."""
        return self._target

    def write(self, xyz: np.ndarray, steps: np.ndarray) -> None:
        """Append frames xyz (F, N, 3) nm, taken at the given step numbers (F,)."""
        self._writer.write_xyz(xyz, self.topology, time=steps, step=steps)
        self._writer.flush()
        self.n_frames += int(np.shape(xyz)[0])

    def report(self, chunk: Chunk) -> None:
        self.write(chunk.xyz, chunk.frame_steps)

    def close(self, complete: bool = True) -> None:
        if self._writer is None:
            return
        writer, self._writer = self._writer, None
        try:
            if complete:
                writer.close()
            else:
                writer.abort()
        except BaseException:
            _finish(self._transaction, self._own, False)
            raise
        _finish(self._transaction, self._own, complete)


class CSVLog(Reporter):
    """A CSV log with one row per stored frame: step, energy, acceptance, step_size.

    ``acceptance`` is the chunk's (:class:`Chunk`): the accepted fraction of
    all production steps up to the end of the compiled call that stored the
    frame, so the rows of one call (~``config.MC_CHUNK_SECONDS``) share it.

    Parameters
    ----------
    path : path-like
        Output file (written beside, then renamed onto it).
    extra : dict, optional
        Further constant columns, e.g. ``{"temperature": 300.0}``.
    transaction : torsionkit.io.Transaction, optional
        As for :class:`TrajectoryWriter`.
    """

    columns = ("step", "energy_kj_mol", "acceptance", "step_size_deg")

    def __init__(
        self,
        path: str | os.PathLike,
        extra: dict | None = None,
        *,
        transaction: Transaction | None = None,
    ):
        self._own = transaction is None
        self._transaction = Transaction() if self._own else transaction
        tmp = self._transaction.add(path, "log")
        self._extra = dict(extra or {})
        self._handle = open(tmp, "w", newline="")  # noqa: SIM115 - open across chunks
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
        except BaseException:
            _finish(self._transaction, self._own, False)
            raise
        finally:
            self._handle = None
        _finish(self._transaction, self._own, complete)


def _finish(transaction: Transaction, own: bool, complete: bool) -> None:
    """End a sink's own transaction (rename or remove its file); a shared one is its owner's."""
    if not own:
        return
    if complete:
        transaction.commit()
    else:
        transaction.abort()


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
        self._timed = False

    def report(self, chunk: Chunk) -> None:
        bar = self._bar
        if not self._timed:
            # The first chunk holds the kernels' compilation (on a first run):
            # the rate is measured from its end, so it shows the sampling speed.
            self._timed = True
            bar.n = bar.initial = bar.last_print_n = chunk.step
            bar.start_t = bar.last_print_t = time.time()
        else:
            bar.update(chunk.step - self._done)
        self._done = chunk.step
        bar.set_postfix(acc=f"{chunk.acceptance:.2f}", refresh=True)

    def close(self, complete: bool = True) -> None:
        self._bar.close()
