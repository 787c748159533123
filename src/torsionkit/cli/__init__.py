"""The ``torsionkit`` command: one subcommand per job.

Each subcommand lives in its own module with ``register(subparsers)``, which
adds its parser and sets ``func`` to a function taking the parsed arguments.
Errors the user can fix (bad files, bad options, impossible requests) are
reported as one line on stderr with exit status 2 and no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys

__all__ = ["main"]

# Subcommand modules, in the order ``--help`` lists them. A module missing from
# an older checkout is skipped, so each job can land on its own.
_SUBCOMMANDS = ("torsions", "set", "dihedrals", "scan", "sample", "prep")


class CommandError(Exception):
    """An error the user can fix; printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    from torsionkit import __version__

    parser = argparse.ArgumentParser(
        prog="torsionkit",
        description="Torsion moves, dihedral scans, torsion-space Monte Carlo and "
        "trajectory preprocessing. Angles in degrees, lengths in nm, energies in kJ/mol.",
    )
    parser.add_argument("--version", action="version", version=f"torsionkit {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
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
    """Run the command line; returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if getattr(args, "func", None) is None:
        parser.print_help(sys.stderr)
        return 2
    try:
        result = args.func(args)
    except KeyboardInterrupt:
        print(f"torsionkit {args.command}: interrupted", file=sys.stderr)
        return 130
    except (CommandError, ValueError, TypeError, OSError, ImportError) as exc:
        text = str(exc).strip()
        message = text.splitlines()[0] if text else type(exc).__name__
        print(f"torsionkit {args.command}: error: {message}", file=sys.stderr)
        return 2
    return 0 if result is None else int(result)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
