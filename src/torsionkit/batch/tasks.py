"""What a batch is made of: tasks, their seeds, and the outcome of each.

A task is a picklable top-level function and a payload. The function is
called as ``fn(payload, context)`` where `context` (:class:`TaskContext`)
carries the task's number, title, its own random stream and, when the batch
keeps a work folder, a scratch folder for the files it writes. Whatever runs
it (this process, a process pool, a Dask worker on another machine), the
task sees the same context, so it gives the same result.
"""

from __future__ import annotations

import os
import pickle
import traceback
import uuid
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any

import numpy as np

__all__ = [
    "SharedBlob",
    "Task",
    "TaskContext",
    "TaskFailure",
    "as_tasks",
    "call_task",
    "call_tasks",
    "seed_sequence",
    "task_seed",
]


@dataclass
class Task:
    """One unit of a batch.

    Attributes
    ----------
    index : int
        Zero-based position in the input (a record number, a file's place on
        the command line); outputs are written in this order and the task's
        random stream is child `index` of the batch's SeedSequence.
    title : str
        What to call the task in reports (a molecule's title, a file name).
    payload : object
        The function's input; must pickle.
    error : Exception, optional
        Set when the input could not even be read (a broken SDF record): the
        task is reported failed without being run.
    """

    index: int
    title: str = ""
    payload: Any = None
    error: BaseException | None = None


@dataclass
class TaskContext:
    """What a task function is told about itself (picklable).

    ``shared`` is the batch's `shared` argument (:func:`~torsionkit.batch.run_tasks`),
    set where the task runs: it travels to each worker once, not with every task.
    """

    index: int
    title: str
    seed: np.random.SeedSequence
    scratch: str | None = None
    shared: Any = field(default=None, repr=False, compare=False)

    def rng(self) -> np.random.Generator:
        """A numpy Generator on this task's own stream."""
        return np.random.Generator(np.random.PCG64(self.seed))

    def int_seed(self) -> int:
        """This task's stream as one non-negative int (for APIs that take ``seed=int``)."""
        return int(self.seed.generate_state(1, np.uint64)[0])


@dataclass
class TaskFailure:
    """Why a task failed: exception type and message, and the traceback text."""

    index: int
    title: str
    kind: str
    message: str
    details: str = ""

    @property
    def reason(self) -> str:
        text = self.message.strip().splitlines()
        return f"{self.kind}: {text[0]}" if text else self.kind

    @classmethod
    def from_exception(cls, task_or_ctx, exc: BaseException) -> TaskFailure:
        details = "".join(traceback.format_exception(type(exc), exc, exc.__traceback__))
        return cls(task_or_ctx.index, task_or_ctx.title, type(exc).__name__, str(exc), details)


def seed_sequence(seed) -> np.random.SeedSequence:
    """The batch's root SeedSequence (:func:`torsionkit.seeding.as_seed_sequence`)."""
    from torsionkit.seeding import as_seed_sequence

    return as_seed_sequence(seed)


def task_seed(root: np.random.SeedSequence, index: int) -> np.random.SeedSequence:
    """Child `index` of `root`: equal to ``root.spawn(n)[index]`` on a fresh `root`.

    Built directly from the spawn key, so it needs neither the number of tasks
    (a record iterator may not know it) nor any shared state: a task's stream
    depends on its index only, never on which worker ran it or when.
    """
    return np.random.SeedSequence(
        root.entropy, spawn_key=(*root.spawn_key, int(index)), pool_size=root.pool_size
    )


def as_tasks(items):
    """Tasks from `items`, which may be:

    - :class:`Task` objects, used as they are;
    - records ``(number, title, mol, error)`` as :func:`torsionkit.io.molfiles.iter_records`
      yields them (numbered from 1): task ``number - 1``, failed without running
      when `error` is set;
    - ``(index, title, payload_or_exception)`` triples, zero-based;
    - anything else: a bare payload, numbered by its position (titled by
      itself if a path, else ``task N``).
    """
    for position, item in enumerate(items):
        if isinstance(item, Task):
            yield item
        elif isinstance(item, tuple) and hasattr(item, "mol") and hasattr(item, "error"):
            index, title = int(item[0]) - 1, str(item[1] or "")
            yield Task(index, title, item.mol, item.error)
        elif isinstance(item, tuple) and len(item) == 3 and isinstance(item[0], (int, np.integer)):
            index, title, value = item
            if isinstance(value, BaseException):
                yield Task(int(index), str(title or ""), None, value)
            else:
                yield Task(int(index), str(title or ""), value)
        else:  # a path names itself; anything else by its position
            title = os.fspath(item) if isinstance(item, (str, os.PathLike)) else f"task {position}"
            yield Task(position, title, item)


class SharedBlob:
    """The `shared` object of a batch pickled once, for executors that pickle every call.

    A worker process unpickles it on its first task and keeps it (by `token`)
    for the batch's other tasks, so a large molecule or force field is neither
    pickled per task on the client nor rebuilt per task on the worker.
    """

    def __init__(self, value):
        self.token = uuid.uuid4().hex
        self.data = pickle.dumps(value, protocol=5)


# Per worker process: the few most recent batches' shared objects.
_SHARED: OrderedDict = OrderedDict()
_SHARED_KEPT = 2


def _shared_value(shared):
    if not isinstance(shared, SharedBlob):
        return shared
    value = _SHARED.get(shared.token, _SHARED)
    if value is _SHARED:
        value = pickle.loads(shared.data)
        _SHARED[shared.token] = value
        while len(_SHARED) > _SHARED_KEPT:
            _SHARED.popitem(last=False)
    return value


def call_tasks(fn, shared, jobs) -> list:
    """Run several tasks in one call (one round trip to a worker): an outcome per task.

    `jobs` is a list of ``(payload, context)``; each outcome is the task's
    result or its :class:`TaskFailure`, in the same order, so a failed task
    in a group does not fail the others.
    """
    value = _shared_value(shared)
    outcomes = []
    for payload, context in jobs:
        context.shared = value
        outcomes.append(call_task(fn, payload, context))
    return outcomes


def call_task(fn, payload, context: TaskContext):
    """Run one task where it was sent; an exception comes back as a TaskFailure.

    Catching here (not on the client) keeps the reason and traceback of the
    worker, and keeps a poisoned record from being retried: retries are for
    workers that die, not for inputs that cannot work.
    """
    try:
        return fn(payload, context)
    except Exception as exc:
        return TaskFailure.from_exception(context, exc)
