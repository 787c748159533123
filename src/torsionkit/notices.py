"""One-line notices to the person running torsionkit (the command line prints them)."""

from __future__ import annotations

import contextlib
from collections.abc import Callable, Iterator

__all__ = ["on_compile"]


@contextlib.contextmanager
def on_compile(callback: Callable[[], None]) -> Iterator[None]:
    """Within the block, call `callback` once if a kernel must be compiled (not in the cache).

    Compiling the kernels takes tens of seconds on a first run; the command
    line says so instead of showing a stalled progress bar.
    """
    from torsionkit import kernels

    kernels.COMPILE_HOOKS.append(callback)
    try:
        yield
    finally:
        kernels.COMPILE_HOOKS.remove(callback)
