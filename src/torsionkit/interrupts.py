"""Ctrl-C and SIGTERM: one way to stop, and sections they cannot cut in two.

The ``torsionkit`` command calls :func:`exit_when_interrupted` (from
:mod:`torsionkit._startup`) before it imports anything: a signal then ends
the process at once with one line and exit status 130, as there is nothing
to close yet (and the same holds while the interpreter shuts down). Around
the work, :func:`sigterm_as_interrupt` turns both signals into
``KeyboardInterrupt``, so outputs are closed and checkpoints kept;
:func:`deferred_interrupts` holds them over a section that must not be cut
in two.

A signal that was ignored when the process started (``nohup``, a background
job of a shell without job control) stays ignored.
"""

from __future__ import annotations

import _thread
import contextlib
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator

from torsionkit._startup import EXIT_INTERRUPTED, exit_when_interrupted

__all__ = [
    "EXIT_INTERRUPTED",
    "deferred_interrupts",
    "exit_when_interrupted",
    "held_while_compiling",
    "sigterm_as_interrupt",
]

_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _main_thread() -> bool:
    return threading.current_thread() is threading.main_thread()


def _ignored(signum: int) -> bool:
    return signal.getsignal(signum) == signal.SIG_IGN


@contextlib.contextmanager
def sigterm_as_interrupt() -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM raise ``KeyboardInterrupt``.

    SIGTERM is what ``kill``, ``timeout`` and schedulers send; outputs are
    then closed and checkpoints kept exactly as after Ctrl-C (its message
    is ``"SIGTERM"``). The handlers in place before are restored at the end.
    Outside the main thread this does nothing (signals go to the main thread).

    Python runs a signal's handler in whatever code is running, and where
    that is a finaliser or a weakref callback (the import system's module
    locks, for one) it prints the ``KeyboardInterrupt`` as "Exception ignored"
    and goes on. Within the block such an interrupt is not printed but sent
    again, to be raised in the code that runs next.
    """
    if not _main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt("SIGTERM") if signum == signal.SIGTERM else KeyboardInterrupt

    previous = {s: signal.getsignal(s) for s in _SIGNALS}
    previous_hook = sys.unraisablehook

    def send_again(unraisable):
        if issubclass(unraisable.exc_type, KeyboardInterrupt) and _main_thread():
            signum = signal.SIGTERM if str(unraisable.exc_value) == "SIGTERM" else signal.SIGINT
            del unraisable  # the thread holds this frame: not the object being finalised
            # not from here: the handler would run, and raise, within this hook
            _thread.start_new_thread(_interrupt_main_outside, (signum, sys._getframe()))
        else:
            previous_hook(unraisable)

    for s in _SIGNALS:
        if previous[s] != signal.SIG_IGN:
            signal.signal(s, handler)
    sys.unraisablehook = send_again
    try:
        yield
    finally:
        sys.unraisablehook = previous_hook
        for s, how in previous.items():
            signal.signal(s, how)


def _interrupt_main_outside(signum: int, frame) -> None:
    """From another thread: send `signum` to the main thread once it has left `frame`.

    As a signal, so that it also ends a wait the main thread is in.
    """
    main = threading.main_thread().ident
    while _on_stack(sys._current_frames().get(main), frame):
        time.sleep(0.001)
    signal.pthread_kill(main, signum)


def _on_stack(top, frame) -> bool:
    while top is not None and top is not frame:
        top = top.f_back
    return top is not None


def _hold(caught: list[int], on_repeat=None) -> dict:
    """Hold SIGINT and SIGTERM: a signal is appended to `caught` (a second one calls `on_repeat`).

    Returns the handlers replaced, for `_release`. Ignored signals stay ignored.
    """

    def hold(signum, frame):
        if caught and on_repeat is not None:
            on_repeat()
        caught.append(signum)

    return {s: signal.signal(s, hold) for s in _SIGNALS if not _ignored(s)}


def _release(previous: dict, caught: list[int], deliver: bool = True) -> None:
    """Put back the `previous` handlers, then send each caught signal to its handler, SIGTERM first.

    A handler that raises (SIGINT's default raises ``KeyboardInterrupt``)
    stops the rest, as a signal would.
    """
    for s, handler in previous.items():
        signal.signal(s, handler)
    previous.clear()
    pending = sorted(set(caught), key=lambda s: s != signal.SIGTERM) if deliver else []
    caught.clear()
    for s in pending:
        signal.raise_signal(s)


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold SIGINT and SIGTERM until the block ends, then deliver them.

    For a section that must not be cut in two, such as writing a chunk of
    frames and the checkpoint that matches them. At the end of the block
    each signal that arrived goes to the handler in place (SIGINT's default
    raises ``KeyboardInterrupt``; SIGTERM's ends the process). If the block
    raises, that exception goes on and the held signals are dropped.
    """
    if not _main_thread():
        yield
        return
    caught: list[int] = []
    previous = _hold(caught)
    try:
        yield
    except BaseException:
        _release(previous, caught, deliver=False)
        raise
    _release(previous, caught)


@contextlib.contextmanager
def held_while_compiling(prog: str = "torsionkit") -> Iterator[None]:
    """Within the block, SIGINT and SIGTERM that arrive while numba compiles wait for it to end.

    (Compiles or loads a kernel from its cache: while it holds its compiler lock.)

    LLVM calls back into Python while it compiles (llvmlite's object cache):
    a ``KeyboardInterrupt`` raised in such a callback is printed as
    "Exception ignored ... Traceback" and lost, and the command runs on. So a
    signal is held until the outermost compilation ends, then delivered to
    the handler in place. A second signal while one is held ends the process
    at once (one line, exit 130), for a user who will not wait.
    """
    if not _main_thread():
        yield
        return
    from numba.core import event

    held: list[int] = []
    previous: dict = {}
    depth = 0

    def give_up():
        os.write(2, f"{prog}: interrupted\n".encode())
        os._exit(EXIT_INTERRUPTED)

    class _Hold(event.Listener):
        def on_start(self, ev):
            nonlocal depth
            depth += 1
            if depth == 1 and _main_thread():
                previous.update(_hold(held, give_up))

        def on_end(self, ev):
            nonlocal depth
            depth -= 1
            if depth == 0 and previous:
                _release(previous, held)

    # The compiler lock is held for every compilation and every load from the
    # cache, both of which run LLVM (and its callbacks).
    listener = _Hold()
    event.register("numba:compiler_lock", listener)
    try:
        yield
    finally:
        event.unregister("numba:compiler_lock", listener)
        _release(previous, held, deliver=False)
