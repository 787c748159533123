"""Timing helpers shared by the benchmarks (run by hand, never by the tests)."""

from __future__ import annotations

import time
from pathlib import Path

__all__ = ["DATA", "best_time"]

DATA = Path(__file__).resolve().parents[1] / "data"


def best_time(fn, repeats: int, calls: int = 1, warmup: bool = True) -> float:
    """Best mean seconds per call of `fn` over `repeats` runs of `calls` calls.

    The best run, not the mean, because on a shared machine a busy neighbour
    only ever adds time. A first call (kept out of the timing) compiles
    whatever numba kernels `fn` reaches.
    """
    if warmup:
        fn()
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        for _ in range(calls):
            fn()
        best = min(best, (time.perf_counter() - start) / calls)
    return best
