"""The ``torsionkit`` command: one subcommand per job.

Each subcommand lives in its own module with ``register(subparsers)``, which
adds its parser and sets ``func`` to a function taking the parsed arguments.
Errors the user can fix (torsionkit's own exception classes for bad files,
bad options and impossible requests, and the operating system's refusals
such as a full disk or a read-only folder) are reported as one line on
stderr with exit status 2 and no traceback. Anything else is a bug: one line
"internal error" naming the file that holds the traceback (or the traceback
itself with ``--debug``), exit status 3.
"""

from __future__ import annotations

import argparse
import datetime
import importlib
import os
import sys
import tempfile
import traceback
import warnings

from torsionkit.errors import InputError, TorsionkitError
from torsionkit.interrupts import (
    EXIT_INTERRUPTED,
    held_while_compiling,
    sigterm_as_interrupt,
)
from torsionkit.notices import on_compile

__all__ = ["main"]

# Subcommand modules, in the order ``--help`` lists them. A module missing from
# an older checkout is skipped, so each job can land on its own.
_SUBCOMMANDS = ("torsions", "set", "dihedrals", "scan", "sample", "conformers", "prep")


#: Exit statuses of the command.
EXIT_OK, EXIT_SOME_FAILED, EXIT_USAGE, EXIT_INTERNAL = 0, 1, 2, 3


class CommandError(InputError):
    """A bad command line the user can fix; printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse, with a bad command line reported in one line (exit 2), like every other error."""

    def error(self, message: str):
        self.exit(EXIT_USAGE, _usage_line(self.prog, message))


def _usage_line(prog: str, message: str) -> str:
    """The one line of a bad command line: ``torsionkit scan: error: ... (see ... --help)``."""
    return f"{prog}: error: {message} (see {prog} --help)\n"


def build_parser() -> argparse.ArgumentParser:
    from torsionkit import __version__

    parser = _Parser(
        prog="torsionkit",
        description="Torsion moves, dihedral scans, torsion-space Monte Carlo and "
        "trajectory preprocessing. Angles in degrees, lengths in nm, energies in kJ/mol.",
    )
    parser.add_argument("--version", action="version", version=f"torsionkit {__version__}")
    parser.add_argument(
        "--debug",
        action="store_true",
        help="on an internal error, print the whole traceback instead of saving it to a file",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name in _SUBCOMMANDS:
        module_name = f"torsionkit.cli.{name.replace('-', '_')}_cmd"
        try:
            module = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            if exc.name != module_name:
                raise
            continue
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status.

    0: success; 1: a batch in which some tasks failed; 2: bad input or a bad
    command line; 3: an internal error (a bug); 130: interrupted (Ctrl-C or
    SIGTERM, at any moment: one line, no traceback).
    """
    try:
        with sigterm_as_interrupt(), held_while_compiling():
            return _main(argv)
    except KeyboardInterrupt as exc:  # while importing, parsing, or between the steps
        how = f" by {exc}" if str(exc) else ""
        print(f"torsionkit: interrupted{how}", file=sys.stderr)
        return EXIT_INTERRUPTED


def _main(argv: list[str] | None) -> int:
    parser = build_parser()
    try:
        args, extra = parser.parse_known_args(argv)
    except SystemExit as exc:  # argparse: --help or --version (0), a bad command line (2)
        return EXIT_OK if exc.code is None else int(exc.code)
    if extra:  # argparse would blame the top-level parser; name the subcommand
        prog = f"torsionkit {args.command}" if getattr(args, "command", None) else "torsionkit"
        sys.stderr.write(_usage_line(prog, f"unrecognized arguments: {' '.join(extra)}"))
        return EXIT_USAGE
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return EXIT_USAGE

    def compiling():
        from tqdm import tqdm

        # through tqdm, so a progress bar already on the line is redrawn below it
        tqdm.write(
            f"torsionkit {args.command}: note: compiling kernels (first run only; they are "
            "cached for later runs)",
            file=sys.stderr,
        )

    try:
        with on_compile(compiling), warnings.catch_warnings():
            warnings.showwarning = _one_line_warning(args.command)
            result = args.func(args)
    except KeyboardInterrupt as exc:
        how = f" by {exc}" if str(exc) else ""
        print(f"torsionkit {args.command}: interrupted{how}", file=sys.stderr)
        return EXIT_INTERRUPTED
    except (TorsionkitError, OSError) as exc:
        print(f"torsionkit {args.command}: error: {_first_line(exc)}", file=sys.stderr)
        return EXIT_USAGE
    except Exception as exc:
        if args.debug:
            traceback.print_exc()
        else:
            saved = _save_traceback(args.command)
            where = f"traceback saved to {saved}" if saved else "run with --debug for the traceback"
            print(
                f"torsionkit {args.command}: internal error: {type(exc).__name__}: "
                f"{_first_line(exc)} ({where}; please report it)",
                file=sys.stderr,
            )
        return EXIT_INTERNAL
    return EXIT_OK if result is None else int(result)


def _one_line_warning(command: str):
    """A ``warnings.showwarning`` that prints ``torsionkit CMD: warning: ...`` on one line."""

    def show(message, category, filename, lineno, file=None, line=None):
        text = " ".join(str(message).split())
        print(f"torsionkit {command}: warning: {text}", file=sys.stderr)

    return show


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _save_traceback(command: str) -> str | None:
    """Write the current exception's traceback to a new file in the temporary folder."""
    stamp = datetime.datetime.now().strftime("%Y%m%d-%H%M%S")
    try:
        fd, path = tempfile.mkstemp(prefix=f"torsionkit-{command}-{stamp}-", suffix=".txt")
        with os.fdopen(fd, "w") as handle:
            handle.write(f"torsionkit {command}: {' '.join(sys.argv)}\n")
            traceback.print_exc(file=handle)
    except OSError:
        return None
    return path


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
