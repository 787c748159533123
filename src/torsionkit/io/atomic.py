"""All-or-nothing output: temporaries beside the targets, renamed into place together.

A :class:`Transaction` hands out one temporary path per output, beside its
target and with its extension (so mdtraj and matplotlib pick the same
format). Every folder is checked, and a temporary file is created there and
removed, before the work; when the block succeeds every temporary is renamed
onto its target, and on any failure (or interruption) every temporary is
removed, so a failed run leaves no output, whole or partial.

The renames of one transaction are one group: Ctrl-C and SIGTERM wait until
all are done, and if one fails (a full disk, a folder made read-only meanwhile)
the targets already renamed are put back as they were, so the outputs are all
new or all as before. The old file of each target is kept as a hard link
until the group is done (a file system without hard links gets the renames
without that undo).

Temporaries are named ``.<target name>.tktmp-<pid>-<random><ext>``. A process
killed outright (SIGKILL) cannot remove its own; the next run writing the
same target removes those whose process is gone.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterator
from pathlib import Path

from torsionkit.errors import InputError, InputFileNotFoundError
from torsionkit.interrupts import deferred_interrupts
from torsionkit.io import mdtraj_compat as compat

__all__ = ["Transaction", "atomic_output", "check_output_path", "remove_stale_temporaries"]

_TAG = ".tktmp-"


def _folder(target: Path) -> Path:
    return target.parent if str(target.parent) else Path(".")


def check_output_path(path: str | os.PathLike, name: str = "output") -> Path:
    """Check that `path` can be written: its folder exists, it is not a folder itself.

    Raises
    ------
    FileNotFoundError
        If the folder of `path` does not exist.
    ValueError
        If `path` is a folder, or its folder is not a folder.
    """
    target = Path(path)
    folder = _folder(target)
    if not folder.exists():
        raise InputFileNotFoundError(
            f"{name} {str(target)!r}: output directory {str(folder)!r} does not exist"
        )
    if not folder.is_dir():
        raise InputError(f"{name} {str(target)!r}: {str(folder)!r} is not a directory")
    if target.is_dir():
        raise InputError(f"{name} {str(target)!r} is a directory: give a file name")
    return target


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except (PermissionError, OSError):
        return True
    return True


def remove_stale_temporaries(path: str | os.PathLike) -> list[Path]:
    """Remove temporaries of `path` left by runs that were killed; returns those removed.

    Only files named as this module names them, whose process no longer
    exists, are removed: a run writing the same target at the same time keeps
    its files.
    """
    target = Path(path)
    removed = []
    for candidate in _folder(target).glob(f".{target.name}{_TAG}*"):
        pid_text = candidate.name[len(target.name) + 1 + len(_TAG) :].split("-", 1)[0]
        if not pid_text.isdigit() or int(pid_text) == os.getpid() or _alive(int(pid_text)):
            continue
        with contextlib.suppress(FileNotFoundError, IsADirectoryError, PermissionError):
            candidate.unlink()
            removed.append(candidate)
    return removed


class Transaction:
    """Several outputs written to temporaries and renamed into place together.

    Use as a context manager: the renames happen when the block ends without
    an exception; otherwise every temporary is removed.

    Examples
    --------
    >>> with Transaction() as out:                       # doctest: +SKIP
    ...     traj.save(out.add("scan.dcd"))
    ...     write_table(out.add("scan.csv"))
    """

    def __init__(self):
        self._temps: dict[Path, Path] = {}
        self._keys: dict[Path, tuple] = {}  # target -> (file identity, name)

    def add(self, path: str | os.PathLike, name: str = "output") -> Path:
        """Check `path` and return the temporary path to write instead.

        Raises
        ------
        FileNotFoundError, ValueError
            As :func:`check_output_path`; ValueError also if `path` names the
            same file as an output added before (by file identity).
        OSError
            If no file can be created in the folder (read-only, full, ...).
        """
        from torsionkit.io.paths import file_identity  # paths imports this module

        target = check_output_path(path, name)
        key = file_identity(target)
        for other, (other_key, other_name) in self._keys.items():
            if key == other_key:  # two writers on one temporary would mix their bytes
                raise InputError(
                    f"{name} {str(target)!r} is the same file as {other_name} {str(other)!r}: "
                    "write each output to a file of its own"
                )
        self._keys[target] = (key, name)
        remove_stale_temporaries(target)
        suffix = compat.extension(target) or target.suffix or ".tmp"
        token = secrets.token_hex(4)
        tmp = _folder(target) / f".{target.name}{_TAG}{os.getpid()}-{token}{suffix}"
        self._temps[target] = tmp  # registered first: abort removes it whatever happens next
        try:
            # Probe the folder now, not after the work: a read-only folder fails here.
            with open(tmp, "x"):
                pass
        finally:
            # mdtraj's writers refuse to overwrite an existing file; and an
            # interrupt landing here must not leave the probe behind.
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
        return tmp

    def commit(self) -> None:
        """Rename every temporary that was written onto its target, all or none.

        Raises
        ------
        OSError
            If a rename fails; the targets renamed before it are then restored
            (or removed, where there was none), and every temporary is removed.
        """
        try:
            with deferred_interrupts():  # Ctrl-C waits until the group is renamed (or undone)
                done: list[_Rename] = []
                try:
                    for target, tmp in self._temps.items():
                        if os.path.lexists(tmp):
                            done.append(_Rename(target, tmp))
                            done[-1].run()
                except BaseException:
                    for rename in reversed(done):
                        rename.undo()
                    raise
                for rename in done:
                    rename.forget_old()
        finally:
            self.abort()

    def abort(self) -> None:
        """Remove every temporary (and files a writer added beside one)."""
        for tmp in self._temps.values():
            for leftover in [tmp, *tmp.parent.glob(tmp.name + ".*")]:
                with contextlib.suppress(FileNotFoundError, IsADirectoryError):
                    leftover.unlink()
        self._temps, self._keys = {}, {}

    def __enter__(self) -> Transaction:
        return self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.abort()


class _Rename:
    """One rename of a commit, and its undo: the old file is kept as a hard link meanwhile."""

    def __init__(self, target: Path, tmp: Path):
        self.target, self.tmp, self.replaced = target, tmp, False
        self.had_old = os.path.lexists(target)
        self.old: Path | None = None
        if self.had_old:
            old = tmp.parent / f"{tmp.stem}-old{tmp.suffix}"  # a name stale clean-up knows
            try:
                os.link(target, old, follow_symlinks=False)
                self.old = old
            except OSError:  # no hard links on this file system: no undo for this one
                pass

    def run(self) -> None:
        os.replace(self.tmp, self.target)
        self.replaced = True

    def undo(self) -> None:
        with contextlib.suppress(OSError):
            if not self.replaced:  # the target is still the old file
                self.forget_old()
            elif self.old is not None:
                os.replace(self.old, self.target)  # the old file back
            elif not self.had_old:
                os.unlink(self.target)

    def forget_old(self) -> None:
        if self.old is not None:
            with contextlib.suppress(OSError):
                os.unlink(self.old)


@contextlib.contextmanager
def atomic_output(path: str | os.PathLike, name: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside `path`; rename it onto `path` on success.

    A :class:`Transaction` of one output: if the body raises (or is
    interrupted), the temporary file is removed and `path` is left as it was.

    Raises
    ------
    FileNotFoundError
        If the directory of `path` does not exist.
    ValueError
        If `path` is a directory.
    """
    with Transaction() as transaction:
        yield transaction.add(path, name)
