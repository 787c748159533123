"""Batches: many independent tasks (files, SDF records) in this process, on a
concurrent.futures executor, or on a Dask cluster, with the same result whatever runs them.

- :func:`run_tasks`: the engine (seeds by task index, input order, failures
  reported not fatal, bounded tasks in flight, resume from a work folder);
- :class:`Task`, :class:`TaskContext`, :class:`TaskFailure`: what a batch is made of;
- :class:`WorkDir`: finished results on disk;
- :func:`conformers_batch`: :func:`torsionkit.conformers` on every record of SDF files;
- ``client=`` / ``executor=`` of :func:`torsionkit.prep`, :func:`torsionkit.dihedral_table`,
  :func:`torsionkit.scan` (with ``each=True``) and :meth:`torsionkit.MonteCarlo.run`
  (:mod:`torsionkit.batch.jobs`); :class:`TasksFailed` when chains fail on workers;
- :func:`local_cluster`, :func:`connect`: Dask clients (the ``distributed`` extra).
"""

from torsionkit.batch.backends import connect, local_cluster, require_distributed
from torsionkit.batch.conformers import ConformerJob, conformer_tasks, conformers_batch
from torsionkit.batch.engine import BatchSummary, run_tasks
from torsionkit.batch.jobs import TasksFailed
from torsionkit.batch.tasks import Task, TaskContext, TaskFailure, seed_sequence, task_seed
from torsionkit.batch.workdir import WorkDir, task_key, work_folder_for

__all__ = [
    "BatchSummary",
    "ConformerJob",
    "Task",
    "TaskContext",
    "TaskFailure",
    "TasksFailed",
    "WorkDir",
    "conformer_tasks",
    "conformers_batch",
    "connect",
    "local_cluster",
    "require_distributed",
    "run_tasks",
    "seed_sequence",
    "task_key",
    "task_seed",
    "work_folder_for",
]
