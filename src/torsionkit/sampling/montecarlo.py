"""Metropolis Monte Carlo in torsion space: the :class:`MonteCarlo` sampler.

Each step picks a move (by default one torsion, uniformly), turns it by an
angle drawn uniformly in [-step, step], and accepts with probability
min(1, exp(-ΔE / kT)). The proposal is symmetric, so the chain samples
exp(-E / kT) over the torsion angles (bond lengths and angles stay rigid).
Steps run in compiled chunks (:mod:`torsionkit.kernels.montecarlo`); Python
only reports, checkpoints and shows progress between chunks.

Random numbers come from the sampler's own numpy Generator, three doubles per
step, drawn per chunk. A checkpoint stores the Generator's state with the
coordinates and counters at a chunk boundary, so a run restarted from it
continues bit for bit as the uninterrupted run would have.

``run(..., n_chains=k)`` runs k independent chains in one compiled parallel
loop (``kernels.montecarlo.run_replicas``, whose per-row body is run_chunk's),
chain i with its own Generator from child i of the sampler's SeedSequence:
each chain is bit for bit the separate run seeded with that child.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
from dataclasses import dataclass, field
from pathlib import Path

import mdtraj as md
import numpy as np

from torsionkit import config
from torsionkit._validation import as_coordinates, as_count, as_finite_scalar, describe, plural
from torsionkit.constants import MOLAR_GAS_CONSTANT
from torsionkit.errors import InputError, InputTypeError
from torsionkit.interrupts import deferred_interrupts
from torsionkit.io.atomic import Transaction, remove_stale_temporaries
from torsionkit.io.stream import describe_atom
from torsionkit.kernels import montecarlo as _mc
from torsionkit.sampling.checkpoint import (
    checkpoint_file,
    load_checkpoint,
    restore_generator,
    save_checkpoint,
)
from torsionkit.sampling.moves import as_moves
from torsionkit.sampling.reporters import Chunk, CSVLog, ProgressBar, TrajectoryWriter
from torsionkit.seeding import as_seed_sequence, spawn_seeds
from torsionkit.topology import TorsionSet

__all__ = ["BOLTZMANN", "MonteCarlo", "SamplingResult", "check_step"]

#: Molar gas constant in kJ/(mol K), as OpenMM's MOLAR_GAS_CONSTANT_R.
BOLTZMANN = MOLAR_GAS_CONSTANT  # k_B per mole, kJ/(mol K)

_TUNE_BLOCK = 1_000
# A bond shorter than this (nm) has no direction to turn about.
_MIN_AXIS_LENGTH = 1e-6


@dataclass
class SamplingResult:
    """What a sampling run returns.

    Attributes
    ----------
    trajectory : mdtraj.Trajectory or None
        The stored frames, when no `output` file was given.
    path : pathlib.Path or None
        The output trajectory file, when one was given (see :meth:`load`).
    steps : int64 (F,)
        Step number of each stored frame (counted over production only).
    energies : float64 (F,)
        Total energy of each stored frame, kJ/mol (the force field's: no bonds
        or angles, so relative energies).
    acceptance : float
        Accepted fraction of all production steps.
    acceptance_per_torsion : float64 (T,)
        Accepted fraction of the moves that turned each torsion (nan if never tried).
    torsion_labels : list of str
        Labels of those torsions.
    step : float
        The step (half-width of the angle) used in production, degrees.
    temperature : float
        Kelvin (the lowest, for replica exchange).
    n_steps : int
        Production steps done in all (restored ones included).
    exchange_acceptance : float64 (R - 1,) or None
        Replica exchange only: accepted fraction of swaps between neighbours.
    replica_energies : float64 (R, F) or None
        Replica exchange only: energies at every temperature.
    """

    trajectory: md.Trajectory | None
    path: Path | None
    steps: np.ndarray
    energies: np.ndarray
    acceptance: float
    acceptance_per_torsion: np.ndarray
    torsion_labels: list
    step: float
    temperature: float
    n_steps: int
    exchange_acceptance: np.ndarray | None = None
    replica_energies: np.ndarray | None = None
    temperatures: np.ndarray | None = field(default=None)

    def load(self, topology=None) -> md.Trajectory:
        """The sampled frames: `trajectory`, or the output file read with mdtraj."""
        if self.trajectory is not None:
            return self.trajectory
        if topology is None:
            return md.load(str(self.path))
        return md.load(str(self.path), top=topology)


class MonteCarlo:
    """Metropolis Monte Carlo over torsion angles.

    Parameters
    ----------
    mol : torsionkit.Molecule
        The molecule (bond graph, topology).
    forcefield : torsionkit.ForceField, optional
        Energy model; default ``ForceField.steric(mol)``.
    temperature : float, default 300.0
        Kelvin.
    torsions : TorsionSet, optional
        Torsions to sample; default every rotatable bond but amide C-N bonds
        (planar: a steric model has no barrier to keep them so),
        ``mol.rotatable_torsions(exclude_amides=True, move="smaller")``;
        moving the smaller side keeps each move cheap.
    step : float, default 30.0
        Half-width of the random angle, degrees, in (0, 180]. A move may set
        its own; equilibration scales all of them.
    seed : int or numpy.random.Generator, optional
        Source of randomness; the same seed gives bit-identical runs. A
        Generator is used (and advanced) as is.
    moves : Move or list of Move, optional
        Default ``[SingleTorsion()]``; e.g. ``[SingleTorsion(0.7), BackboneShear(0.3)]``
        mixes them by weight. See :mod:`torsionkit.sampling.moves`.

    Raises
    ------
    TypeError
        If `mol` or `forcefield` are of the wrong kind, or `seed` is not an int or Generator.
    ValueError
        If the temperature is not positive, the step not in (0, 180], the
        force field is for another number of atoms, or there is nothing to turn.
    """

    n_replicas = 1

    def __init__(
        self,
        mol,
        forcefield=None,
        temperature: float = 300.0,
        torsions=None,
        step: float = 30.0,
        seed=None,
        moves=None,
    ):
        for attr in ("topology", "n_atoms", "rotatable_torsions"):
            if not hasattr(mol, attr):
                raise InputTypeError(
                    f"mol must be a torsionkit.Molecule (with .{attr}), got {describe(mol)}"
                )
        self.mol = mol
        if forcefield is None:
            from torsionkit.forcefield import ForceField

            forcefield = ForceField.steric(mol)
        if not hasattr(forcefield, "kernel_params"):
            raise InputTypeError(
                f"forcefield must be a torsionkit.ForceField, got {describe(forcefield)}"
            )
        if forcefield.n_atoms != mol.n_atoms:
            raise InputError(
                f"forcefield is for {forcefield.n_atoms} atoms, the molecule has {mol.n_atoms}"
            )
        self.forcefield = forcefield
        self._set_temperatures([temperature])
        self.step = check_step(step, "step")
        if torsions is None:
            torsions = mol.rotatable_torsions(exclude_amides=True, move="smaller")
        if not isinstance(torsions, TorsionSet):
            raise InputTypeError(f"torsions must be a TorsionSet, got {describe(torsions)}")
        self.moves = as_moves(moves)
        self._build_moves(torsions)
        if isinstance(seed, np.random.Generator):
            self._seed_sequence = None
            self.rng = seed
        else:
            # Kept to spawn independent chains from (run(n_chains=k)); default_rng of
            # SeedSequence(s) is default_rng(s), bit for bit.
            self._seed_sequence = as_seed_sequence(seed)
            self.rng = np.random.default_rng(self._seed_sequence)

    # ------------------------------------------------------------------ setup
    def _set_temperatures(self, temperatures) -> None:
        temps = []
        for n, t in enumerate(temperatures):
            name = "temperature" if len(temperatures) == 1 else f"temperatures[{n}]"
            value = as_finite_scalar(t, name)
            if value <= 0:
                raise InputError(f"{name} must be a positive number of kelvin, got {value}")
            temps.append(value)
        self.temperatures = np.array(temps, dtype=np.float64)
        self.betas = 1.0 / (BOLTZMANN * self.temperatures)

    @property
    def temperature(self) -> float:
        """Kelvin (the lowest, for replica exchange)."""
        return float(self.temperatures[0])

    def _build_moves(self, torsions) -> None:
        sets, comp_t, comp_c, comp_off, weights, steps = [], [], [], [0], [], []
        base = 0
        for move in self.moves:
            table = move.build(self.mol, torsions)
            n = len(table.components)
            if n == 0:
                continue
            sets.append(table.torsions)
            for components in table.components:
                for t, c in components:
                    comp_t.append(base + int(t))
                    comp_c.append(float(c))
                comp_off.append(len(comp_t))
                weights.append(move.weight / n)
                steps.append(self.step if move.step is None else float(move.step))
            base += len(table.torsions)
        if not weights:
            raise InputError("the molecule has no torsion to turn (no rotatable bond)")
        ts = TorsionSet.concatenate(sets)
        self.move_torsions = ts
        self._comp_torsion = np.array(comp_t, dtype=np.int64)
        self._comp_coef = np.array(comp_c, dtype=np.float64)
        self._comp_offsets = np.array(comp_off, dtype=np.int64)
        w = np.array(weights, dtype=np.float64)
        cdf = np.cumsum(w / w.sum())
        cdf[-1] = 1.0
        self._move_cdf = cdf
        self._move_steps_deg = np.array(steps, dtype=np.float64)
        # The same bond can be turned by several moves: report it once.
        keys = {}
        self._torsion_of = np.empty(len(ts), dtype=np.int64)
        for t, q in enumerate(ts.quartets.tolist()):
            key = (q[1], q[2]) if q[1] < q[2] else (q[2], q[1])
            self._torsion_of[t] = keys.setdefault(key, len(keys))
        first = {}
        for t, u in enumerate(self._torsion_of.tolist()):
            first.setdefault(u, t)
        self.torsions = ts[[first[u] for u in range(len(keys))]]

    @property
    def n_moves(self) -> int:
        """Number of elementary moves."""
        return self._move_cdf.shape[0]

    def _chunk_steps(self, stride: int) -> int:
        """Steps of one compiled call: about ``config.MC_CHUNK_SECONDS`` of work.

        Sized by the speed model ``config.MC_SPEED_MODEL / n_atoms**1.5``, a
        multiple of `stride` (unless `stride` is above the largest call) and
        within the memory for one call's frames. It depends on the system
        only, never on the clock, so the same run always ends its calls at the
        same steps (results do not depend on it in any case).
        """
        cap = config.MC_MAX_CHUNK_STEPS
        if stride > cap:
            return cap
        max_frames = max(1, config.MC_CHUNK_BYTES // (24 * self.mol.n_atoms * self.n_replicas))
        wanted = config.MC_CHUNK_SECONDS * config.MC_SPEED_MODEL / self.mol.n_atoms**1.5
        frames = min(max_frames, cap // stride, max(1, int(wanted) // stride))
        return stride * max(1, frames)

    def _kernel_args(self):
        ts = self.move_torsions
        comps = (self._comp_torsion, self._comp_coef, self._comp_offsets, self._move_cdf)
        return (ts.quartets, ts.moving, ts.offsets, ts.signs, *comps)

    # ------------------------------------------------------------- the run
    def _start_xyz(self, frame) -> np.ndarray:
        if isinstance(frame, md.Trajectory):
            if frame.n_atoms != self.mol.n_atoms:
                raise InputError(
                    f"frame has {frame.n_atoms} atoms, the molecule has {self.mol.n_atoms}"
                )
            xyz = as_coordinates(frame.xyz[0], "frame.xyz", allow_frames=False)
        else:
            xyz = as_coordinates(frame, "frame", allow_frames=False)
            if xyz.shape[0] != self.mol.n_atoms:
                raise InputError(
                    f"frame has {xyz.shape[0]} atoms, the molecule has {self.mol.n_atoms}"
                )
        return np.ascontiguousarray(xyz, dtype=np.float64)

    def _check_axes(self, xyz: np.ndarray) -> None:
        """Refuse a torsion whose axis atoms j and k coincide: it has no axis to turn about."""
        quartets = self.move_torsions.quartets
        lengths = np.linalg.norm(xyz[quartets[:, 2]] - xyz[quartets[:, 1]], axis=1)
        bad = np.flatnonzero(~(lengths > _MIN_AXIS_LENGTH))
        if bad.size:
            j, k = (int(a) for a in quartets[bad[0], 1:3])
            top = self.mol.topology
            raise InputError(
                f"atoms {describe_atom(top, j)} and {describe_atom(top, k)} coincide "
                f"({lengths[bad[0]]:.3g} nm apart): torsion {quartets[bad[0]].tolist()} has no "
                f"axis to turn about ({plural(bad.size, 'such torsion')})"
            )

    def _advance(self, xyz, n, stride, phase, scale, attempts, accepts, rngs=None):
        """Run n steps on every replica: frames (R, F, N, 3), energies (R, F), final E (R,).

        With `rngs` (independent chains: one Generator per row of `xyz`), row i
        draws its random numbers from ``rngs[i]`` alone and `scale` may be (R,).
        """
        n_frames = (phase + n) // stride - phase // stride
        r, n_atoms = xyz.shape[0], xyz.shape[1]
        if rngs is None:
            randoms = self.rng.random((r, n, 3))
        else:
            # Row i draws what a run of its own would draw: rng.random((1, n, 3)),
            # straight into its row, each row on its own thread.
            randoms = np.empty((r, n, 3), dtype=np.float64)
            _mc.draw_rows(tuple(rngs), randoms)
        out_xyz = np.empty((r, n_frames, n_atoms, 3), dtype=np.float64)
        out_e = np.empty((r, n_frames), dtype=np.float64)
        final = np.empty(r, dtype=np.float64)
        scales = np.broadcast_to(np.asarray(scale, dtype=np.float64), (r,))
        steps = np.deg2rad(np.minimum(np.multiply.outer(scales, self._move_steps_deg), 180.0))
        params = self.forcefield.kernel_params()
        args = self._kernel_args()
        if r == 1:
            _mc.run_chunk(params, xyz[0], self.betas[0], *args, steps[0], randoms[0], stride,
                          phase, out_xyz[0], out_e[0], attempts[0], accepts[0])  # fmt: skip
            final[0] = np.nan
        else:
            betas = np.broadcast_to(self.betas, (r,)).copy()
            _mc.run_replicas(params, xyz, betas, *args, steps, randoms, stride, phase,
                             out_xyz, out_e, attempts, accepts, final)  # fmt: skip
        return out_xyz, out_e, final

    def _exchange(self, xyz, energies, done, counts) -> None:
        """Replica exchange hook; plain Monte Carlo has one replica and nothing to swap."""

    def _equilibrate(self, xyz, n_steps, target, rngs=None):
        """Tune the step scale over `n_steps`: a float, or (R,) per chain with `rngs`."""
        scale = 1.0 if rngs is None else np.ones(xyz.shape[0])
        done = 0
        while done < n_steps:
            n = min(_TUNE_BLOCK, n_steps - done)
            attempts = np.zeros((xyz.shape[0], self.n_moves), dtype=np.int64)
            accepts = np.zeros_like(attempts)
            self._advance(xyz, n, n + 1, 0, scale, attempts, accepts, rngs)
            if rngs is None:
                rate = accepts.sum() / max(1, attempts.sum())
            else:
                rate = accepts.sum(axis=1) / np.maximum(1, attempts.sum(axis=1))
            # Multiplicative tuning toward the target, bounded so one block cannot overshoot.
            scale = scale * np.clip((rate + 0.01) / (target + 0.01), 0.5, 2.0)
            scale = np.minimum(scale, 180.0 / float(self._move_steps_deg.min()))
            done += n
        return float(scale) if rngs is None else scale

    def run(
        self,
        frame,
        n_steps: int,
        stride: int = 100,
        output: str | os.PathLike | None = None,
        progress: bool = True,
        checkpoint: str | os.PathLike | None = None,
        equilibrate: int = 0,
        target_acceptance: float = 0.3,
        restart: str | os.PathLike | None = None,
        log: str | os.PathLike | None = None,
        reporters=(),
        n_chains: int = 1,
        *,
        client=None,
        executor=None,
    ) -> SamplingResult | list[SamplingResult]:
        """Sample `n_steps` production steps from `frame`, storing every `stride`-th.

        Parameters
        ----------
        frame : mdtraj.Trajectory or array_like (N, 3)
            Starting conformation (frame 0 of a Trajectory), nm. Ignored with `restart`.
        n_steps : int
            Production steps in all (with `restart`, including those already done).
        stride : int, default 100
            Store a frame (and its energy) after every `stride` steps.
        output : path-like, optional
            Trajectory file (any format mdtraj writes, by extension), streamed;
            without one the frames are kept in ``result.trajectory``.
        progress : bool, default True
            Show a tqdm progress bar.
        checkpoint : path-like, optional
            ``.npz`` file rewritten after every chunk, for `restart`.
        equilibrate : int, default 0
            Steps run first, not stored, tuning the step size toward
            `target_acceptance`; production then keeps the step fixed, so
            detailed balance holds. Skipped on restart.
        target_acceptance : float, default 0.3
        restart : path-like, optional
            Continue from this checkpoint (coordinates, counters, step size and
            generator state); output holds the frames from there on. A
            temporary that a run killed while rewriting it left beside it is
            removed.
        log : path-like, optional
            CSV log: step, energy, acceptance, step size per stored frame.
        reporters : sequence, optional
            Further objects with ``report(chunk)`` and ``close(complete)``.
        n_chains : int, default 1
            Independent chains run at once, in parallel threads (one compiled
            loop over the chains). Chain i uses child i of
            ``spawn_seeds(seed, n_chains)`` (:mod:`torsionkit.seeding`), so it is
            bit for bit ``MonteCarlo(mol, forcefield, ..., seed=children[i]).run(...)``,
            equilibration included (each chain tunes its own step). A later call
            of ``run`` spawns the next children (fresh streams); with a Generator
            as seed the children are drawn from it. ``n_chains=1`` is the plain
            run on the sampler's own generator. With ``n_chains > 1``, `output`
            and `log` must contain ``{chain}`` (replaced by the chain's index,
            one file per chain); `checkpoint`, `restart` and `reporters` are not
            supported; the progress bar counts the steps of all chains.
        client : dask.distributed.Client, optional
            Run each chain as a task on this Dask cluster (the ``distributed``
            extra), through :func:`torsionkit.batch.run_tasks`: chain i still
            uses child i of the seed, so the results are bit for bit the
            in-process ones, in chain order. The sampler and the start are sent
            to each worker once; each worker writes its chain's `output`,
            `log` (and, with one chain, `checkpoint`) itself, so paths must be
            on a file system the workers share. With ``n_chains=1`` the one run
            is a task and the sampler's generator advances as in-process.
            `reporters` are refused (they would run on the workers); `progress`
            counts finished chains.
        executor : concurrent.futures.Executor, optional
            The same on any executor (a ProcessPoolExecutor: one chain per
            process, each on its own core, where in-process chains share the
            threads of one compiled loop).

        Returns
        -------
        SamplingResult, or list of SamplingResult
            One SamplingResult; with ``n_chains > 1`` a list, one per chain, by index.

        Raises
        ------
        TypeError, ValueError
            On a frame of the wrong shape, bad counts, an output extension
            mdtraj cannot write, or a checkpoint of another run; with
            ``n_chains > 1``, on replica exchange, a checkpoint, restart or
            reporters, or an output or log path without ``{chain}``; on both
            `client` and `executor`, or reporters with either.
        torsionkit.batch.TasksFailed
            With `client` or `executor`, when a chain failed on its worker (the
            reason, and the finished chains in ``.summary``).
        FileNotFoundError
            If a directory of an output or the checkpoint is missing.
        KeyboardInterrupt
            Passed on after closing the outputs, which then hold every frame
            stored so far (the last checkpoint matches them).
        """
        n_steps = _as_count(n_steps, "n_steps", minimum=0)
        stride = _as_count(stride, "stride", minimum=1)
        equilibrate = _as_count(equilibrate, "equilibrate", minimum=0)
        target = as_finite_scalar(target_acceptance, "target_acceptance")
        if not 0 < target < 1:
            raise InputError(f"target_acceptance must be in (0, 1), got {target}")
        n_chains = _as_count(n_chains, "n_chains", minimum=1)
        if client is not None or executor is not None:
            from torsionkit.batch.jobs import run_chains

            options = dict(
                n_steps=n_steps,
                stride=stride,
                checkpoint=checkpoint,
                equilibrate=equilibrate,
                target_acceptance=target,
                restart=restart,
            )
            return run_chains(
                self,
                frame,
                n_chains,
                options,
                output=output,
                log=log,
                reporters=reporters,
                progress=progress,
                client=client,
                executor=executor,
            )
        if n_chains > 1:
            options = (output, progress, checkpoint, equilibrate, target, restart, log)
            return self._run_chains(frame, n_steps, stride, *options, reporters, n_chains)
        r = self.n_replicas
        attempts = np.zeros((r, self.n_moves), dtype=np.int64)
        accepts = np.zeros_like(attempts)
        swaps = np.zeros((2, max(r - 1, 0)), dtype=np.int64)
        if restart is not None:
            state = self._restore(load_checkpoint(restart), stride, n_steps, restart)
            # A run killed while it rewrote this checkpoint left its temporary beside it.
            remove_stale_temporaries(checkpoint_file(restart))
            xyz, done, scale = state["xyz"], state["step"], state["scale"]
            attempts[:], accepts[:], swaps[:] = state["attempts"], state["accepts"], state["swaps"]
        else:
            start = self._start_xyz(frame)
            xyz = np.ascontiguousarray(np.repeat(start[None], r, axis=0))
            done = 0
            scale = self._equilibrate(xyz, equilibrate, target) if equilibrate else 1.0
        self._check_axes(xyz[0])
        chunk = self._chunk_steps(stride)
        step_deg = float(min(self.step * scale, 180.0))

        sinks, files = [], Transaction()
        kept_xyz, kept_steps, kept_e = [], [], []
        writer = None
        with _closed_at_end(sinks, files):
            if output is not None:
                writer = TrajectoryWriter(output, self.mol.topology, transaction=files)
                sinks.append(writer)
            if log is not None:
                sinks.append(CSVLog(log, {"temperature": self.temperature}, transaction=files))
            sinks.extend(reporters)
            sinks.append(ProgressBar(n_steps, done, disable=not progress))
            while done < n_steps:
                n = min(chunk, n_steps - done)
                frames, energies, final = self._advance(
                    xyz, n, stride, done, scale, attempts, accepts
                )
                self._exchange(xyz, final, done, swaps)
                first = (done // stride + 1) * stride
                frame_steps = np.arange(first, done + n + 1, stride, dtype=np.int64)
                done += n
                if writer is None:
                    kept_xyz.append(frames[0].astype(np.float32))
                kept_steps.append(frame_steps)
                kept_e.append(energies)
                report = Chunk(done, n_steps, frame_steps, frames[0], energies[0],
                               accepts[0].sum() / max(1, attempts[0].sum()), step_deg)  # fmt: skip
                # The frames and the checkpoint that matches them are written
                # together: an interrupt waits until both are.
                with deferred_interrupts():
                    for sink in sinks:
                        if sink is writer or isinstance(sink, CSVLog):
                            sink.report(report)
                    if checkpoint is not None:
                        self._save(checkpoint, xyz, done, scale, stride, attempts, accepts, swaps)
                for sink in sinks:
                    if sink is not writer and not isinstance(sink, CSVLog):
                        sink.report(report)
        return self._result(output, kept_xyz, kept_steps, kept_e, attempts, accepts, swaps,
                            step_deg, done)  # fmt: skip

    def _chain_seeds(self, n_chains: int) -> list:
        if self._seed_sequence is None:
            return spawn_seeds(self.rng, n_chains)
        return self._seed_sequence.spawn(n_chains)

    def _run_chains(self, frame, n_steps, stride, output, progress, checkpoint, equilibrate,
                    target, restart, log, reporters, k) -> list[SamplingResult]:  # fmt: skip
        """`run` with ``n_chains=k > 1``: k independent chains in one parallel loop."""
        paths = self._chain_files(k, output, log, checkpoint, restart, reporters)
        start = self._start_xyz(frame)
        self._check_axes(start)
        rngs = [np.random.default_rng(s) for s in self._chain_seeds(k)]
        xyz = np.ascontiguousarray(np.repeat(start[None], k, axis=0))
        attempts = np.zeros((k, self.n_moves), dtype=np.int64)
        accepts = np.zeros_like(attempts)
        swaps = np.zeros((2, 0), dtype=np.int64)
        scales = self._equilibrate(xyz, equilibrate, target, rngs) if equilibrate else np.ones(k)
        step_deg = [float(min(self.step * s, 180.0)) for s in scales.tolist()]
        # Memory for one call's frames is shared by the chains.
        max_frames = max(1, config.MC_CHUNK_BYTES // (24 * self.mol.n_atoms * k))
        chunk = min(self._chunk_steps(stride), stride * max_frames)
        writers, logs = [], []
        kept_xyz = [[] for _ in range(k)]
        kept_steps, kept_e = [], [[] for _ in range(k)]
        done = 0
        sinks, files = [], Transaction()
        with _closed_at_end(sinks, files):
            for path in paths.get("output", ()):
                writers.append(TrajectoryWriter(path, self.mol.topology, transaction=files))
                sinks.append(writers[-1])
            for path in paths.get("log", ()):
                logs.append(CSVLog(path, {"temperature": self.temperature}, transaction=files))
                sinks.append(logs[-1])
            bar = ProgressBar(n_steps * k, 0, disable=not progress, desc=f"sampling {k} chains")
            sinks.append(bar)
            while done < n_steps:
                n = min(chunk, n_steps - done)
                frames, energies, _ = self._advance(
                    xyz, n, stride, done, scales, attempts, accepts, rngs
                )
                first = (done // stride + 1) * stride
                frame_steps = np.arange(first, done + n + 1, stride, dtype=np.int64)
                done += n
                kept_steps.append(frame_steps)
                reports = []
                for i in range(k):
                    if not writers:
                        kept_xyz[i].append(frames[i].astype(np.float32))
                    kept_e[i].append(energies[i : i + 1])
                    reports.append(Chunk(done, n_steps, frame_steps, frames[i], energies[i],
                                         accepts[i].sum() / max(1, attempts[i].sum()),
                                         step_deg[i]))  # fmt: skip
                with deferred_interrupts():
                    for i, report in enumerate(reports):
                        for sink in (writers[i:i + 1] + logs[i:i + 1]):  # fmt: skip
                            sink.report(report)
                bar.report(Chunk(done * k, n_steps * k, frame_steps, frames[0], energies[0],
                                 accepts.sum() / max(1, attempts.sum()), step_deg[0]))  # fmt: skip
        outputs = paths.get("output", [None] * k)
        results = []
        for i in range(k):
            results.append(self._result(outputs[i], kept_xyz[i], kept_steps, kept_e[i],
                                        attempts[i : i + 1], accepts[i : i + 1], swaps,
                                        step_deg[i], done))  # fmt: skip
        return results

    def _chain_files(self, k, output, log, checkpoint, restart, reporters) -> dict:
        """Refuse what k > 1 chains cannot do; each chain's output and log paths."""
        if self.n_replicas > 1:
            raise InputError(
                f"n_chains must be 1 for {type(self).__name__} (its replicas already run "
                f"in parallel), got {k}"
            )
        for name, value in (("checkpoint", checkpoint), ("restart", restart)):
            if value is not None:
                raise InputError(f"{name} is not supported with n_chains > 1 (got {k} chains)")
        if len(reporters):
            raise InputError(f"reporters are not supported with n_chains > 1 (got {k} chains)")
        return _chain_paths(k, output, log)

    # ------------------------------------------------------ results, checkpoints
    def _result(self, output, kept_xyz, kept_steps, kept_e, attempts, accepts, swaps, step, done):
        n_atoms = self.mol.n_atoms
        steps = np.concatenate(kept_steps) if kept_steps else np.zeros(0, np.int64)
        energies = np.concatenate(kept_e, axis=1) if kept_e else np.zeros((self.n_replicas, 0))
        traj = None
        if output is None:
            xyz = np.concatenate(kept_xyz) if kept_xyz else np.zeros((0, n_atoms, 3), np.float32)
            traj = md.Trajectory(xyz, self.mol.topology, time=steps.astype(np.float64))
        att = attempts.sum(axis=0)
        acc = accepts.sum(axis=0)
        # Counts per torsion: a move counts for every torsion it turns.
        t_att = np.zeros(len(self.torsions), dtype=np.int64)
        t_acc = np.zeros(len(self.torsions), dtype=np.int64)
        for m in range(self.n_moves):
            for c in range(self._comp_offsets[m], self._comp_offsets[m + 1]):
                u = self._torsion_of[self._comp_torsion[c]]
                t_att[u] += att[m]
                t_acc[u] += acc[m]
        with np.errstate(invalid="ignore", divide="ignore"):
            per_torsion = np.where(t_att > 0, t_acc / np.maximum(t_att, 1), np.nan)
        exchange = None
        if self.n_replicas > 1:
            exchange = swaps[1] / np.maximum(swaps[0], 1)
        return SamplingResult(
            trajectory=traj,
            path=None if output is None else Path(output),
            steps=steps,
            energies=energies[0].copy(),
            acceptance=float(accepts[0].sum() / max(1, attempts[0].sum())),
            acceptance_per_torsion=per_torsion,
            torsion_labels=list(self.torsions.labels),
            step=step,
            temperature=self.temperature,
            n_steps=int(done),
            exchange_acceptance=exchange,
            replica_energies=energies if self.n_replicas > 1 else None,
            temperatures=self.temperatures.copy(),
        )

    def _fingerprint(self, stride: int) -> str:
        """SHA-256 of what a checkpoint must belong to: molecule, force field, moves, settings."""
        digest = hashlib.sha256(type(self).__name__.encode())
        top = self.mol.topology
        digest.update(" ".join(f"{a.name}:{a.element}" for a in top.atoms).encode())
        digest.update(np.asarray(self.mol.bonds, dtype=np.int64).tobytes())
        for item in self.forcefield.kernel_params():
            digest.update(np.ascontiguousarray(item).tobytes())
        ts = self.move_torsions
        for item in (ts.quartets, ts.moving, ts.offsets, ts.signs, *self._kernel_args()[4:],
                     self._move_steps_deg, self.temperatures, np.int64(stride)):  # fmt: skip
            digest.update(np.ascontiguousarray(item).tobytes())
        digest.update(str(getattr(self, "exchange_every", "")).encode())
        return digest.hexdigest()

    def _save(self, path, xyz, done, scale, stride, attempts, accepts, swaps) -> None:
        save_checkpoint(
            path,
            self.rng,
            fingerprint=np.array(self._fingerprint(stride)),
            xyz=xyz,
            step=np.int64(done),
            scale=np.float64(scale),
            stride=np.int64(stride),
            attempts=attempts,
            accepts=accepts,
            swaps=swaps,
            temperatures=self.temperatures,
            quartets=self.move_torsions.quartets,
        )

    def _restore(self, state: dict, stride: int, n_steps: int, path) -> dict:
        where = f"checkpoint {str(path)!r}"
        missing = {"fingerprint", "xyz", "step", "scale", "stride", "attempts", "accepts",
                   "swaps", "temperatures", "quartets"} - set(state)  # fmt: skip
        if missing:
            raise InputError(f"{where} lacks {', '.join(sorted(missing))}")
        xyz = np.ascontiguousarray(state["xyz"], dtype=np.float64)
        want = (self.n_replicas, self.mol.n_atoms, 3)
        if xyz.shape != want:
            raise InputError(
                f"{where} holds coordinates of shape {xyz.shape}, this run needs {want}"
            )
        if int(state["stride"]) != stride:
            raise InputError(
                f"{where} was written with stride {int(state['stride'])}, got stride {stride}"
            )
        if not np.array_equal(state["temperatures"], self.temperatures):
            raise InputError(
                f"{where} is for temperatures {np.asarray(state['temperatures']).tolist()}, "
                f"this sampler has {self.temperatures.tolist()}"
            )
        if not np.array_equal(state["quartets"], self.move_torsions.quartets):
            raise InputError(f"{where} was written for other torsions or moves")
        if state["fingerprint"] != self._fingerprint(stride):
            raise InputError(
                f"{where} belongs to another run (molecule, force field, moves or settings differ)"
            )
        if not np.isfinite(xyz).all():
            raise InputError(f"{where} holds non-finite coordinates")
        step, scale = state["step"], state["scale"]
        if not isinstance(step, int) or not 0 <= step <= config.MAX_STEPS:
            raise InputError(f"{where} holds an impossible step count {step!r}")
        if step >= n_steps:
            raise InputError(
                f"{where} is at step {step}, and the run asks for {n_steps} steps in all: "
                "nothing is left to do (ask for more steps)"
            )
        if not isinstance(scale, float) or not (0.0 < scale < np.inf):
            raise InputError(f"{where} holds an impossible step scale {scale!r}")
        for key, shape in (("attempts", (self.n_replicas, self.n_moves)),
                           ("accepts", (self.n_replicas, self.n_moves)),
                           ("swaps", (2, max(self.n_replicas - 1, 0)))):  # fmt: skip
            value = np.asarray(state[key])
            if value.shape != shape or value.dtype.kind not in "iu" or (value < 0).any():
                raise InputError(f"{where} holds impossible {key} counts")
        restore_generator(self.rng, state["rng_state"])
        return state


def _chain_paths(k: int, output, log) -> dict:
    """``{"output": [...], "log": [...]}``: each given pattern with ``{chain}`` per chain."""
    paths = {}
    for name, value in (("output", output), ("log", log)):
        if value is not None:
            if "{chain}" not in str(value):
                raise InputError(
                    f"{name} must contain '{{chain}}' with n_chains > 1 (one file per "
                    f"chain), got {str(value)!r}"
                )
            paths[name] = [Path(str(value).replace("{chain}", str(i))) for i in range(k)]
    return paths


@contextlib.contextmanager
def _closed_at_end(sinks: list, files: Transaction):
    """Close every sink in `sinks` (filled in the block) and commit `files` when the block ends.

    `files` is the one transaction of the run's outputs (trajectories and
    logs): they are renamed into place together, all or none. Complete on
    success and on Ctrl-C (the outputs keep every frame written so far, and
    the checkpoint, rewritten after every chunk, matches them); discarded on
    any other error, so no partial output is left (the last checkpoint stays,
    for a restart).
    """
    try:
        yield
    except KeyboardInterrupt:
        _close(sinks, files, True)
        raise
    except BaseException:
        _close(sinks, files, False)
        raise
    _close(sinks, files, True)


def _close(sinks, files: Transaction, complete: bool) -> None:
    """Close the sinks, then rename their files as one group if all closed (else none)."""
    error = None
    with deferred_interrupts():  # a second Ctrl-C must not split the outputs
        for sink in sinks:
            try:
                sink.close(complete and error is None)
            except Exception as exc:  # close the others first, then report
                error = error or exc
        if complete and error is None:
            files.commit()
        else:
            files.abort()
    if error is not None and complete:
        raise error


def _as_count(value, name: str, minimum: int) -> int:
    """A count of steps or chains, at most config.MAX_STEPS."""
    return as_count(value, name, minimum, config.MAX_STEPS)


def check_step(value, name: str) -> float:
    """A torsion move's half-width, degrees in (0, 180], as a float (InputError otherwise)."""
    step = as_finite_scalar(value, name)
    if not 0 < step <= 180:
        raise InputError(f"{name} must be in (0, 180] degrees, got {step}")
    return step
