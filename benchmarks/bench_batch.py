"""Batches: 64 short MC runs and 64 conformer searches, in-process against 2 local workers.

Run by hand, on a quiet machine (it prints the load average)::

    python benchmarks/bench_batch.py [--job mc|conformers|chains|both] [--tasks 64] [--workers 2]
        [--steps 20000] [-n 20] [--per-call 1 4 8]

``--job mc``: each task is one molecule of data/ligands/*.pdb (the seven
drug-like ligands in turn, 21-76 atoms; bonds inferred, built-in steric
model): build the Molecule and ForceField, then ``MonteCarlo.run`` for
--steps steps from the task's own seed, which is what one record of a
screening library costs. A single chain runs on one thread (no parallel
kernel), so the in-process baseline is a one-core run: the fair case for
process parallelism.

``--job conformers``: each task is one record of data/cdk2.sdf (47 CDK2
ligands, 24-50 atoms, repeated to --tasks) searched by
:func:`torsionkit.batch.conformers_batch`'s task for at most -n conformers
(steric model). The search's replica exchange runs its replicas in numba
threads (prange), so in-process it already uses about 1.6 of the 2 cores;
it is timed both with numba's threads and with ``numba.set_num_threads(1)``,
the baseline one worker is (local workers run with NUMBA_NUM_THREADS=1).

``--job chains``: ``MonteCarlo.run(n_chains=--tasks)`` of one ligand in-process
(one compiled loop, numba threads over the chains) against the same call
with ``executor=`` and ``client=`` (a chain per task, the sampler sent once).

The first two run through :func:`torsionkit.batch.run_tasks` in this process, on a
ProcessPoolExecutor and on a local Dask cluster, with `--per-call` tasks
per call (one scheduler round trip for several records, each keeping its
seed, result and failure); the results must be the same bits everywhere
(checked). Kernel loading is kept out: every backend first runs warm-up
tasks. Printed: seconds, speed-ups over in-process (goal >= 1.8x on 2
cores), the cores each run used (CPU time / wall time), the speed-up from
CPU time, the scheduler's overhead per task (trivial tasks, ms) and the
memory of a worker.
"""

from __future__ import annotations

import argparse
import multiprocessing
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
    """User + system CPU time of this process so far (all its threads)."""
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


def timed(run, *args, **kwargs) -> tuple[float, object]:
    start = time.perf_counter()
    value = run(*args, **kwargs)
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


def compare(fn, items, options, *, one_thread_baseline: bool) -> None:
    """Time `fn` over `items` in-process, on a pool and on Dask; print the ratios."""
    import numba

    from torsionkit.batch import local_cluster, run_tasks

    n, workers = len(items), options.workers
    warm = items[: 2 * workers]
    load = os.getloadavg()
    print(f"load average before: {load[0]:.2f} {load[1]:.2f} {load[2]:.2f}; {os.cpu_count()} cores")

    def in_process(label):
        run_tasks(fn, warm, seed=0)
        cpu0 = cpu_seconds()
        seconds, result = timed(run_tasks, fn, items, seed=0)
        cpu = cpu_seconds() - cpu0
        print(
            f"  in-process{label:18s} {seconds:6.2f} s  {1e3 * seconds / n:5.1f} ms/task  "
            f"{cpu / seconds:.2f} cores used, {1e3 * cpu / n:.1f} ms CPU/task"
        )
        return seconds, cpu, result

    threads = numba.get_num_threads()
    label = f" ({threads} threads)" if one_thread_baseline else ""
    t_in, cpu_in, ref = in_process(label)
    baselines = [("in-process", t_in)]
    if one_thread_baseline:
        numba.set_num_threads(1)
        try:
            t_one, cpu_in, one = in_process(" (1 thread)")
        finally:
            numba.set_num_threads(threads)
        assert same_bits(one, ref), "one thread gave other bits"
        baselines.append(("1 thread", t_one))
    t_trivial_in, _ = timed(run_tasks, trivial, range(n), seed=0)

    def ratios(seconds) -> str:
        return ", ".join(f"{t / seconds:4.2f}x vs {name}" for name, t in baselines)

    overheads = {"in-process": 1e3 * t_trivial_in / n}
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(workers, mp_context=spawn) as pool:
        run_tasks(fn, warm * 2, seed=0, executor=pool)
        for per_call in options.per_call:
            batch = dict(seed=0, executor=pool, tasks_per_call=per_call)
            seconds, got = timed(run_tasks, fn, items, **batch)
            print(
                f"  process pool, {per_call} per call {seconds:6.2f} s  {ratios(seconds)}  "
                f"(same bits: {same_bits(got, ref)})"
            )
            trivial_s, _ = timed(run_tasks, trivial, range(n), **batch)
            overheads[f"pool/{per_call}"] = 1e3 * trivial_s / n
    start = time.perf_counter()
    with local_cluster(workers) as client:
        t_start = time.perf_counter() - start
        run_tasks(fn, warm * 2, seed=0, client=client)
        for per_call in options.per_call:
            before = client.run(cpu_seconds)
            batch = dict(seed=0, client=client, tasks_per_call=per_call)
            seconds, got = timed(run_tasks, fn, items, **batch)
            after = client.run(cpu_seconds)
            cpu = sum(after[w] - before[w] for w in after)
            # On idle cores each worker keeps its rate, and so does the one-thread
            # in-process run: the speed-up is workers x (its CPU / the workers' CPU).
            from_cpu = workers * cpu_in / cpu
            print(
                f"  dask {workers} workers, {per_call} per call {seconds:6.2f} s  "
                f"{ratios(seconds)}  (same bits: {same_bits(got, ref)})\n"
                f"      workers used {cpu / seconds:.2f} cores, {1e3 * cpu / n:.1f} ms CPU/task; "
                f"from CPU time {from_cpu:4.2f}x (vs one thread in-process, on idle cores)"
            )
            trivial_s, _ = timed(run_tasks, trivial, range(n), **batch)
            overheads[f"dask/{per_call}"] = 1e3 * trivial_s / n
        memory = client.run(rss_mb)
    print(
        "  overhead/task (trivial tasks, ms, per call): "
        + ", ".join(f"{k} {v:.3f}" for k, v in overheads.items())
    )
    print(
        f"  cluster start {t_start:.2f} s; worker memory "
        + ", ".join(f"{mb:.0f} MB" for mb in memory.values())
        + " peak resident"
    )


def bench_chains(options) -> None:
    """``MonteCarlo.run(n_chains=k)`` in-process (one compiled loop, numba threads over the
    chains) against the same call with ``executor=`` / ``client=`` (a chain per task)."""
    import mdtraj as md

    import torsionkit as tk
    from torsionkit.batch import local_cluster

    frame = md.load(str(DATA / "ligands" / "diazepam.pdb"))
    mol = tk.Molecule.from_trajectory(frame)
    k, steps = options.tasks, options.steps
    run = dict(n_steps=steps, stride=max(1, steps // 10), n_chains=k, progress=False)
    print(
        f"MonteCarlo.run(n_chains={k}, n_steps={steps}) of diazepam ({mol.n_atoms} atoms); "
        f"load average before: {os.getloadavg()[0]:.2f}"
    )

    def chains(**backend):
        return tk.MonteCarlo(mol, seed=0).run(frame, **run, **backend)

    def same(a, b) -> bool:
        return all(
            x.energies.tobytes() == y.energies.tobytes()
            and x.trajectory.xyz.tobytes() == y.trajectory.xyz.tobytes()
            for x, y in zip(a, b, strict=True)
        )

    chains()
    cpu0 = cpu_seconds()
    t_in, ref = timed(chains)
    cores = (cpu_seconds() - cpu0) / t_in
    print(f"  in-process, one loop over the chains {t_in:6.2f} s  {cores:.2f} cores used")
    spawn = multiprocessing.get_context("spawn")
    with ProcessPoolExecutor(options.workers, mp_context=spawn) as pool:
        chains(executor=pool)
        seconds, got = timed(chains, executor=pool)
        print(
            f"  process pool, a chain per task     {seconds:6.2f} s  {t_in / seconds:4.2f}x  "
            f"(same bits: {same(got, ref)})"
        )
    with local_cluster(options.workers) as client:
        chains(client=client)
        seconds, got = timed(chains, client=client)
        print(
            f"  dask {options.workers} workers, a chain per task   {seconds:6.2f} s  "
            f"{t_in / seconds:4.2f}x  (same bits: {same(got, ref)})"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--job", choices=("mc", "conformers", "chains", "both"), default="both")
    parser.add_argument("--tasks", type=int, default=64)
    parser.add_argument("--steps", type=int, default=20_000, help="--job mc: MC steps per task")
    parser.add_argument("-n", type=int, default=20, help="--job conformers: conformers per task")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--per-call", type=int, nargs="+", default=[1, 4])
    options = parser.parse_args()
    if options.job in ("mc", "both"):
        items = [(str(LIGANDS[i % len(LIGANDS)]), options.steps) for i in range(options.tasks)]
        print(
            f"{options.tasks} short MC runs ({options.steps} steps, one chain: one thread) on "
            f"{len(LIGANDS)} ligands of 21-76 atoms; {options.workers} workers"
        )
        compare(mc_task, items, options, one_thread_baseline=False)
    if options.job in ("conformers", "both"):
        from torsionkit.batch.conformers import search_record

        print(
            f"{options.tasks} conformer searches (-n {options.n}, steric) of the CDK2 ligands of "
            f"data/cdk2.sdf; {options.workers} workers"
        )
        tasks = conformer_jobs(options.tasks, options.n)
        compare(search_record, tasks, options, one_thread_baseline=True)
    if options.job == "chains":
        bench_chains(options)


if __name__ == "__main__":
    main()
