"""The batch modes of the public functions: ``client=`` / ``executor=`` / ``each=``.

- :func:`torsionkit.prep` and :func:`torsionkit.dihedral_table` with
  ``each=True``: one task per input file (instead of one concatenated
  trajectory), outputs named by a pattern (``{stem}``, ``{name}``, ``{index}``);
- :func:`torsionkit.scan` with ``each=True``: one scan per frame of `frame`,
  frame `i` relaxed with child `i` of ``SeedSequence(seed)``;
- :meth:`torsionkit.MonteCarlo.run` with a backend: each chain of
  ``n_chains`` is a task, with the seed it has in-process.

Every mode runs through :func:`~torsionkit.batch.run_tasks`, with the
arguments common to all tasks sent once (``shared``), and gives task by task
the bits the in-process call gives. Output patterns, output paths, the
frame range and counts are checked here, before any task runs (one error,
not one failure per task); the rest is checked by each task, as the
function checks it for one input.
"""

from __future__ import annotations

import copy
import os

import numpy as np

from torsionkit.batch.engine import BatchSummary, run_tasks
from torsionkit.batch.patterns import output_names
from torsionkit.batch.tasks import Task
from torsionkit.errors import InputError

__all__ = [
    "TasksFailed",
    "dihedral_tables_each",
    "prep_each",
    "run_chains",
    "scan_each",
]


class TasksFailed(RuntimeError):
    """Some tasks of a call that returns one result per task failed (``summary`` has them all)."""

    def __init__(self, what: str, summary: BatchSummary):
        self.summary = summary
        first = summary.failures[0]
        super().__init__(
            f"{summary.n_failed} of {summary.n_tasks} {what} failed; first: "
            f"{first.title}: {first.reason} (the finished ones are in .summary.results)"
        )


def _paths(inputs) -> list[str]:
    if isinstance(inputs, (str, os.PathLike)):
        return [os.fspath(inputs)]
    return [os.fspath(p) for p in inputs]


def _backend_needs_each(function: str, each: bool, client, executor, unit: str) -> None:
    if not each and (client is not None or executor is not None):
        without = {
            "input": "the inputs are one concatenated trajectory",
            "frame": "frame must be one frame, scanned in this process",
        }[unit]
        raise InputError(
            f"{function} with client= or executor= runs one task per {unit}: pass each=True "
            f"(without it {without})"
        )


def _file_tasks(paths: list[str], outputs: list) -> list[Task]:
    """One task per input, titled as given; its input and output paths absolute."""
    from torsionkit.io.paths import absolute

    return [
        Task(i, p, (absolute(p), absolute(o)))
        for i, (p, o) in enumerate(zip(paths, outputs, strict=True))
    ]


# ------------------------------------------------------------------ prep
def _prep_one(payload, context):
    from torsionkit.prep import prep

    path, output = payload
    return prep(path, output, **context.shared)


def prep_each(inputs, output, options: dict, *, each, client, executor, **batch) -> BatchSummary:
    """:func:`torsionkit.prep` of each input on its own (``prep(..., each=True)``)."""
    from torsionkit._validation import as_count
    from torsionkit.io.formats import check_output_format
    from torsionkit.io.paths import absolute, check_outputs
    from torsionkit.io.stream import parse_frames

    _backend_needs_each("prep", each, client, executor, "input")
    paths = _paths(inputs)
    outputs = output_names(output, paths)
    for out in outputs:
        check_output_format(out)
    as_count(options["stride"], "stride", 1)
    as_count(options["chunk"], "chunk", 1)
    parse_frames(options["frames"])
    top = options["top"]
    check_outputs(
        inputs=[("input", paths), ("top", top if isinstance(top, (str, os.PathLike)) else None),
                ("reference", options["reference"])],
        outputs=[("output", outputs)],
    )  # fmt: skip
    return run_tasks(
        _prep_one,
        _file_tasks(paths, outputs),
        client=client,
        executor=executor,
        shared={**options, "top": absolute(top), "reference": absolute(options["reference"])},
        seed=0,
        **batch,
    )


# ------------------------------------------------------------ dihedrals
def _table_one(payload, context):
    from torsionkit.dihedrals import dihedral_table

    path, output = payload
    return dihedral_table(path, output, **context.shared)


def dihedral_tables_each(
    inputs, output, options: dict, *, each, client, executor, **batch
) -> BatchSummary:
    """:func:`torsionkit.dihedral_table` of each input on its own (``each=True``)."""
    from torsionkit.dihedrals import check_table_path
    from torsionkit.io.paths import absolute, check_outputs

    _backend_needs_each("dihedral_table", each, client, executor, "input")
    paths = _paths(inputs)
    outputs = [None] * len(paths)
    if output is not None:
        outputs = output_names(output, paths)
        for out in outputs:
            check_table_path(out)
        top = options["top"]
        check_outputs(
            inputs=[
                ("input", paths),
                ("top", top if isinstance(top, (str, os.PathLike)) else None),
            ],
            outputs=[("output", outputs)],
        )
    if (
        sum(
            [
                options["named"] is not None,
                bool(options["rotatable"]),
                options["torsions"] is not None,
            ]
        )
        != 1
    ):
        raise InputError("give exactly one of named, rotatable or torsions")
    return run_tasks(
        _table_one,
        _file_tasks(paths, outputs),
        client=client,
        executor=executor,
        shared={**options, "top": absolute(options["top"])},
        seed=0,
        **batch,
    )


# ----------------------------------------------------------------- scan
def _scan_one(payload, context):
    import mdtraj as md

    from torsionkit.scan.api import scan

    xyz, time, lengths, angles = payload
    topology, torsions, spacing, options = context.shared
    # The frame as traj[i] has it: the same coordinates, time and box.
    frame = md.Trajectory(
        xyz, topology, time=time, unitcell_lengths=lengths, unitcell_angles=angles
    )
    return scan(frame, torsions, spacing, seed=context.seed, **options)


def scan_each(
    frames, torsions, spacing, options: dict, *, each, seed, client, executor, **batch
) -> BatchSummary:
    """:func:`torsionkit.scan` of each frame of `frames` on its own (``scan(..., each=True)``)."""
    import mdtraj as md

    from torsionkit._validation import describe
    from torsionkit.errors import InputTypeError

    _backend_needs_each("scan", each, client, executor, "frame")
    if not isinstance(frames, md.Trajectory):
        raise InputTypeError(f"frame must be an mdtraj.Trajectory, got {describe(frames)}")
    if frames.n_frames == 0:
        raise InputError("frame holds no frame to scan")

    def box(values, i):
        return None if values is None else values[i : i + 1]

    tasks = (
        Task(
            i,
            f"frame {i}",
            (
                frames.xyz[i : i + 1],
                frames.time[i : i + 1],
                box(frames.unitcell_lengths, i),
                box(frames.unitcell_angles, i),
            ),
        )
        for i in range(frames.n_frames)
    )
    shared = (frames.topology, torsions, spacing, options)
    return run_tasks(
        _scan_one, tasks, seed=seed, client=client, executor=executor, shared=shared, **batch
    )


# ----------------------------------------------------------- Monte Carlo
def _chain_one(payload, context):
    sampler_, start, options = context.shared
    seed, output, log = payload
    sampler = copy.copy(sampler_)  # shallow: the molecule and force field are read only
    if seed is not None:
        # As MonteCarlo(..., seed=children[i]) would start it.
        sampler._seed_sequence = seed
        sampler.rng = np.random.default_rng(seed)
    result = sampler.run(start, output=output, log=log, progress=False, **options)
    return result, sampler.rng.bit_generator.state


def run_chains(
    sampler, frame, n_chains: int, options: dict, *, output, log, reporters, progress, **batch
):
    """``MonteCarlo.run`` with each chain a task (``client=`` or ``executor=`` given).

    Chain `i` of ``n_chains > 1`` runs with child `i` of the sampler's seed,
    exactly as in-process (:meth:`MonteCarlo.run`); ``n_chains=1`` is the plain
    run on the sampler's own generator, whose state is then advanced here as
    an in-process run advances it.
    """
    from torsionkit.io.paths import absolute

    if len(reporters):
        raise InputError(
            "reporters are not supported with client= or executor= (they would run on the workers)"
        )
    paths = {}
    if n_chains > 1:
        paths = sampler._chain_files(
            n_chains, output, log, options["checkpoint"], options["restart"], ()
        )
    outputs = [absolute(o) for o in paths.get("output", [output] * n_chains)]
    logs = [absolute(g) for g in paths.get("log", [log] * n_chains)]
    options = {**options, "checkpoint": absolute(options["checkpoint"]),
               "restart": absolute(options["restart"])}  # fmt: skip
    start = None
    if options["restart"] is None:
        start = sampler._start_xyz(frame)
        sampler._check_axes(start)
    seeds = sampler._chain_seeds(n_chains) if n_chains > 1 else [None]
    tasks = [Task(i, f"chain {i}", (seeds[i], outputs[i], logs[i])) for i in range(n_chains)]
    summary = run_tasks(
        _chain_one,
        tasks,
        seed=0,
        shared=(sampler, start, options),
        progress=progress,
        **batch,
    )
    if not summary.ok:
        raise TasksFailed("chains", summary)
    if n_chains == 1:
        result, state = summary.results[0]
        sampler.rng.bit_generator.state = state
        return result
    return [result for result, _ in summary.results]
