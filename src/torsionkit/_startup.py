"""The command's first step: Ctrl-C and SIGTERM while it starts end it with one line.

The package's ``__init__`` calls :func:`exit_when_interrupted` before it
imports anything else, when the process is the ``torsionkit`` command (not
when a script imports torsionkit): a signal from then on ends the process at
once with one line and exit status 130, even in the middle of an import. This
module uses only what the interpreter has loaded before it runs any code
(``os``, ``sys`` and the built-in ``_signal``), so that nothing but Python's
own start-up comes first. :mod:`torsionkit.interrupts` takes over around the
work.
"""

from __future__ import annotations

import _signal
import os
import sys

__all__ = ["EXIT_INTERRUPTED", "exit_when_interrupted", "started_as_the_command"]

#: Exit status of a command stopped by SIGINT or SIGTERM (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


def started_as_the_command() -> bool:
    """True in the ``torsionkit`` script or ``python -m torsionkit.cli``; False when imported."""
    name = os.path.basename(sys.argv[0]) if sys.argv else ""
    if name.split(".")[0] in ("torsionkit", "torsionkit-script"):
        return True
    orig = list(getattr(sys, "orig_argv", ()))
    return "-m" in orig and orig[orig.index("-m") + 1 :][:1] == ["torsionkit.cli"]


def exit_when_interrupted(prog: str = "torsionkit") -> None:
    """From now on, SIGINT and SIGTERM end the process at once: one line on stderr, exit 130.

    For a command while it starts (imports) and shuts down, when it holds no
    open output: no ``KeyboardInterrupt`` can then surface as a traceback
    from the middle of an import. ``interrupts.sigterm_as_interrupt``
    overrides this within its block. A signal ignored when the process
    started stays ignored. Outside the main thread this does nothing.
    """

    def handler(signum, frame):
        how = " by SIGTERM" if signum == _signal.SIGTERM else ""
        try:
            os.write(2, f"{prog}: interrupted{how}\n".encode())
        finally:
            os._exit(EXIT_INTERRUPTED)

    for s in (_signal.SIGINT, _signal.SIGTERM):
        if _signal.getsignal(s) == _signal.SIG_IGN:
            continue
        try:
            _signal.signal(s, handler)
        except ValueError:  # not the main thread: signals are not ours to handle here
            return
