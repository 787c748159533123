"""Conformer searches of many molecules: one task per record of SDF, MOL or MOL2 files.

:func:`conformer_tasks` turns files into tasks (one per record, read here,
lazily); :func:`conformers_batch` runs :func:`torsionkit.conformers` on each
through :func:`~torsionkit.batch.run_tasks`, in this process, on an
executor or on Dask, and hands back the ConformerSets in record order.
Record `i` (counted over all the files, from 0) searches with child `i` of
``SeedSequence(seed)``, so the conformers of a record do not depend on what
ran it, nor on the other records.
"""

from __future__ import annotations

import functools
import os
import pickle
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

from torsionkit._validation import plural
from torsionkit.batch.engine import BatchSummary, run_tasks
from torsionkit.batch.tasks import Task, TaskContext
from torsionkit.errors import InputError, InputTypeError

__all__ = ["ConformerJob", "conformer_tasks", "conformers_batch", "search_record"]


@dataclass
class ConformerJob:
    """One record to search (the payload of a task; picklable without RDKit).

    Attributes
    ----------
    path : str
        The file the record is from.
    record : int
        Its number in that file, from 1.
    title : str
        Its first line (SDF) or molecule name (MOL2).
    block : str
        The record's text as it is in the file (for a ``--failures`` file).
    mol : bytes or None
        The molecule in RDKit's binary form, with its properties; None if
        RDKit could not read the record.
    options : dict
        Keyword arguments of :func:`torsionkit.conformers`, plus ``frame``
        (conformer of the record to start from) and ``forcefield`` (None for
        the steric model, or a picklable ``forcefield(frame, molecule)``).
    """

    path: str
    record: int
    title: str
    block: str
    mol: bytes | None
    options: dict = field(default_factory=dict)

    @property
    def label(self) -> str:
        """``path record N (title)``, as failures are reported."""
        title = f" ({self.title})" if self.title else ""
        return f"{self.path} record {self.record}{title}"


def _records(path) -> Iterator[tuple]:
    """(MolRecord, record text) of each record of one file, in file order."""
    from torsionkit.io import molfiles

    for record in molfiles.iter_records(path):
        yield record, record.block


def conformer_tasks(paths, options: dict | None = None) -> Iterator[Task]:
    """One :class:`Task` per record of `paths`, numbered from 0 over all files, read lazily.

    Parameters
    ----------
    paths : path or sequence of paths
        ``.sdf``, ``.mol`` or ``.mol2`` files.
    options : dict, optional
        :attr:`ConformerJob.options` of every task.

    Yields
    ------
    Task
        Payload a :class:`ConformerJob`; a record RDKit cannot read is a
        task with its ``error`` set (reported failed, not run).

    Raises
    ------
    TypeError, ValueError, FileNotFoundError, MissingExtraError
        As :func:`torsionkit.io.molfiles.iter_records`, when a file is reached.
    """
    from torsionkit.io.molfiles import require_rdkit

    Chem = require_rdkit("reading molecule files")
    if isinstance(paths, (str, os.PathLike)):
        paths = [paths]
    index = 0
    for path in paths:
        path = os.fspath(path)
        for record, block in _records(path):
            mol = None
            if record.mol is not None:
                # Coordinates as doubles: RDKit's default binary form rounds them
                # to float32, and the search would start from other coordinates.
                options_ = Chem.PropertyPickleOptions
                mol = record.mol.ToBinary(options_.AllProps | options_.CoordsAsDouble)
            job = ConformerJob(path, record.index, record.title, block, mol, dict(options or {}))
            yield Task(index, job.label, job, record.error)
            index += 1


def search_record(job: ConformerJob, context: TaskContext):
    """The conformers of one record (a task function; runs on a worker).

    Returns
    -------
    ConformerSet
        Searched with the task's own seed, ``info`` with the record's
        ``source_file``, ``source_record`` and ``source_title``.
    """
    from rdkit import Chem

    from torsionkit.conformers import conformers
    from torsionkit.topology.rdkit import from_rdkit

    options = dict(job.options)
    frame_index = options.pop("frame", 0)
    make_forcefield = options.pop("forcefield", None)
    traj, molecule = from_rdkit(Chem.Mol(job.mol))
    if frame_index >= traj.n_frames:
        raise InputError(
            f"the record has {plural(traj.n_frames, 'conformer')}: there is no frame {frame_index}"
        )
    frame = traj[frame_index]
    forcefield = None if make_forcefield is None else make_forcefield(frame, molecule)
    result = conformers(
        frame, molecule=molecule, forcefield=forcefield, seed=context.seed, **options
    )
    result.info.update(source_file=job.path, source_record=job.record, source_title=job.title)
    return result


def _stable(value) -> str:
    """A repr that is the same in every run (a function by its name, not its address)."""
    if isinstance(value, functools.partial):
        return f"partial({_stable(value.func)}, {value.args!r}, {sorted(value.keywords.items())!r})"
    if callable(value):
        return f"{getattr(value, '__module__', '')}.{getattr(value, '__qualname__', repr(value))}"
    return repr(value)


def _identity(task: Task) -> bytes:
    """What a record's result depends on: its text, place and the search options."""
    job = task.payload
    options = [(k, _stable(v)) for k, v in sorted(job.options.items())]
    return pickle.dumps((job.path, job.record, job.block, options), protocol=5)


def conformers_batch(
    source,
    *,
    seed=0,
    client=None,
    executor=None,
    frame: int = 0,
    forcefield: Callable | None = None,
    on_result: Callable | None = None,
    on_failure: Callable | None = None,
    workdir=None,
    max_in_flight: int | None = None,
    tasks_per_call: int = 1,
    progress: bool = False,
    **conformer_kwargs,
) -> BatchSummary:
    """:func:`torsionkit.conformers` on every record of molecule files, as one batch.

    Parameters
    ----------
    source : path, sequence of paths, or iterable of Task
        SDF, MOL or MOL2 files (every record is a molecule, in file order,
        numbered over all files from 0), or tasks from :func:`conformer_tasks`.
    seed : int or numpy.random.SeedSequence
        Record `i` searches with ``SeedSequence(seed).spawn(n)[i]``: the same
        seed gives the same conformers, bit for bit, in this process, on an
        executor or on any Dask cluster.
    client : dask.distributed.Client, optional
        Run on this Dask cluster.
    executor : concurrent.futures.Executor, optional
        Run on this executor. Neither: in this process, one record after another.
    frame : int
        Conformer of each record to start from (default the first).
    forcefield : callable, optional
        ``forcefield(frame, molecule) -> ForceField``, a picklable top-level
        function (default: :meth:`ForceField.steric <torsionkit.ForceField.steric>`).
    on_result : callable, optional
        ``on_result(task, conformer_set)``, called in record order as the
        results arrive (stream them to a file); without it they are returned
        in ``summary.results``.
    on_failure : callable, optional
        ``on_failure(task, failure)`` for a record that could not be read or
        searched (``task.payload`` is its :class:`ConformerJob`, with the
        record's text), in record order.
    workdir : WorkDir or path, optional
        Keep finished results there and reuse them on a rerun (resume).
    max_in_flight : int, optional
        Calls submitted and not yet finished (default: a few per worker).
    tasks_per_call : int
        Records sent to a worker in one call (consecutive ones; each keeps
        its own seed, result and failure), so that short searches do not pay
        the scheduler's round trip each.
    progress : bool
        A tqdm bar over the records.
    **conformer_kwargs
        Passed to :func:`torsionkit.conformers` (``n``, ``rmsd``,
        ``energy_window``, ``n_candidates``, ``temperatures``, ...); not
        ``molecule``, ``starts`` or ``progress``.

    Returns
    -------
    BatchSummary
        ``results``: a :class:`~torsionkit.ConformerSet` per record (None for
        a failed one) in record order, unless `on_result` took them; each
        set's ``info`` names its ``source_file``, ``source_record`` (from 1)
        and ``source_title``. ``failures``: the records that failed, with
        their reasons.

    Raises
    ------
    InputError
        If `conformer_kwargs` holds ``molecule``, ``starts`` or ``progress``
        (they are per record), a value :func:`torsionkit.conformers` refuses
        (``n=0``; before any record runs), or as
        :func:`~torsionkit.batch.run_tasks`.
    InputTypeError
        If `frame` is not a non-negative int, `forcefield` is not callable,
        `conformer_kwargs` holds a name :func:`torsionkit.conformers` does
        not take, or a value of the wrong type.
    FileNotFoundError, MissingExtraError
        As :func:`torsionkit.io.molfiles.iter_records`.

    Examples
    --------
    >>> from torsionkit.batch import conformers_batch, local_cluster
    >>> summary = conformers_batch("ligands.sdf", seed=0, n=10)  # doctest: +SKIP
    >>> with local_cluster(2) as client:  # doctest: +SKIP
    ...     summary = conformers_batch("ligands.sdf", seed=0, n=10, client=client)
    """
    from torsionkit.io.molfiles import require_rdkit

    require_rdkit("conformers_batch")
    refused = sorted({"molecule", "starts", "progress"} & set(conformer_kwargs))
    if refused:
        raise InputError(f"conformers_batch takes no {refused[0]}=: it is per record")
    # Checked here, once: a typo must not fail every record on the cluster.
    from torsionkit.conformers.search import check_options

    check_options(**conformer_kwargs)
    if isinstance(frame, bool) or not isinstance(frame, int) or frame < 0:
        raise InputTypeError(f"frame must be a non-negative int, got {frame!r}")
    if forcefield is not None and not callable(forcefield):
        raise InputTypeError("forcefield must be a callable forcefield(frame, molecule)")
    options = {**conformer_kwargs, "frame": frame, "forcefield": forcefield}
    if isinstance(source, (str, os.PathLike)) or (
        isinstance(source, Iterable)
        and not isinstance(source, Iterator)
        and all(isinstance(p, (str, os.PathLike)) for p in source)
    ):
        tasks = conformer_tasks(source, options)
    else:
        tasks = source
    return run_tasks(
        search_record,
        tasks,
        seed=seed,
        client=client,
        executor=executor,
        max_in_flight=max_in_flight,
        tasks_per_call=tasks_per_call,
        workdir=workdir,
        key=_identity,
        on_result=on_result,
        on_failure=on_failure,
        progress=progress,
    )
