"""The exceptions torsionkit raises for input it cannot use.

Each is a subclass of the built-in exception that callers already catch
(``ValueError``, ``TypeError``, ``FileNotFoundError``, ``ImportError``), so
``except ValueError`` keeps working, and of :class:`TorsionkitError`, so a
caller (and the command line) can tell bad input from a bug: the CLI reports
exactly these as one-line errors with exit status 2; anything else is an
internal error.
"""

from __future__ import annotations

__all__ = [
    "FileFormatError",
    "InputError",
    "InputFileNotFoundError",
    "InputTypeError",
    "MissingExtraError",
    "TorsionkitError",
]


class TorsionkitError(Exception):
    """Base class of every error torsionkit raises for input it cannot use."""


class InputError(TorsionkitError, ValueError):
    """An argument or a file's content has a value torsionkit cannot use."""


class InputTypeError(TorsionkitError, TypeError):
    """An argument has a type torsionkit cannot use."""


class InputFileNotFoundError(TorsionkitError, FileNotFoundError):
    """A named input file, or an output's folder, does not exist."""


class FileFormatError(InputError):
    """A file cannot be read as its format; the message names the file and the line or record."""


class MissingExtraError(TorsionkitError, ImportError):
    """An optional dependency is not installed; the message names the extra that installs it."""
