"""The batch engine: same results on every backend, input order, failures, resume, retries.

Task functions are top-level here so that worker processes can import them.
The Dask tests run on a real two-process LocalCluster on 127.0.0.1.
"""

from __future__ import annotations

import os
import pickle
import urllib.error
import urllib.request
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np
import pytest

from conftest import loopback_cluster  # isort: skip

from torsionkit.batch import Task, TaskFailure, WorkDir, run_tasks, task_seed
from torsionkit.errors import InputError, InputTypeError, MissingExtraError

distributed = pytest.importorskip("distributed")


def draw(payload, context):
    """A random task: its numbers depend on its own stream only."""
    if payload == "poison":
        raise ValueError("cannot type atom 3 (B)")
    rng = context.rng()
    # Uneven work, so tasks finish out of input order on a pool.
    n = 1000 * (1 + (context.index * 7) % 5)
    return rng.standard_normal(n).sum(), rng.integers(0, 2**62, 4), context.title


def count_calls(payload, context):
    """Leaves one file per call in `payload`, so a test can see what ran."""
    folder = Path(payload)
    (folder / f"call-{context.index}-{os.getpid()}-{len(list(folder.iterdir()))}").touch()
    return context.int_seed()


def scaled(payload, context):
    """The payload times the shared factor."""
    return payload * context.shared["factor"]


def die_once(payload, context):
    """Kills its worker process on the first attempt, succeeds on the next."""
    marker = Path(payload) / f"attempt-{context.index}"
    if context.index == 1 and not marker.exists():
        marker.touch()
        os._exit(13)
    return context.index, context.int_seed()


@pytest.fixture(scope="module")
def client():
    cluster = loopback_cluster()
    client = distributed.Client(cluster, set_as_default=False)
    yield client
    client.close()
    cluster.close()


@pytest.fixture(scope="module")
def pool():
    with ProcessPoolExecutor(2) as executor:
        yield executor


def _same(a, b) -> None:
    assert len(a) == len(b)
    for x, y in zip(a, b, strict=True):
        if x is None or y is None:
            assert x is None and y is None
            continue
        assert pickle.dumps(x) == pickle.dumps(y)


ITEMS = [f"m{i}" for i in range(12)]


def test_task_seed_is_the_spawned_child():
    children = np.random.SeedSequence(42).spawn(5)
    for i, child in enumerate(children):
        own = task_seed(np.random.SeedSequence(42), i)
        assert (own.generate_state(8) == child.generate_state(8)).all()


@pytest.mark.parametrize("backend", ["pool", "dask"])
def test_same_results_in_input_order_on_every_backend(backend, request):
    reference = run_tasks(draw, ITEMS, seed=7)
    assert reference.ok and reference.n_done == len(ITEMS)
    order = []
    kwargs = (
        {"executor": request.getfixturevalue("pool")}
        if backend == "pool"
        else {"client": request.getfixturevalue("client")}
    )
    other = run_tasks(
        draw, ITEMS, seed=7, on_result=lambda task, result: order.append(task.index), **kwargs
    )
    assert order == list(range(len(ITEMS)))
    assert other.results is None and other.n_done == len(ITEMS)
    again = run_tasks(draw, ITEMS, seed=7, max_in_flight=3, **kwargs)
    _same(reference.results, again.results)
    different = run_tasks(draw, ITEMS, seed=8)
    assert pickle.dumps(different.results) != pickle.dumps(reference.results)


@pytest.mark.parametrize("backend", ["inprocess", "dask"])
def test_a_poisoned_task_is_reported_and_the_rest_complete(backend, request):
    kwargs = {} if backend == "inprocess" else {"client": request.getfixturevalue("client")}
    unreadable = InputError("record 4: truncated molblock")
    records = [
        (0, "aspirin", "m0"),
        (1, "boronic acid", "poison"),
        (2, "caffeine", "m2"),
        (3, "broken", unreadable),  # as an SDF record iterator yields it
        (4, "ibuprofen", "m4"),
    ]
    failed = []
    summary = run_tasks(
        draw,
        records,
        seed=3,
        on_failure=lambda task, failure: failed.append((task.index, task.title, failure)),
        **kwargs,
    )
    assert (summary.n_tasks, summary.n_done, summary.n_failed) == (5, 3, 2)
    assert str(summary).startswith("3 of 5 tasks done, 2 failed, in ")
    assert str(run_tasks(draw, records[:1], seed=3)).startswith("1 of 1 task done, 0 failed")
    assert [(i, t) for i, t, _ in failed] == [(1, "boronic acid"), (3, "broken")]
    assert failed[0][2].reason == "ValueError: cannot type atom 3 (B)"
    assert "draw" in failed[0][2].details  # the worker's traceback came back
    assert failed[1][2].reason == "InputError: record 4: truncated molblock"
    assert summary.results[1] is None and summary.results[3] is None
    # The good records have exactly the results they have in a clean batch.
    clean = run_tasks(draw, [(0, "aspirin", "m0"), (2, "caffeine", "m2")], seed=3)
    _same([summary.results[0], summary.results[2]], clean.results)


def heavy_atoms(mol, context):
    """An RDKit molecule's heavy-atom count and a draw from the task's stream."""
    if mol.GetNumAtoms() > 40:
        raise ValueError(f"{mol.GetNumAtoms()} atoms: too large for this test")
    return mol.GetNumHeavyAtoms(), int(context.rng().integers(0, 2**62))


def test_sdf_records_run_in_record_order(tmp_path, data_dir, client):
    pytest.importorskip("rdkit")
    from torsionkit.io.molfiles import iter_records

    text = (data_dir / "cdk2.sdf").read_text().split("$$$$\n")[:6]
    text[2] = "\n".join(text[2].splitlines()[:9]) + "\n"  # a truncated record
    path = tmp_path / "library.sdf"
    path.write_text("$$$$\n".join(text) + "$$$$\n")
    here = run_tasks(heavy_atoms, iter_records(path), seed=2)
    there = run_tasks(heavy_atoms, iter_records(path), seed=2, client=client)
    _same(here.results, there.results)
    records = list(iter_records(path))
    assert here.n_tasks == len(records) == 6
    assert [f.index for f in here.failures] == [
        r.index - 1 for r in records if r.error is not None or r.mol.GetNumAtoms() > 40
    ]
    failure = here.failures[0]
    assert failure.index == 2 and failure.title == records[2].title
    assert "record 3" in failure.reason
    for record, result in zip(records, here.results, strict=True):
        if result is not None:
            assert result[0] == record.mol.GetNumHeavyAtoms()


def test_items_are_drawn_lazily_within_the_window(pool):
    emitted = []
    gaps = []

    def items():
        for i in range(40):
            gaps.append(i - len(emitted))
            yield Task(i, f"t{i}", f"m{i}")

    run_tasks(
        draw,
        items(),
        seed=0,
        executor=pool,
        max_in_flight=3,
        on_result=lambda t, r: emitted.append(t),
    )
    assert len(emitted) == 40
    # Never more than the window in flight plus the results held for their turn.
    assert max(gaps) <= 3 + 4 * 3


def test_resume_from_the_work_folder_runs_only_what_is_missing(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    work = tmp_path / "work"
    first = run_tasks(count_calls, [str(calls)] * 3, seed=5, workdir=work)
    assert len(list(calls.iterdir())) == 3
    more = [str(calls)] * 5
    with WorkDir(work) as store:
        summary = run_tasks(count_calls, more, seed=5, workdir=store)
        with pytest.raises(InputError, match="in use by another"):
            WorkDir(work).__enter__()
    assert summary.n_resumed == 3 and summary.n_done == 5
    assert len(list(calls.iterdir())) == 5  # only tasks 3 and 4 ran again
    assert summary.results[:3] == first.results
    # Another seed is another batch: nothing is reused.
    other = run_tasks(count_calls, more, seed=6, workdir=work)
    assert other.n_resumed == 0 and len(list(calls.iterdir())) == 10
    assert summary.results == run_tasks(count_calls, more, seed=5).results


def test_no_seed_draws_entropy_once_per_work_folder(tmp_path):
    calls = tmp_path / "calls"
    calls.mkdir()
    a = run_tasks(count_calls, [str(calls)] * 2, seed=None, workdir=tmp_path / "w")
    b = run_tasks(count_calls, [str(calls)] * 3, seed=None, workdir=tmp_path / "w")
    assert b.n_resumed == 2 and b.results[:2] == a.results


def test_a_killed_worker_has_its_task_retried(client, tmp_path):
    summary = run_tasks(die_once, [str(tmp_path)] * 4, seed=1, client=client, retries=2)
    assert (tmp_path / "attempt-1").exists()  # the first attempt did die
    assert summary.ok and summary.n_done == 4
    assert summary.results == run_tasks(die_once, [str(tmp_path)] * 4, seed=1).results


def test_bad_arguments(pool, tmp_path):
    with pytest.raises(InputError, match="not both"):
        run_tasks(draw, ITEMS, client=object(), executor=pool)
    with pytest.raises(InputTypeError, match="Executor"):
        run_tasks(draw, ITEMS, executor=object())
    with pytest.raises(InputError, match="max_in_flight"):
        run_tasks(draw, ITEMS, max_in_flight=0)
    with pytest.raises(InputError, match=">= 0"):
        run_tasks(draw, ITEMS, seed=-1)
    with pytest.raises(InputTypeError, match="seed"):
        run_tasks(draw, ITEMS, seed=1.5)


def test_failure_reason_is_one_line():
    failure = TaskFailure(0, "x", "ValueError", "first\nsecond")
    assert failure.reason == "ValueError: first"


def test_without_distributed_the_extra_is_named(monkeypatch):
    from torsionkit.batch import local_cluster

    monkeypatch.setitem(__import__("sys").modules, "distributed", None)
    with pytest.raises(MissingExtraError, match=r"torsionkit\[distributed\]"), local_cluster(2):
        pass


def test_the_local_cluster_listens_on_loopback_only():
    from torsionkit.batch import local_cluster

    with local_cluster(1) as client:
        info = client.scheduler_info()
        addresses = [info["address"], *info["workers"]]
        assert all(a.startswith("tcp://127.0.0.1:") for a in addresses), addresses
        # The scheduler's HTTP routes (health, metrics) are up, its dashboard is not.
        port = info["services"]["dashboard"]
        with urllib.request.urlopen(f"http://127.0.0.1:{port}/health", timeout=10) as page:
            assert page.read() == b"ok"
        with pytest.raises(urllib.error.HTTPError, match="404"):
            urllib.request.urlopen(f"http://127.0.0.1:{port}/status", timeout=10)
        psutil = pytest.importorskip("psutil")
        me = psutil.Process()
        listening = {
            c.laddr.ip
            for p in [me, *me.children(recursive=True)]
            for c in p.net_connections(kind="inet")
            if c.status == psutil.CONN_LISTEN
        }
        assert listening == {"127.0.0.1"}


def test_a_broken_process_pool_fails_its_tasks_not_the_batch(tmp_path):
    with ProcessPoolExecutor(1) as executor:
        summary = run_tasks(
            die_once, [str(tmp_path)] * 4, seed=1, executor=executor, max_in_flight=1
        )
    # Task 0 ran; task 1 killed the only process; the pool took nothing after.
    assert summary.n_done == 1 and [f.index for f in summary.failures] == [1, 2, 3]
    assert all(f.kind == "BrokenProcessPool" for f in summary.failures)


def test_the_local_cluster_leaves_this_process_environment_as_it_was(monkeypatch):
    # The nanny writes its pre-spawn environment into os.environ; numba in
    # this process would then refuse to run with a changed NUMBA_NUM_THREADS.
    from torsionkit.batch import local_cluster

    monkeypatch.delenv("OMP_NUM_THREADS", raising=False)
    before = os.environ.get("NUMBA_NUM_THREADS")
    with local_cluster(1) as client:
        workers = client.run(lambda: os.environ.get("NUMBA_NUM_THREADS"))
        assert set(workers.values()) == {"1"}  # the workers have it
        assert os.environ.get("NUMBA_NUM_THREADS") == before
        assert "OMP_NUM_THREADS" not in os.environ
    assert os.environ.get("NUMBA_NUM_THREADS") == before
    assert "OMP_NUM_THREADS" not in os.environ


def test_a_result_the_caller_cannot_use_counts_failed_on_the_bar(capsys):
    """on_result raising a TorsionkitError fails that task: in the summary and on the bar."""

    def keep_even(task, result):
        if task.index % 2:
            raise InputError(f"task {task.index}: its columns differ")

    summary = run_tasks(draw, ["m0", "m1", "m2", "m3", "m4"], seed=1, on_result=keep_even,
                        progress=True)  # fmt: skip
    assert (summary.n_done, summary.n_failed) == (3, 2)
    bar = capsys.readouterr().err.replace("\r", "\n").strip().splitlines()[-1]
    assert "done=3" in bar and "failed=2" in bar, bar


def test_a_rerun_with_other_shared_arguments_reuses_nothing(tmp_path):
    """shared= is part of what a stored result was made with."""
    folder = tmp_path / "work"
    first = run_tasks(scaled, [1, 2, 3], seed=0, shared={"factor": 10}, workdir=folder)
    assert first.results == [10, 20, 30] and first.n_resumed == 0
    other = run_tasks(scaled, [1, 2, 3], seed=0, shared={"factor": 1000}, workdir=folder)
    assert other.results == [1000, 2000, 3000] and other.n_resumed == 0
    again = run_tasks(scaled, [1, 2, 3], seed=0, shared={"factor": 10}, workdir=folder)
    assert again.results == [10, 20, 30] and again.n_resumed == 3
