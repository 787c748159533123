"""Where tasks run: in this process, on a concurrent.futures executor, or on Dask.

Each backend submits :func:`~torsionkit.batch.tasks.call_tasks` calls (one
or more tasks each) and hands back finished ones in whatever order they
finish; the engine puts them back in input order. ``share(value)`` sends the
batch's shared arguments once: as they are in this process, pickled once for
an executor (unpickled once per worker process), scattered to the workers
for Dask (held in each worker's memory). Dask (``dask.distributed``) is optional: it is
imported only here, and only when a client or a local cluster is asked for.
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import logging
import os
import signal
import threading
import warnings
from collections import deque

from torsionkit._validation import as_count
from torsionkit.batch.tasks import SharedBlob, call_tasks
from torsionkit.errors import InputError, MissingExtraError

__all__ = ["connect", "local_cluster", "make_backend", "require_distributed"]


def require_distributed():
    """The ``distributed`` module, or MissingExtraError naming the extra to install."""
    try:
        import distributed
    except ImportError as exc:
        raise MissingExtraError(
            "running on Dask (--workers, --scheduler, client=) needs dask.distributed: "
            "pip install 'torsionkit[distributed]'"
        ) from exc
    return distributed


_LOOPBACK = ("127.0.0.1", "localhost", "[::1]")


def _host_port(address: str, name: str, example: str) -> tuple[str, int]:
    """``[SCHEME://][HOST]:PORT`` split and checked (port 0-65535), before Dask is given it.

    Dask's own errors for a malformed address come late (a minute's timeout,
    then a ValueError from inside the Client). No host is every interface.
    """
    _, sep, rest = str(address).partition("://")
    host, colon, port = (rest if sep else str(address)).rpartition(":")
    if not colon or not port.isdigit() or int(port) > 65535:
        raise InputError(f"{name} {address!r} is not HOST:PORT (port 0-65535), as in {example}")
    return host, int(port)


@contextlib.contextmanager
def local_cluster(n_workers: int, *, dashboard: str | None = None, retries: int = 2):
    """A Client on a new local Dask cluster of `n_workers` single-thread worker processes.

    The scheduler and workers listen on 127.0.0.1 only (nobody else can send
    them work); the dashboard is off unless `dashboard` gives an address such
    as ``"127.0.0.1:8787"`` (another host than the loopback serves it to other
    machines, with a warning). A task whose worker dies is rerun on another
    worker up to `retries` times (the scheduler's ``allowed-failures``).
    The cluster is closed when the block ends, however it ends.

    Raises
    ------
    InputError
        If `n_workers` is below 1, or `dashboard` is not ``HOST:PORT``.
    InputTypeError
        If `n_workers` is not an integer.
    MissingExtraError
        If dask.distributed is not installed.
    """
    n_workers = as_count(n_workers, "n_workers", 1)
    if dashboard is not None:
        host, _ = _host_port(dashboard, "dashboard", "127.0.0.1:8787")
        if host not in _LOOPBACK:
            warnings.warn(
                f"the dashboard at {dashboard} can be reached from other machines; "
                "127.0.0.1:PORT keeps it on this one",
                stacklevel=3,
            )
    distributed = require_distributed()
    import dask

    # One task per worker process at a time, each on one core: numba's
    # parallel kernels would otherwise start a thread per core in every
    # worker (N workers x all cores threads on N cores). Set before the worker
    # process starts, since numba reads it once, on import.
    one_thread = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    settings = {
        "distributed.scheduler.allowed-failures": int(retries),
        # The workers' stack sampler (every 10 ms) feeds only the dashboard's
        # profile page, and costs the tasks CPU: off when there is no dashboard.
        "distributed.worker.profile.enabled": bool(dashboard),
        "distributed.nanny.pre-spawn-environ": {
            **dask.config.get("distributed.nanny.pre-spawn-environ", {}),
            **one_thread,
        },
    }
    # The nanny sets pre-spawn-environ in this process's os.environ before it
    # spawns a worker, and leaves it there: numba here would then read
    # NUMBA_NUM_THREADS=1 after launching its threads with another value, and
    # refuse to run ("Cannot set NUMBA_NUM_THREADS ..."). Put them back.
    saved = {name: os.environ.get(name) for name in one_thread}

    def restore() -> None:
        for name, value in saved.items():
            if value is None:
                os.environ.pop(name, None)
            else:
                os.environ[name] = value

    with contextlib.ExitStack() as stack, dask.config.set(settings):
        stack.callback(restore)
        # Ctrl-C at a terminal reaches the whole process group: the workers
        # start with it ignored (as an inherited disposition), so only this
        # process answers it, in one line, and closes the cluster.
        stack.enter_context(_sigint_ignored_in_children())
        cluster = distributed.LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address=dashboard,
            # The scheduler always serves a few HTTP routes (health, metrics):
            # without a dashboard, on a free loopback port rather than 8787.
            scheduler_kwargs=None
            if dashboard
            else {"dashboard": False, "dashboard_address": "127.0.0.1:0"},
            # The workers' own logs are of their plumbing (heartbeats, closed
            # comms while the cluster stops); a task's failure comes back as
            # its TaskFailure, traceback included.
            silence_logs=logging.CRITICAL,
        )
        stack.close()
        client, failed = None, False
        try:
            client = distributed.Client(cluster, set_as_default=False)
            yield client
        except BaseException:
            failed = True
            raise
        finally:
            # After an error or Ctrl-C the results in flight are dropped, and
            # the teardown's logged tracebacks about them are noise, not news.
            with _dask_logs_silenced() if failed else contextlib.nullcontext():
                if client is not None:
                    client.close()
                cluster.close()


@contextlib.contextmanager
def _dask_logs_silenced():
    """distributed's and tornado's loggers off within the block, then at their levels again."""
    names = [
        name
        for name in ("distributed", "tornado", *logging.root.manager.loggerDict)
        if name.split(".")[0] in ("distributed", "tornado")
    ]
    loggers = [logging.getLogger(name) for name in dict.fromkeys(names)]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


@contextlib.contextmanager
def _sigint_ignored_in_children():
    """SIGINT ignored while the block starts processes (main thread only), then as it was."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        yield
    finally:
        signal.signal(signal.SIGINT, previous)


def connect(address: str):
    """A Client on the running scheduler at `address` (``tcp://``, ``tls://``, ``ws://`` ...).

    TLS certificates come from Dask's own configuration
    (``distributed.comm.tls.*``, e.g. ``DASK_DISTRIBUTED__COMM__TLS__CA_FILE``),
    as the cluster's admins set it up.

    Raises
    ------
    InputError
        If `address` is not ``[SCHEME://]HOST:PORT`` with a scheme of Dask's
        (``inproc`` excepted), the scheduler cannot be reached, or a ``tls://`` address is given and
        Dask's configuration holds no CA certificate.
    MissingExtraError
        If dask.distributed is not installed.
    """
    distributed = require_distributed()
    from distributed.comm.registry import backends

    # inproc:// is a scheduler inside this process, never reachable by address
    schemes = sorted(set(backends) - {"inproc"})
    scheme, sep, _ = str(address).partition("://")
    if sep and scheme not in schemes:
        raise InputError(
            f"scheduler address {address!r}: give SCHEME://HOST:PORT, SCHEME one of "
            f"{', '.join(schemes)}"
        )
    host, _ = _host_port(address, "scheduler address", "tcp://10.0.0.5:8786")
    if not host:
        raise InputError(f"scheduler address {address!r} names no host")
    if str(address).startswith("tls://"):
        from distributed.security import Security

        # Without a CA Dask makes no TLS context and fails deep inside the
        # Client (a TypeError, then a hang closing it): say what is missing.
        if not Security().tls_ca_file:
            raise InputError(
                f"{address} is a TLS scheduler, and Dask's configuration has no certificates: "
                "set distributed.comm.tls.ca-file, distributed.comm.tls.client.cert and "
                "distributed.comm.tls.client.key (e.g. DASK_DISTRIBUTED__COMM__TLS__CA_FILE, "
                "..._TLS__CLIENT__CERT, ..._TLS__CLIENT__KEY)"
            )
    try:
        return distributed.Client(address, set_as_default=False, timeout="30s")
    except OSError as exc:
        raise InputError(f"cannot reach the Dask scheduler at {address}: {exc}") from None


class InProcess:
    """Runs each task at once, here; the reference every other backend must match."""

    def __init__(self):
        self._done: deque = deque()

    def default_window(self) -> int:
        return 1

    def share(self, value):
        return value

    def submit(self, fn, shared, jobs):
        handle = object()
        self._done.append((handle, call_tasks(fn, shared, jobs)))
        return handle

    def wait_any(self):
        yield self._done.popleft()

    def cancel_all(self) -> None:
        self._done.clear()

    def close(self) -> None:
        pass


class ExecutorBackend:
    """Any concurrent.futures.Executor (ProcessPoolExecutor, MPIPoolExecutor, ...)."""

    def __init__(self, executor: cf.Executor):
        self.executor = executor
        self._pending: set = set()

    def default_window(self) -> int:
        workers = getattr(self.executor, "_max_workers", None) or os.cpu_count() or 1
        return 2 * int(workers)

    def share(self, value):
        return None if value is None else SharedBlob(value)

    def submit(self, fn, shared, jobs):
        try:
            future = self.executor.submit(call_tasks, fn, shared, jobs)
        except cf.BrokenExecutor as exc:
            # A pool whose process died takes no more work: the task fails
            # (a rerun of the batch retries it) instead of the whole batch.
            future = cf.Future()
            future.set_exception(exc)
        self._pending.add(future)
        return future

    def wait_any(self):
        done, self._pending = cf.wait(self._pending, return_when=cf.FIRST_COMPLETED)
        for future in done:
            exc = future.exception()
            yield future, (exc if exc is not None else future.result())

    def cancel_all(self) -> None:
        for future in self._pending:
            future.cancel()
        self._pending = set()

    def close(self) -> None:
        pass


class DaskBackend:
    """A dask.distributed Client; futures are released as soon as they are read."""

    def __init__(self, client, retries: int):
        distributed = require_distributed()
        self.client = client
        self.retries = int(retries)
        # with_results: the results are gathered as tasks finish, in the
        # background, instead of one round trip per result when it is read.
        self._completed = distributed.as_completed(
            loop=client.loop, with_results=True, raise_errors=False
        )
        self._pending: set = set()
        self._shared = None

    def default_window(self) -> int:
        # Four per worker thread: enough to hide the round trip to the
        # scheduler behind running tasks, few enough to bound memory.
        threads = sum(self.client.nthreads().values()) or 1
        return 4 * int(threads)

    def share(self, value):
        if value is None:
            return None
        # Each worker holds one deserialised copy; a task names it by its key
        # (Dask passes the value in place of the future), a worker that joins
        # later fetches it from a peer.
        # In a list: scatter would spread a dict or list item by item.
        (self._shared,) = self.client.scatter([value], broadcast=True, hash=False)
        return self._shared

    def submit(self, fn, shared, jobs):
        future = self.client.submit(call_tasks, fn, shared, jobs, pure=False, retries=self.retries)
        self._pending.add(future)
        self._completed.add(future)
        return future

    def wait_any(self):
        future, outcome = next(self._completed)
        self._pending.discard(future)
        if future.status == "error":
            outcome = outcome[1] if isinstance(outcome, tuple) else future.exception()
        elif future.status == "cancelled":
            outcome = RuntimeError("the Dask task was cancelled (scheduler or worker lost)")
        future.release()
        yield future, outcome

    def cancel_all(self) -> None:
        if self._pending:
            with contextlib.suppress(Exception):
                self.client.cancel(list(self._pending))
        self._pending = set()

    def close(self) -> None:
        if self._shared is not None:
            with contextlib.suppress(Exception):
                self._shared.release()
            self._shared = None


def make_backend(client=None, executor=None, retries: int = 2):
    """The backend for ``client=`` / ``executor=`` (both None: in-process)."""
    if client is not None and executor is not None:
        raise InputError("give client= or executor=, not both")
    if client is not None:
        return DaskBackend(client, retries)
    if executor is not None:
        if not isinstance(executor, cf.Executor):
            from torsionkit._validation import describe
            from torsionkit.errors import InputTypeError

            raise InputTypeError(
                f"executor must be a concurrent.futures.Executor, got {describe(executor)}"
            )
        return ExecutorBackend(executor)
    return InProcess()
