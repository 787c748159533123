"""Outputs checked against inputs and each other by file identity, before any work.

Two spellings name the same file when they reach the same inode: through
symbolic links, ``..``, hard links or a relative and an absolute path. An
output that does not exist yet is identified by its folder's inode and its
name. Every command calls :func:`check_outputs` once, with all its inputs
and outputs, so no run overwrites what it reads or writes two outputs to one
file.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Iterable, Mapping

from torsionkit.errors import InputError
from torsionkit.io.atomic import check_output_path

__all__ = ["absolute", "check_outputs", "file_identity"]


def absolute(path):
    """`path` (str or path-like) as an absolute str; anything else (None, a Topology) as it is.

    A task's paths are made absolute where it is made: a Dask worker runs it
    in its own working directory, which need not be the caller's.
    """
    if isinstance(path, (str, os.PathLike)):
        return os.path.abspath(os.fspath(path))
    return path


def file_identity(path: str | os.PathLike) -> tuple:
    """A key equal for two paths exactly when they name the same file (existing or not).

    Raises
    ------
    ValueError
        For a loop of symbolic links.
    """
    path = os.fspath(path)
    try:
        st = os.stat(path)
        return ("file", st.st_dev, st.st_ino)
    except FileNotFoundError:
        real = os.path.realpath(path)
        folder = os.path.dirname(real) or "."
        try:
            st = os.stat(folder)
        except FileNotFoundError:
            return ("missing", real)
        return ("new", st.st_dev, st.st_ino, os.path.basename(real))
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise InputError(f"{path!r} is a loop of symbolic links") from None
        raise


def _pairs(items) -> list[tuple[str, str]]:
    if items is None:
        return []
    if isinstance(items, Mapping):
        items = items.items()
    out = []
    for label, value in items:
        if value is None:
            continue
        if isinstance(value, (str, os.PathLike)):
            out.append((label, os.fspath(value)))
        else:
            out.extend((label, os.fspath(v)) for v in value if v is not None)
    return out


def check_outputs(
    inputs: Mapping | Iterable = (),
    outputs: Mapping | Iterable = (),
    allow: Iterable[tuple[str, str]] = (),
) -> None:
    """Refuse outputs that are an input, or another output, or cannot be written.

    Parameters
    ----------
    inputs, outputs : mapping or iterable of (label, path)
        Labels name the option in messages (``"-o"``, ``"--top"``); a path
        may be None (option not given) or a sequence of paths.
    allow : iterable of (output label, input label)
        Pairs that may name the same file (an updated checkpoint that is also
        the restart file, read whole before it is replaced).

    Raises
    ------
    ValueError
        Naming both paths, when an output is an input or two outputs are one
        file; or for an output that is a folder.
    FileNotFoundError
        If an output's folder does not exist.
    """
    allowed = set(allow)
    ins = [(label, path, file_identity(path)) for label, path in _pairs(inputs)]
    seen: dict[tuple, tuple[str, str]] = {}
    for label, path in _pairs(outputs):
        check_output_path(path, label)
        key = file_identity(path)
        for in_label, in_path, in_key in ins:
            if key == in_key and (label, in_label) not in allowed:
                raise InputError(
                    f"{label} {path!r} is the same file as {in_label} {in_path!r}: "
                    "write the output to another file"
                )
        if key in seen:
            other_label, other_path = seen[key]
            raise InputError(
                f"{label} {path!r} and {other_label} {other_path!r} are the same file: "
                "give each output its own file"
            )
        seen[key] = (label, path)
