"""Python threads for compiled calls that release the GIL (``@njit(nogil=True)``).

A ``prange`` loop compiles its body again inside numba's parallel region
(seconds of a first run for each kernel that has one); a kernel compiled
once with ``nogil=True`` and called from these threads runs in parallel
just as well. The pool is the process's, kept across calls. Each item's
result depends only on its own inputs, so not on the number of threads.
"""

from __future__ import annotations

import os
import threading
from concurrent.futures import ThreadPoolExecutor, wait

import numba

__all__ = ["MIN_THREADED_WORK", "blocks", "on_threads"]

#: Work (frames x atoms^2, a few ns each, so ~10 ms on one thread) below which
#: a loop over frames (or a rigid scan's grid points) runs on one thread: a
#: parallel launch would save at most a few ms on an idle machine, and when
#: other processes keep the cores busy it waits a scheduler time slice (~10 ms
#: measured for the 24 x 24 dipeptide scan, 13x its serial time).
MIN_THREADED_WORK = 2_000_000

_POOLS = {}  # n_threads -> ThreadPoolExecutor of this process, kept across calls
_POOLS_LOCK = threading.Lock()


def _forget_pools():
    """In a forked child: the parent's pools have no threads here."""
    global _POOLS_LOCK
    _POOLS.clear()
    _POOLS_LOCK = threading.Lock()


os.register_at_fork(after_in_child=_forget_pools)


def _pool(n_threads):
    """The process's thread pool of `n_threads` workers, made on first use.

    Kept across calls (a relaxed scan runs dozens of rounds of descents, and
    starting and joining the threads each time was ~6% of its wall time);
    never shut down, so callers on other threads can share it.
    """
    with _POOLS_LOCK:
        pool = _POOLS.get(n_threads)
        if pool is None:
            pool = _POOLS[n_threads] = ThreadPoolExecutor(n_threads, "torsionkit")
        return pool


def on_threads(work, n_items):
    """work(i) for every i in range(n_items), on `numba.get_num_threads()` threads.

    One item at a time per thread, in any order; on the caller's thread if
    there is one thread or one item. `work` calls a compiled function that
    releases the GIL, and never `on_threads` itself (the pool's threads
    would wait for each other). An exception (or Ctrl-C) in any item drops
    the items not started, waits for the running ones, and is raised here.
    """
    n_threads = numba.get_num_threads()
    if min(n_threads, n_items) <= 1:
        for i in range(n_items):
            work(i)
        return
    pool = _pool(n_threads)
    futures = [pool.submit(work, i) for i in range(n_items)]
    try:
        for future in futures:
            future.result()
    except BaseException:
        for future in futures:
            future.cancel()
        wait(futures)
        raise


def blocks(n_frames, n_atoms):
    """Bounds (B + 1,) int of B contiguous blocks of frames for `on_threads`.

    One block (the caller's thread) below `MIN_THREADED_WORK`; else a few
    per thread, so that frames of unequal cost still balance.
    """
    n_blocks = 1
    if n_frames * n_atoms * n_atoms >= MIN_THREADED_WORK:
        n_blocks = min(n_frames, 4 * numba.get_num_threads())
    return [n_frames * b // n_blocks for b in range(n_blocks + 1)]
