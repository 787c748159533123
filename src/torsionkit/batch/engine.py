"""run_tasks: a batch of independent tasks, in input order, whatever runs them."""

from __future__ import annotations

import hashlib
import os
import pickle
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field

from torsionkit._validation import plural
from torsionkit.batch.backends import make_backend
from torsionkit.batch.progress import BatchProgress
from torsionkit.batch.tasks import (
    Task,
    TaskContext,
    TaskFailure,
    as_tasks,
    seed_sequence,
    task_seed,
)
from torsionkit.batch.workdir import WorkDir, task_key
from torsionkit.errors import InputError, TorsionkitError

__all__ = ["BatchSummary", "run_tasks"]


@dataclass
class BatchSummary:
    """What a batch did.

    Attributes
    ----------
    n_tasks, n_done, n_failed, n_resumed : int
        Tasks seen, finished, failed, and finished ones taken from the work folder.
    failures : list of TaskFailure
        In input order.
    results : list, optional
        Each task's result in input order (None for a failed one), when no
        `on_result` callback consumed them.
    seconds : float
        Wall-clock time.
    """

    n_tasks: int = 0
    n_done: int = 0
    n_failed: int = 0
    n_resumed: int = 0
    failures: list = field(default_factory=list)
    results: list | None = None
    seconds: float = 0.0

    @property
    def ok(self) -> bool:
        return self.n_failed == 0

    def __str__(self) -> str:
        resumed = f" ({self.n_resumed} from an earlier run)" if self.n_resumed else ""
        return (
            f"{self.n_done} of {plural(self.n_tasks, 'task')} done{resumed}, "
            f"{self.n_failed} failed, in {self.seconds:.1f} s"
        )


def _default_identity(task: Task) -> bytes:
    return pickle.dumps((task.title, task.payload), protocol=5)


def _with_shared(identity: Callable, shared, store) -> Callable:
    """`identity` with the digest of `shared` appended (with a work folder; pickled once)."""
    if store is None or shared is None:
        return identity
    digest = hashlib.sha256(pickle.dumps(shared, protocol=5)).digest()
    return lambda task: identity(task) + digest


def run_tasks(
    fn: Callable,
    items: Iterable,
    *,
    seed=None,
    client=None,
    executor=None,
    shared=None,
    tasks_per_call: int = 1,
    max_in_flight: int | None = None,
    workdir: WorkDir | str | os.PathLike | None = None,
    key: Callable[[Task], bytes] | None = None,
    on_result: Callable | None = None,
    on_failure: Callable | None = None,
    retries: int = 2,
    progress: bool = False,
) -> BatchSummary:
    """Run ``fn(payload, context)`` for every item, and hand back the results in input order.

    Parameters
    ----------
    fn : callable
        A picklable top-level function ``fn(payload, context) -> result``;
        `context` is a :class:`TaskContext` (index, title, ``seed`` — the
        task's own SeedSequence — and ``scratch``, a folder for files when a
        work folder is kept). The result must pickle.
    items : iterable
        :class:`Task` objects, ``(index, title, payload_or_exception)``
        records, or bare payloads. Consumed lazily: a record iterator over a
        large SDF is never all in memory.
    seed : int, numpy.random.SeedSequence or None
        Root of every task's stream: task `i` gets
        ``SeedSequence(seed).spawn(n)[i]``, so results do not depend on the
        backend, the number of workers or the order tasks finish in. None:
        fresh entropy (kept in the work folder, so a resumed run reuses it).
    client : dask.distributed.Client, optional
        Run on this Dask cluster.
    executor : concurrent.futures.Executor, optional
        Run on this executor. Neither: in this process.
    shared : object, optional
        Arguments every task needs (a molecule, a force field, options):
        sent once (pickled once for an executor, scattered once to each Dask
        worker), not with each task; a task reads it as ``context.shared``.
        Must pickle; tasks must not modify it.
    tasks_per_call : int
        Tasks sent to a worker in one call (consecutive ones), so the
        scheduler's round trip (a few ms on Dask) is paid once per call, not
        per task. Each task keeps its own seed, result, failure and work-folder
        entry: the results do not depend on it.
    max_in_flight : int, optional
        Calls submitted and not yet finished (default: two per executor
        worker, four per Dask worker thread); with the results waiting for
        their turn, this bounds memory.
    workdir : WorkDir or path, optional
        Keep each finished result there, and take results already there
        instead of rerunning their tasks (resume). The caller removes it.
    key : callable, optional
        ``key(task) -> bytes``: the identity of a task's input (default: its
        pickled title and payload). Mixed with `fn`, the seed, the index and
        `shared` (pickled) into the name of the result in the work folder, so
        a rerun with other shared arguments reuses nothing.
    on_result : callable, optional
        ``on_result(task, result)``, called in input order as results become
        available. Without it the results are returned in the summary.
    on_failure : callable, optional
        ``on_failure(task, failure)`` (a :class:`TaskFailure`), in input order.
    retries : int
        Dask: times a task is resubmitted after an error outside `fn` (an
        exception inside `fn` is a failure, not retried: it would fail again).
    progress : bool
        A tqdm bar with done, failed and in-flight counts (sent to a worker, not back).

    Returns
    -------
    BatchSummary

    Raises
    ------
    InputError, InputTypeError
        For both `client` and `executor`, a bad seed, a bad `max_in_flight`
        or `tasks_per_call`.
    """
    t0 = time.perf_counter()
    backend = make_backend(client, executor, retries)
    if max_in_flight is None:
        max_in_flight = backend.default_window()
    for name, value in (("max_in_flight", max_in_flight), ("tasks_per_call", tasks_per_call)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise InputError(f"{name} must be a positive int, got {value!r}")
    owned = workdir is not None and not isinstance(workdir, WorkDir)
    store = WorkDir(workdir).__enter__() if owned else workdir
    try:
        root = store.root_seed(seed) if store is not None else seed_sequence(seed)
        summary = BatchSummary(results=None if on_result else [])
        bar = BatchProgress(_length(items), progress)
        try:
            _Loop(
                fn,
                root,
                backend,
                max_in_flight,
                store,
                _with_shared(key or _default_identity, shared, store),
                on_result,
                on_failure,
                summary,
                bar,
                backend.share(shared),
                tasks_per_call,
            ).run(as_tasks(items))
        finally:
            bar.close()
            backend.close()
    finally:
        if owned:
            store.__exit__()
    summary.seconds = time.perf_counter() - t0
    return summary


def _length(items) -> int | None:
    try:
        return len(items)
    except TypeError:
        return None


class _Loop:
    """Submit lazily within the window; emit in input order as the head arrives."""

    def __init__(
        self,
        fn,
        root,
        backend,
        window,
        store,
        identity,
        on_result,
        on_failure,
        summary,
        bar,
        shared,
        per_call,
    ):
        self.fn, self.root, self.backend, self.window = fn, root, backend, window
        self.store, self.identity = store, identity
        self.on_result, self.on_failure = on_result, on_failure
        self.summary, self.bar = summary, bar
        self.shared, self.per_call = shared, per_call
        self.group: list = []  # (position, task, key, context) not yet submitted
        self.running: dict = {}  # backend handle -> [(position, task, key), ...]
        self.ready: dict = {}  # position -> (task, kind, value)
        self.next_position = 0
        # Without a work folder, results waiting for a slow head sit in memory.
        self.reorder_limit = 4 * window * per_call

    def run(self, tasks) -> None:
        try:
            for position, task in enumerate(tasks):
                self.summary.n_tasks += 1
                self._admit(position, task)
                while self.running and (
                    len(self.running) >= self.window
                    or (self.store is None and len(self.ready) >= self.reorder_limit)
                ):
                    self._collect()
            self._submit()
            while self.running:
                self._collect()
        except BaseException:
            self.backend.cancel_all()
            raise
        self._emit()

    def _admit(self, position: int, task: Task) -> None:
        if task.error is not None:
            failure = TaskFailure.from_exception(task, task.error)
            self._ready(position, task, "failure", failure, running=False)
            return
        key = None
        if self.store is not None:
            key = task_key(self.fn, self.root, task.index, self.identity(task))
            if self.store.has(key):
                self.summary.n_resumed += 1
                self._ready(position, task, "stored", key, running=False)
                return
        context = TaskContext(
            task.index,
            task.title,
            task_seed(self.root, task.index),
            None if key is None else self.store.scratch(key),
        )
        self.group.append((position, task, key, context))
        self.bar.started()
        if len(self.group) >= self.per_call:
            self._submit()

    def _submit(self) -> None:
        if not self.group:
            return
        jobs = [(task.payload, context) for _, task, _, context in self.group]
        handle = self.backend.submit(self.fn, self.shared, jobs)
        self.running[handle] = [(position, task, key) for position, task, key, _ in self.group]
        self.group = []

    def _collect(self) -> None:
        for handle, outcomes in self.backend.wait_any():
            members = self.running.pop(handle)
            if isinstance(outcomes, BaseException):
                outcomes = [outcomes] * len(members)  # the whole call was lost
            for (position, task, key), outcome in zip(members, outcomes, strict=True):
                self._outcome(position, task, key, outcome)

    def _outcome(self, position, task, key, outcome) -> None:
        if isinstance(outcome, TaskFailure):
            self._ready(position, task, "failure", outcome)
        elif isinstance(outcome, BaseException):
            # Lost outside fn: a worker that died more often than allowed,
            # a broken process pool, a result that would not pickle.
            self._ready(position, task, "failure", TaskFailure.from_exception(task, outcome))
        elif self.store is not None:
            self.store.save(key, outcome)
            self._ready(position, task, "stored", key)
        else:
            self._ready(position, task, "value", outcome)

    def _ready(self, position, task, kind, value, *, running: bool = True) -> None:
        self.bar.finished(kind != "failure", was_running=running)
        self.ready[position] = (task, kind, value)
        self._emit()

    def _emit(self) -> None:
        while self.next_position in self.ready:
            task, kind, value = self.ready.pop(self.next_position)
            self.next_position += 1
            if kind != "failure":
                result = self.store.load(value) if kind == "stored" else value
                try:
                    if self.on_result is not None:
                        self.on_result(task, result)
                except TorsionkitError as exc:
                    # The result cannot go into the output (a table whose
                    # columns differ from the first file's): that task failed.
                    kind, value = "failure", TaskFailure.from_exception(task, exc)
                    self.bar.unusable()
                else:
                    self.summary.n_done += 1
                    if self.summary.results is not None:
                        self.summary.results.append(result)
                    continue
            self.summary.n_failed += 1
            self.summary.failures.append(value)
            if self.summary.results is not None:
                self.summary.results.append(None)
            if self.on_failure is not None:
                self.on_failure(task, value)
