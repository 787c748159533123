"""Batches: 64 conformer searches (or short MC runs) in-process against 2 local Dask workers.

Run by hand, on a quiet machine::

    python benchmarks/bench_batch.py [--job conformers] [--tasks 64] [-n 20] [--workers 2]
    python benchmarks/bench_batch.py --job mc [--tasks 64] [--steps 20000] [--workers 2]

``--job conformers`` (default): each task is one record of data/cdk2.sdf
(47 CDK2 ligands, 24-50 atoms, read through RDKit; records repeated to make
--tasks), searched by :func:`torsionkit.batch.conformers_batch` for at most
-n conformers (steric model) from the task's own seed, as
``torsionkit conformers cdk2.sdf -o out.sdf -n 20 --forcefield steric`` does
per record (the command's default for molecule files is MMFF94).

``--job mc``: each task is one molecule of data/ligands/*.pdb (the seven drug-like
ligands in turn; bonds inferred, built-in steric model): build the Molecule
and ForceField, then ``MonteCarlo.run`` for --steps steps from the task's
own seed (child i of ``SeedSequence(0)``), which is what one record of a
screening library costs. The same 64 tasks run through
:func:`torsionkit.batch.run_tasks` in this process, on a
``ProcessPoolExecutor`` and on a local Dask cluster; the results must be the
same bits everywhere (checked). Kernel loading is kept out: every backend
first runs one warm-up task per worker.

Printed: seconds, molecules per second per core, the speed-up of the
workers over in-process (goal >= 1.8x on 2 cores), the scheduler's overhead
per task (64 trivial tasks, ms) and the resident memory of a worker.
"""

from __future__ import annotations

import argparse
import os
import pickle
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from _timing import DATA

LIGANDS = sorted((DATA / "ligands").glob("*.pdb"))
CDK2 = DATA / "cdk2.sdf"


def mc_task(payload, context):
    """One molecule: Molecule, steric ForceField, a short MC run from the task's seed."""
    import mdtraj as md

    import torsionkit as tk

    path, steps = payload
    frame = md.load(str(path))
    mol = tk.Molecule.from_trajectory(frame)
    forcefield = tk.ForceField.steric(mol)
    mc = tk.MonteCarlo(mol, forcefield=forcefield, temperature=300.0, seed=context.rng())
    out = mc.run(frame, n_steps=steps, stride=max(1, steps // 10), progress=False)
    return float(out.acceptance), np.asarray(out.energies), np.asarray(out.trajectory.xyz[-1])


def trivial(payload, context):
    return context.index


def cpu_seconds() -> float:
    """User + system CPU time of this process so far."""
    import resource

    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def rss_mb() -> float:
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _parts(result) -> list:
    """A dataclass (ConformerSet) field by field: a whole pickle also encodes which
    equal objects are one object (interned strings), which a round trip changes."""
    fields = getattr(result, "__dataclass_fields__", None)
    return [getattr(result, f) for f in fields] if fields else [result]


def same_bits(a, b) -> bool:
    """Task by task (pickling a whole list also compares which objects are shared)."""
    return len(a.results) == len(b.results) and all(
        pickle.dumps(p) == pickle.dumps(q)
        for x, y in zip(a.results, b.results, strict=True)
        for p, q in zip(_parts(x), _parts(y), strict=True)
    )


def timed(run) -> tuple[float, object]:
    start = time.perf_counter()
    value = run()
    return time.perf_counter() - start, value


def conformer_jobs(n_tasks: int, n: int) -> list:
    """`n_tasks` Tasks over the records of data/cdk2.sdf, in turn."""
    from torsionkit.batch import Task, conformer_tasks

    records = list(conformer_tasks(CDK2, {"n": n, "frame": 0, "forcefield": None}))
    tasks = []
    for i in range(n_tasks):
        job = records[i % len(records)].payload
        tasks.append(Task(i, f"{job.label} #{i}", job))
    return tasks


def bench_conformers(options) -> None:
    from torsionkit.batch import local_cluster, run_tasks
    from torsionkit.batch.conformers import search_record

    n = options.tasks
    tasks = conformer_jobs(n, options.n)
    warm = tasks[: options.workers]
    load = os.getloadavg()[0]
    print(
        f"{n} tasks: conformer search, -n {options.n}, on the {min(n, 47)} CDK2 ligands of "
        f"data/cdk2.sdf (in turn); {options.workers} workers; {os.cpu_count()} cores"
    )
    run_tasks(search_record, warm, seed=0)
    cpu0 = cpu_seconds()
    t_in, ref = timed(lambda: run_tasks(search_record, tasks, seed=0))
    cpu_in = cpu_seconds() - cpu0
    t_in_trivial, _ = timed(lambda: run_tasks(trivial, range(n), seed=0))
    print(
        f"in-process      {t_in:7.2f} s  {n / t_in:7.2f} molecules/s/core  "
        f"({n / cpu_in:.2f} molecules per CPU second, {1e3 * t_in / n:.0f} ms per molecule)"
    )
    start = time.perf_counter()
    with local_cluster(options.workers) as client:
        t_start = time.perf_counter() - start
        run_tasks(search_record, warm * 2, seed=0, client=client)
        before = client.run(cpu_seconds)
        t_dask, dask_res = timed(lambda: run_tasks(search_record, tasks, seed=0, client=client))
        after = client.run(cpu_seconds)
        cpu_dask = sum(after[w] - before[w] for w in after)
        t_dask_trivial, _ = timed(lambda: run_tasks(trivial, range(n), seed=0, client=client))
        memory = client.run(rss_mb)
    same = same_bits(dask_res, ref)
    per_core = n / t_dask / options.workers
    print(
        f"dask {options.workers} workers  {t_dask:7.2f} s  {per_core:7.2f} molecules/s/core  "
        f"speed-up {t_in / t_dask:4.2f}x (goal >= 1.8x)  (same bits: {same})"
    )
    print(
        f"                {n / cpu_dask:7.2f} molecules per worker CPU second; the workers had "
        f"{cpu_dask / t_dask:.2f} of {options.workers} cores (load average before: {load:.1f})"
    )
    projected = options.workers * (n / cpu_dask) / (n / cpu_in)
    print(f"                speed-up on idle cores, from CPU time: {projected:4.2f}x")
    print(f"cluster start   {t_start:7.2f} s (scheduler + {options.workers} workers, once)")
    overhead = (t_dask - t_in / options.workers) / n
    print(
        f"overhead/task   dask {1e3 * t_dask_trivial / n:6.3f} ms ({n} trivial tasks), "
        f"in-process {1e3 * t_in_trivial / n:6.3f} ms; in this batch, wall time beyond "
        f"in-process / {options.workers}: {1e3 * overhead:.1f} ms per task"
    )
    print(
        "worker memory   "
        + ", ".join(f"{mb:.0f} MB" for mb in memory.values())
        + " peak resident (after the batch)"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", choices=("conformers", "mc"), default="conformers")
    parser.add_argument("--tasks", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20_000, help="--job mc: MC steps per task")
    parser.add_argument("-n", type=int, default=20, help="--job conformers: conformers per task")
    parser.add_argument("--workers", type=int, default=2)
    options = parser.parse_args()
    if options.job == "conformers":
        bench_conformers(options)
    else:
        bench_mc(options)


def bench_mc(options) -> None:
    from torsionkit.batch import local_cluster, run_tasks

    items = [(str(LIGANDS[i % len(LIGANDS)]), options.steps) for i in range(options.tasks)]
    warm = items[: options.workers]
    load = os.getloadavg()[0]
    n = options.tasks
    print(
        f"{n} tasks: MonteCarlo, {options.steps} steps each, on {len(LIGANDS)} ligands "
        f"(21-76 atoms); {options.workers} workers; {os.cpu_count()} cores"
    )

    run_tasks(mc_task, warm, seed=0)
    cpu0 = cpu_seconds()
    t_in, ref = timed(lambda: run_tasks(mc_task, items, seed=0))
    cpu_in = cpu_seconds() - cpu0
    t_in_trivial, _ = timed(lambda: run_tasks(trivial, range(n), seed=0))
    print(
        f"in-process      {t_in:7.2f} s  {n / t_in:7.1f} molecules/s/core  "
        f"({n / cpu_in:.1f} molecules per CPU second)"
    )

    with ProcessPoolExecutor(options.workers) as pool:
        run_tasks(mc_task, warm * 2, seed=0, executor=pool)
        t_pool, pool_res = timed(lambda: run_tasks(mc_task, items, seed=0, executor=pool))
        t_pool_trivial, _ = timed(lambda: run_tasks(trivial, range(n), seed=0, executor=pool))
    same_pool = same_bits(pool_res, ref)
    print(
        f"process pool    {t_pool:7.2f} s  speed-up {t_in / t_pool:4.2f}x  (same bits: {same_pool})"
    )

    start = time.perf_counter()
    with local_cluster(options.workers) as client:
        t_start = time.perf_counter() - start
        run_tasks(mc_task, warm * 2, seed=0, client=client)
        before = client.run(cpu_seconds)
        t_dask, dask_res = timed(lambda: run_tasks(mc_task, items, seed=0, client=client))
        after = client.run(cpu_seconds)
        cpu_dask = sum(after[w] - before[w] for w in after)
        t_dask_trivial, _ = timed(lambda: run_tasks(trivial, range(n), seed=0, client=client))
        memory = client.run(rss_mb)
    same_dask = same_bits(dask_res, ref)
    per_core = n / t_dask / options.workers
    print(
        f"dask {options.workers} workers  {t_dask:7.2f} s  {per_core:7.1f} molecules/s/core  "
        f"speed-up {t_in / t_dask:4.2f}x (goal >= 1.8x)  (same bits: {same_dask})"
    )
    print(
        f"                {n / cpu_dask:7.1f} molecules per worker CPU second; the workers had "
        f"{cpu_dask / t_dask:.2f} of {options.workers} cores (load average before: "
        f"{load:.1f})"
    )
    # On a busy machine the wall-clock ratio measures the share of the CPUs the
    # workers got; the CPU rates give what the same workers do on idle cores.
    projected = options.workers * (n / cpu_dask) / (n / cpu_in)
    print(f"                speed-up on idle cores, from CPU time: {projected:4.2f}x")
    print(f"cluster start   {t_start:7.2f} s (scheduler + {options.workers} workers, once)")
    print(
        "overhead/task   "
        f"in-process {1e3 * t_in_trivial / n:6.3f} ms, "
        f"process pool {1e3 * t_pool_trivial / n:6.3f} ms, "
        f"dask {1e3 * t_dask_trivial / n:6.3f} ms (64 trivial tasks)"
    )
    print(
        "worker memory   "
        + ", ".join(f"{mb:.0f} MB" for mb in memory.values())
        + " peak resident (after the batch)"
    )


if __name__ == "__main__":
    main()
