"""Tunable thresholds, in one place (each is read where it is used, at call time)."""

from __future__ import annotations

__all__ = [
    "BATCH_CALLS_PER_WORKER",
    "BATCH_MAX_TASKS_PER_CALL",
    "CONFORMER_MAX_ATOMS",
    "MAX_STEPS",
    "MC_CHUNK_BYTES",
    "MC_CHUNK_SECONDS",
    "MC_MAX_CHUNK_STEPS",
    "MC_SPEED_MODEL",
    "READ_CHUNK_BYTES",
]

#: Tasks a command-line batch on Dask sends in one call, at most: the scheduler's
#: round trip (~6 ms a call) is paid once for them. Fewer when the batch is small,
#: so that each worker still gets about BATCH_CALLS_PER_WORKER calls to balance.
BATCH_MAX_TASKS_PER_CALL = 4
BATCH_CALLS_PER_WORKER = 8

#: Wall time a compiled Monte Carlo call aims at, seconds: it bounds how long
#: Ctrl-C waits and how far the checkpoint lags, while keeping Python's share small.
MC_CHUNK_SECONDS = 1.0

#: Monte Carlo steps per second on one core are about this over n_atoms**1.5
#: (measured: 22 atoms ~1e6/s, 140 atoms ~1.4e5/s, 3341 atoms with a cutoff ~5e2/s).
#: Calls are sized by this model, not by a clock, so where they end, and so
#: every output, log and checkpoint, is the same on any machine.
MC_SPEED_MODEL = 1e8

#: The most steps one compiled call runs (its random numbers take 24 bytes a step).
MC_MAX_CHUNK_STEPS = 200_000

#: Memory for one call's stored frames, bytes.
MC_CHUNK_BYTES = 16 * 2**20

#: The largest step count a run accepts (the kernels count steps in int64).
MAX_STEPS = 2**53

#: The most atoms `torsionkit.conformers` takes: a drug-like molecule or a
#: peptide, not a solvated system (whose search would run for hours).
CONFORMER_MAX_ATOMS = 1_000

#: Coordinates read at a time when a command reads a whole trajectory, bytes.
READ_CHUNK_BYTES = 64 * 2**20
