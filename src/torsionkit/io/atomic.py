"""File helpers shared by the jobs: atomic output and trajectory loading."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from torsionkit.errors import InputFileNotFoundError

__all__ = ["atomic_output"]


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike) -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` on success.

    The temporary file keeps the extension of `path`, so mdtraj picks the same
    format from it. If the body raises (or is interrupted), the temporary file
    is removed and `path` is left as it was: a failed run never leaves a
    half-written output behind.

    Raises
    ------
    FileNotFoundError
        If the directory of `path` does not exist.
    """
    target = Path(path)
    directory = target.parent if str(target.parent) else Path(".")
    if not directory.is_dir():
        raise InputFileNotFoundError(f"output directory {str(directory)!r} does not exist")
    suffix = "".join(target.suffixes) or ".tmp"
    fd, tmp_name = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=suffix, dir=directory)
    os.close(fd)
    # mdtraj refuses to overwrite an existing file, so hand it a fresh name.
    os.unlink(tmp_name)
    tmp = Path(tmp_name)
    try:
        yield tmp
        os.replace(tmp, target)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
