"""Many inputs, one task each: the batch options of the subcommands and their runner.

A subcommand opts in with :func:`add_batch_options` and starts ``run`` with
``if is_batch(args): return run_batch(args, single=run)``. The batch then runs
``single`` once per input, on a copy of the arguments in which the input
is that one file, each output is a file in the task's scratch folder, and the
seed is the task's own (child `i` of ``SeedSequence(--seed)``). An input is a
file, or one record of a molecule file that holds several (an SDF of many
molecules is many inputs, in file order; ``args.record`` is then that
:class:`~torsionkit.io.molfiles.MolRecord`, and a record RDKit cannot read
fails, by its number and title, without stopping the others). Outputs:

- per input (``sample -o``, ``prep -o``, ``scan -o/--csv/--json/--plot``,
  ``set -o``): the option is a pattern, ``-o 'out/{stem}.dcd'`` (fields
  ``{stem}``, ``{name}``, ``{index}``, ``{record}``, ``{title}``), needed when there is more
  than one input;
- combined (``dihedrals -o``): one table in input order, with a ``file``
  column; with a pattern, one table per input instead.

Finished tasks are kept in ``.OUT.torsionkit-work/`` next to the output, so
the same command run again after an interruption continues where it stopped.
The outputs appear when the batch ends; the work folder is removed when every
task succeeded. Exit status 0: all succeeded; 1: some failed (listed on stderr
and in ``--failures``); 2: a bad command line.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import os
import pickle
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

from torsionkit import config
from torsionkit._validation import plural
from torsionkit.batch.patterns import output_fields, output_names, pattern_fields
from torsionkit.cli import EXIT_OK, EXIT_SOME_FAILED, CommandError
from torsionkit.cli._common import count
from torsionkit.errors import InputError

__all__ = [
    "BatchSpec",
    "add_batch_options",
    "batch_client",
    "is_batch",
    "run_batch",
    "run_cli_task",
]

# Arguments that say how to run the batch, not what it computes: they are not
# part of a task's identity, so a rerun on more workers still resumes.
_CONTROL = ("workers", "scheduler", "failures", "dashboard", "no_progress", "debug", "each")

# Options naming a file every task reads: its size and time are part of a
# task's identity, so a rerun after the file changed does not resume.
_SHARED_FILES = ("top", "reference")


@dataclass(frozen=True)
class BatchSpec:
    """How a subcommand's arguments map onto a batch.

    Attributes
    ----------
    command : str
        Subcommand name (messages, and the identity of its tasks).
    inputs : str
        Dest of the input positional: ``"input"`` (one file; made to take
        several) or ``"inputs"`` (already several, concatenated; batches need
        ``--each``).
    per_input : dict
        Dest of each per-input output option -> ``"trajectory"`` or ``"file"``.
    combined : str, optional
        Dest of the one output the tasks' tables are merged into (dihedrals).
    not_in_batch : tuple of str
        Options refused in a batch (``--restart``: a batch resumes by itself).
    seed : str, optional
        Dest of the seed option.
    kept_fields : dict
        Pattern field the batch leaves for the command -> dest of its count
        (``{"chain": "chains"}``: ``sample -o 'x{chain}.dcd' --chains K`` writes
        K files per input, all moved into place).
    sdf_of_molecules_only : bool
        A trajectory output may be an ``.sdf`` only for molecule-file inputs
        (``prep``, which keeps their chemistry); else for any input.
    """

    command: str
    inputs: str = "input"
    per_input: dict = field(default_factory=dict)
    combined: str | None = None
    not_in_batch: tuple = ()
    seed: str | None = None
    sdf_of_molecules_only: bool = False
    kept_fields: dict = field(default_factory=dict)


def add_batch_options(parser: argparse.ArgumentParser, spec: BatchSpec) -> None:
    """--workers, --scheduler, --dashboard, --failures (and --each); IN takes many files."""
    example = "out/{stem}.csv" if spec.combined else "out/{stem}.xtc"
    group = parser.add_argument_group(
        "many inputs (one task per file; see docs/scaling.md)",
        "An SDF of several molecules is many inputs, one per record. Outputs per\n"
        f"input are patterns: -o '{example}' ({{stem}}, {{name}} with its suffix,\n"
        "{index} from 0 over all inputs, {record} from 1 in its file, {title} the\n"
        "record's title). A rerun of an interrupted\n"
        "batch continues it. Exit status 1 when some inputs failed (listed on\n"
        "stderr and in --failures).",
    )
    if spec.inputs == "input":
        # The single-file positional becomes IN...; is_batch() turns one file
        # back into a path, so the single-file code path is unchanged.
        for action in parser._actions:
            if action.dest == "input":
                action.nargs = "+"
                action.help = "input file(s); several run as a batch, one task each"
    else:
        group.add_argument(
            "--each",
            action="store_true",
            help="one task per input file instead of one concatenated trajectory",
        )
    group.add_argument(
        "--workers",
        type=count(1),
        metavar="N",
        help="run on a local Dask cluster of N worker processes (127.0.0.1 only)",
    )
    group.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="run on this Dask scheduler (tcp:// or tls://; TLS from Dask's configuration)",
    )
    group.add_argument(
        "--dashboard",
        metavar="HOST:PORT",
        help="with --workers: serve Dask's dashboard here (default: no dashboard)",
    )
    group.add_argument(
        "--failures", metavar="FILE", help="write the inputs that failed here, one per line"
    )
    if not any(a.dest == "no_progress" for a in parser._actions):
        group.add_argument("--no-progress", action="store_true", help="no progress bar")
    parser.set_defaults(batch_spec=spec, record=None, in_task=False)


def is_batch(args) -> bool:
    """Whether `args` ask for a batch; for one plain input, ``args.input`` becomes its path.

    Raises
    ------
    CommandError
        For batch options that contradict each other or the subcommand.
    """
    spec: BatchSpec = args.batch_spec
    inputs = getattr(args, spec.inputs)
    if args.in_task or isinstance(inputs, (str, os.PathLike)):  # a task's own, or one input
        return False
    asked = [f"--{d}" for d in ("workers", "scheduler", "failures") if getattr(args, d, None)]
    if args.workers is not None and args.scheduler is not None:
        raise CommandError("give --workers or --scheduler, not both")
    if args.dashboard is not None and args.workers is None:
        raise CommandError("--dashboard is for the local cluster of --workers")
    from torsionkit.cli._common import several_molecules

    if any(several_molecules(p) for p in inputs):
        return True  # many molecules: one task per record
    patterned = _patterned(args, spec)
    if spec.inputs == "inputs":
        concatenated = "add --each (without it the inputs are one concatenated trajectory)"
        if not args.each and asked:
            raise CommandError(f"{asked[0]} runs one task per input file: {concatenated}")
        if not args.each and patterned and len(inputs) > 1:
            option, value = _option(patterned[0]), getattr(args, patterned[0])
            raise CommandError(f"{option} {value!r} names one file per input: {concatenated}")
        if args.each:
            return True
    elif len(inputs) > 1 or asked:
        return True
    # One input, run as it is: a pattern (lib/*.pdb that matched one file) is
    # filled in for it, not written with its braces.
    for dest in patterned:
        option = _option(dest)
        (name,) = _pattern_names(option, getattr(args, dest), [(inputs[0], None)], spec.kept_fields)
        setattr(args, dest, name)
    if spec.inputs == "input":
        args.input = inputs[0]
    return False


def _patterned(args, spec: BatchSpec) -> list[str]:
    """The dests of the outputs that hold a pattern field (``{stem}``, ...)."""
    found = []
    for dest in (*spec.per_input, spec.combined):
        value = getattr(args, dest, None) if dest else None
        if value is None:
            continue
        if output_fields(value, _option(dest)):
            found.append(dest)
    return found


@dataclass
class _Payload:
    single: object
    arguments: dict
    spec: BatchSpec
    path: str
    names: dict  # dest -> file name inside the task's scratch folder
    record: object = None  # a MolRecord (text only) of a file of several molecules


def run_cli_task(payload: _Payload, context):
    """One input of a batch: ``single`` on that file, outputs in the task's scratch folder.

    Returns ``(scratch, files, stdout)`` (the output files by dest); runs on a worker.
    """
    spec = payload.spec
    args = argparse.Namespace(**payload.arguments)
    for dest in _CONTROL:  # the task itself runs here, as one plain input
        setattr(args, dest, None)
    args.each = args.debug = False
    args.no_progress = True
    setattr(args, spec.inputs, payload.path if spec.inputs == "input" else [payload.path])
    args.record = payload.record
    args.in_task = True
    files = {}
    for dest, name in payload.names.items():
        files[dest] = os.path.join(context.scratch, name)
        setattr(args, dest, files[dest])
    if spec.seed is not None:
        setattr(args, spec.seed, context.int_seed())
    captured = io.StringIO()
    with contextlib.redirect_stdout(captured):
        status = payload.single(args)
    if status not in (None, 0):
        raise RuntimeError(f"{spec.command} exited with status {status}: {captured.getvalue()}")
    return context.scratch, files, captured.getvalue()


def _pattern_names(option: str, pattern: str, units: list, kept: tuple = ()) -> list[str]:
    """The output name of each input ``(path, record or None)``; `kept` fields stay as written."""
    names = output_names(
        pattern,
        [p for p, _ in units],
        option,
        records=[None if r is None else r.index for _, r in units],
        titles=_titles(units) if "title" in pattern_fields(pattern, option) else None,
        labels=[p if r is None else r.label(p) for p, r in units],
        kept=tuple(kept),
    )
    from torsionkit.io.atomic import check_output_path

    inputs = {Path(p).resolve() for p, _ in units}
    for name in names:
        if Path(name).resolve() in inputs:
            raise CommandError(f"{option} {name} would overwrite an input")
        check_output_path(name, option)
    return names


def _titles(units: list) -> list:
    """Each input's record title: a record's own, a one-record molecule file's, else None."""
    from torsionkit.cli._common import is_molecule_file
    from torsionkit.io.molfiles import iter_records

    titles = []
    for path, record in units:
        if record is None and is_molecule_file(path):
            record = next(iter_records(path), None)
        titles.append(None if record is None else record.title)
    return titles


def _tasks_per_call(client, n_tasks: int) -> int:
    """Tasks per Dask call: up to the configured number, each worker still getting several calls."""
    if client is None:
        return 1
    workers = max(1, sum(client.nthreads().values()))
    per_worker = n_tasks // (workers * config.BATCH_CALLS_PER_WORKER)
    return max(1, min(config.BATCH_MAX_TASKS_PER_CALL, per_worker))


def _expand(source: str, final: str, args, spec: BatchSpec) -> list:
    """(source, final) pairs of one output: one pair, or one per value of a kept field."""
    pairs = [(source, final)]
    for name, dest in spec.kept_fields.items():
        token = "{" + name + "}"
        pairs = [
            (s.replace(token, str(i)), f.replace(token, str(i)))
            for s, f in pairs
            for i in range(getattr(args, dest) if token in f else 1)
        ]
    return pairs


def _units(inputs: list[str]) -> list:
    """``(path, record or None)`` per input: a file, or each record of a file of many."""
    from torsionkit.cli._common import several_molecules
    from torsionkit.io.molfiles import MolRecord, iter_records

    units: list = []
    for path in inputs:
        if not several_molecules(path):
            units.append((path, None))
            continue
        for rec in iter_records(path):
            # the text travels to the task, not the Mol; the error stays here
            text = MolRecord(rec.index, rec.title, None, None, rec.block)
            units.append((path, (text, rec.error)))
    return units


def _option(dest: str) -> str:
    """The command-line option of an argument's dest: ``-o`` for output, else ``--the-name``."""
    return "-o" if dest == "output" else "--" + dest.replace("_", "-")


def _plan(args, spec: BatchSpec, units: list):
    """Final names per input and dest; the one output that names the work folder.

    A combined output given as a pattern (``dihedrals -o 'out/{stem}.csv'``) is
    written per input instead; ``combined`` is then None.
    """
    for dest in spec.not_in_batch:
        if getattr(args, dest, None):
            option = _option(dest)
            raise CommandError(f"{option} is for one input; a batch resumes by itself when rerun")
    per_input = dict(spec.per_input)
    combined = spec.combined
    if combined is not None and combined in _patterned(args, spec):
        per_input[combined], combined = "file", None
    finals: dict = {}
    for dest, kind in per_input.items():
        pattern = getattr(args, dest, None)
        if pattern is None:
            continue
        option = _option(dest)
        finals[dest] = _pattern_names(option, pattern, units, spec.kept_fields)
        if kind == "trajectory":
            from torsionkit.cli._common import check_structure_output, is_molecule_file

            for (path, _), name in zip(units, finals[dest], strict=True):
                molecules = is_molecule_file(path) or not spec.sdf_of_molecules_only
                check_structure_output(name, option, sdf=molecules)
    # No two outputs of one input on one file (-o and --log with one pattern).
    for i in range(len(units)):
        seen: dict = {}
        for dest, paths in finals.items():
            where = Path(paths[i]).resolve()
            if where in seen:
                raise CommandError(
                    f"{seen[where]} and {_option(dest)} name one file, {paths[i]}, for input "
                    f"{units[i][0]}: give each output a name of its own"
                )
            seen[where] = _option(dest)
    anchor = None
    if combined is not None:
        anchor = getattr(args, combined)
        ext = Path(anchor).suffix.lower()
        if ext not in (".csv", ".npz"):
            raise CommandError(f"-o {anchor!r} must end in .csv or .npz")
        from torsionkit.io.atomic import check_output_path

        check_output_path(anchor, "-o")
    else:
        anchor = next((getattr(args, d) for d in per_input if getattr(args, d, None)), None)
    if anchor is None:
        raise CommandError("nothing to write: give an output")
    return finals, anchor, combined


def _identity(payload: _Payload) -> bytes:
    """The arguments that change results, and the files as they are now (or the record's text)."""
    arguments = {k: v for k, v in sorted(payload.arguments.items()) if k not in (*_CONTROL, "func")}
    if payload.record is not None:
        source = (os.path.abspath(payload.path), payload.record.index, payload.record.block)
    else:
        source = _file_state(payload.path)
    shared = [_file_state(arguments[d]) for d in _SHARED_FILES if arguments.get(d) is not None]
    return pickle.dumps((payload.spec.command, repr(arguments), source, shared), protocol=5)


def _file_state(path: str) -> tuple:
    """A file's name, size and modification time: a rewritten file reads as another.

    A missing file is its name alone (the task then fails and says so).
    """
    try:
        stat = os.stat(path)
    except OSError:
        return (os.path.abspath(path),)
    return os.path.abspath(path), stat.st_size, stat.st_mtime_ns


class _Table:
    """dihedrals: the tasks' tables merged into one, in input order, with a file column."""

    def __init__(self, path: str):
        self.path, self.npz = path, path.lower().endswith(".npz")
        self.header = None
        self.handle = None
        self.parts: list = []

    def add(self, task, files) -> None:
        source = files["output"]
        if self.npz:
            import numpy as np

            with np.load(source) as data:
                part = {k: data[k] for k in data.files}
            labels = list(part["labels"])
        else:
            with open(source) as handle:
                first = handle.readline().rstrip("\n")
                rows = handle.read()
            labels = first.split(",")[1:]
        if self.header is None:
            self.header = labels
            if not self.npz:
                self.handle.write("file," + first + "\n")
        elif labels != self.header:
            raise InputError(
                f"{task.title}: its columns differ from the first input's "
                f"({_difference(labels, self.header)}); write one table per input with a "
                f"pattern such as "
                f"-o 'out_{{index}}{Path(self.path).suffix}'"
            )
        if self.npz:
            self.parts.append((task.title, part))
            return
        buffer = io.StringIO()
        writer = csv.writer(buffer, lineterminator="")
        writer.writerow([task.title])
        prefix = buffer.getvalue() + ","
        self.handle.writelines(prefix + line + "\n" for line in rows.splitlines() if line)

    def finish_npz(self, tmp) -> None:
        import numpy as np

        first = self.parts[0][1]
        np.savez(
            tmp,
            angles=np.concatenate([p["angles"] for _, p in self.parts], axis=0),
            frames=np.concatenate([p["frames"] for _, p in self.parts]),
            file_index=np.concatenate(
                [np.full(len(p["frames"]), i, np.int64) for i, (_, p) in enumerate(self.parts)]
            ),
            files=np.array([t for t, _ in self.parts]),
            quartets=first["quartets"],
            labels=first["labels"],
        )


def _difference(labels: list, first: list) -> str:
    """Where two tables' columns part: the first column that differs, or the counts."""
    for n, (mine, theirs) in enumerate(zip(labels, first, strict=False)):
        if mine != theirs:
            return f"column {n + 1} is {mine} here, {theirs} there"
    return f"{plural(len(labels), 'column')} here, {len(first)} there"


class _NothingToWrite(Exception):
    pass


@contextlib.contextmanager
def batch_client(args):
    """The Dask client that --workers or --scheduler ask for (closed after), else None."""
    if args.workers is not None:
        from torsionkit.batch import local_cluster

        with local_cluster(args.workers, dashboard=args.dashboard) as client:
            yield client
    elif args.scheduler is not None:
        from torsionkit.batch import connect

        client = connect(args.scheduler)
        try:
            yield client
        finally:
            client.close()
    else:
        yield None


def _link_or_copy(source: str, target) -> None:
    """`target` (a new name) as a hard link to `source`, or a copy where links cannot be made."""
    try:
        os.link(source, target)
    except OSError:
        shutil.copyfile(source, target)


def run_batch(args, *, single) -> int:
    """Run ``single`` once per input of `args` as a batch; returns the exit status."""
    from torsionkit.batch import Task, WorkDir, run_tasks, work_folder_for
    from torsionkit.cli._common import MMFF, is_molecule_file, needs_molecule_file
    from torsionkit.io.atomic import atomic_output
    from torsionkit.io.paths import absolute

    spec: BatchSpec = args.batch_spec
    inputs = [os.fspath(p) for p in getattr(args, spec.inputs)]
    for path in inputs:
        if not Path(path).is_file():
            raise CommandError(f"input {path!r} does not exist")
        if getattr(args, "forcefield", None) in MMFF and not is_molecule_file(path):
            raise needs_molecule_file(args.forcefield, f"input {path!r}: ")
    units = _units(inputs)
    if not units:
        raise CommandError(f"{', '.join(inputs)}: no molecule records")
    plain = [(p, None if r is None else r[0]) for p, r in units]
    finals, anchor, combined = _plan(args, spec, plain)
    if args.failures:  # before any task runs, as every other output
        from torsionkit.io.paths import check_outputs, file_identity

        check_outputs(inputs={"IN": inputs}, outputs={"--failures": args.failures})
        outputs = {_option(d): paths for d, paths in finals.items()}
        if combined is not None:
            outputs[_option(combined)] = [anchor]
        failures = file_identity(args.failures)
        for option, paths in outputs.items():
            if failures in {file_identity(p) for p in paths}:
                raise CommandError(f"--failures {args.failures!r} is also a file of {option}")
    # Each task gets its own input (run_cli_task), not the list of all of
    # them: a payload stays small at 10^5 inputs, and an input added to the
    # list does not change the other tasks' identities.
    arguments = {k: v for k, v in vars(args).items() if k not in (*_CONTROL, spec.inputs)}
    # A worker may run in another directory (a cluster's): the files it reads
    # are named absolutely, and so is the work folder it writes into.
    for dest in _SHARED_FILES:
        if arguments.get(dest) is not None:
            arguments[dest] = absolute(arguments[dest])
    names = {dest: Path(paths[0]).name for dest, paths in finals.items()}
    if combined is not None:
        names[combined] = "table" + Path(anchor).suffix.lower()
    tasks = []
    for i, (path, record) in enumerate(units):
        if record is None:
            tasks.append(Task(i, path, _Payload(single, arguments, spec, absolute(path), names)))
        else:
            text, error = record
            payload = _Payload(single, arguments, spec, absolute(path), names, text)
            tasks.append(Task(i, text.label(path), payload, error))
    for dest, paths in finals.items():  # each task's file keeps its final name's extension
        for task, final in zip(tasks, paths, strict=True):
            task.payload.names = {**task.payload.names, dest: Path(final).name}

    moves: list = []
    table = _Table(anchor) if combined is not None else None

    def on_result(task, result) -> None:
        _, files, _ = result
        if table is not None:
            table.add(task, files)
        for dest, paths in finals.items():
            moves.extend(_expand(files[dest], paths[task.index], args, spec))

    def on_failure(task, failure) -> None:
        print(
            f"torsionkit {spec.command}: input {task.index + 1} of {len(tasks)} ({task.title}) "
            f"failed: {failure.reason}",
            file=sys.stderr,
        )

    seed = getattr(args, spec.seed) if spec.seed else 0
    # the work folder's name holds no field a task fills in ({chain}: the sampler would)
    folder = anchor
    for name in spec.kept_fields:
        folder = folder.replace("{" + name + "}", name)
    folder = work_folder_for(absolute(folder))
    with batch_client(args) as client, WorkDir(folder) as workdir:
        common = dict(
            seed=seed,
            client=client,
            workdir=workdir,
            key=lambda task: _identity(task.payload),
            on_result=on_result,
            on_failure=on_failure,
            progress=not args.no_progress,
            tasks_per_call=_tasks_per_call(client, len(tasks)),
        )
        if table is None:
            summary = run_tasks(run_cli_task, tasks, **common)
        else:
            try:
                with atomic_output(anchor) as tmp:
                    with open(tmp, "w") as table.handle:
                        summary = run_tasks(run_cli_task, tasks, **common)
                    if table.header is None:
                        raise _NothingToWrite
                    if table.npz:
                        os.unlink(tmp)
                        table.finish_npz(tmp)
            except _NothingToWrite:
                pass
        for source, final in moves:
            # Linked (or copied), never moved out of the work folder: a batch
            # stopped in this loop keeps every finished task's files for its rerun.
            with atomic_output(final) as tmp:
                _link_or_copy(source, tmp)
        if args.failures:
            with atomic_output(args.failures) as tmp, open(tmp, "w") as handle:
                handle.writelines(f"{f.title}\n" for f in summary.failures)
    if summary.ok:
        workdir.remove()
    if summary.n_done == 0:
        wrote = "nothing"
    elif table is not None:
        wrote = anchor
    else:  # the patterns, and how many files they made
        wrote = f"{plural(len(moves), 'file')} as " + ", ".join(getattr(args, d) for d in finals)
    line = f"torsionkit {spec.command}: {summary}; wrote {wrote}"
    if not summary.ok:
        line += (
            f"; the same command again retries the {plural(summary.n_failed, 'failed input')} only "
            f"(finished ones are kept in {workdir.path})"
        )
    print(line)
    return EXIT_OK if summary.ok else EXIT_SOME_FAILED
