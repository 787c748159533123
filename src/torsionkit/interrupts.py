"""Ctrl-C and SIGTERM: one way to stop, and sections they cannot cut in two."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["deferred_interrupts", "sigterm_as_interrupt"]


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGTERM (what ``kill``, ``timeout`` and schedulers send) acts as Ctrl-C.

    Outputs are then closed and checkpoints kept exactly as after Ctrl-C.
    Outside the main thread this does nothing (signals go to the main thread).
    """
    if not _main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM")

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends, then deliver them.

    For a section that must not be cut in two, such as writing a chunk of
    frames and the checkpoint that matches them. A SIGINT that arrived raises
    ``KeyboardInterrupt`` at the end of the block; a SIGTERM goes to the
    handler that was in place (by default, ending the process).
    """
    if not _main_thread():
        yield
        return
    caught: list[int] = []

    def hold(signum, frame):
        caught.append(signum)

    previous = {s: signal.signal(s, hold) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
    if signal.SIGTERM in caught:
        os.kill(os.getpid(), signal.SIGTERM)
    if signal.SIGINT in caught:
        raise KeyboardInterrupt
