"""The work folder of a batch: finished results kept on disk so a rerun resumes.

Layout of ``.OUT.torsionkit-work/`` (next to the output)::

    manifest.json      root seed entropy (drawn once when no seed is given)
    lock               held (flock) by the run using the folder
    results/KEY.pkl    one finished task's result, written atomically
    tasks/KEY/         scratch folder for the files a task writes

KEY hashes the task function, the arguments, the input record and the seed
(see :func:`task_key`), so a rerun with other arguments never picks up a
stale result. A result file appears by ``os.replace`` after it is complete,
so a run killed at any moment leaves either the whole result or none.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import pickle
import shutil
import tempfile
from pathlib import Path

import numpy as np

from torsionkit.errors import InputError

__all__ = ["WorkDir", "task_key", "work_folder_for"]

_SUFFIX = ".torsionkit-work"


def work_folder_for(output: str | os.PathLike) -> Path:
    """``DIR/.NAME.torsionkit-work`` for an output ``DIR/NAME`` (a name may hold ``{stem}``)."""
    path = Path(output)
    return path.parent / f".{path.name}{_SUFFIX}"


def task_key(fn, root: np.random.SeedSequence, index: int, identity: bytes) -> str:
    """Hex digest naming one task's result: function, seed, index and input identity."""
    digest = hashlib.sha256()
    name = f"{getattr(fn, '__module__', '')}.{getattr(fn, '__qualname__', repr(fn))}"
    for part in (name, repr(root.entropy), repr(root.spawn_key), str(int(index))):
        digest.update(part.encode())
        digest.update(b"\0")
    digest.update(identity)
    return digest.hexdigest()[:40]


class WorkDir:
    """A batch's work folder (created if missing); use as a context manager to hold its lock.

    Parameters
    ----------
    path : path
        The folder; its parent must exist.

    Raises
    ------
    InputError
        If another run holds the folder's lock.
    FileNotFoundError
        If the parent folder does not exist.
    """

    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self._lock = None

    def __enter__(self) -> WorkDir:
        import fcntl

        if not self.path.parent.is_dir():
            from torsionkit.errors import InputFileNotFoundError

            raise InputFileNotFoundError(
                f"output directory {str(self.path.parent)!r} does not exist"
            )
        (self.path / "results").mkdir(parents=True, exist_ok=True)
        (self.path / "tasks").mkdir(exist_ok=True)
        handle = open(self.path / "lock", "a")  # held until __exit__
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            raise InputError(
                f"work folder {self.path} is in use by another torsionkit run; wait for it or "
                f"stop it first"
            ) from None
        self._lock = handle
        return self

    def __exit__(self, *exc) -> None:
        if self._lock is not None:
            self._lock.close()
            self._lock = None

    def root_seed(self, seed) -> np.random.SeedSequence:
        """The batch's SeedSequence; with ``seed=None`` the entropy drawn by the first run."""
        from torsionkit.batch.tasks import seed_sequence

        if seed is not None:
            return seed_sequence(seed)
        manifest = self.path / "manifest.json"
        with contextlib.suppress(FileNotFoundError, ValueError, KeyError):
            return np.random.SeedSequence(int(json.loads(manifest.read_text())["entropy"]))
        root = np.random.SeedSequence()
        self._write(manifest, json.dumps({"entropy": str(root.entropy)}).encode())
        return root

    def has(self, key: str) -> bool:
        return (self.path / "results" / f"{key}.pkl").exists()

    def load(self, key: str):
        with open(self.path / "results" / f"{key}.pkl", "rb") as handle:
            return pickle.load(handle)

    def save(self, key: str, result) -> None:
        self._write(self.path / "results" / f"{key}.pkl", pickle.dumps(result, protocol=5))

    def scratch(self, key: str, *, clean: bool = True) -> str:
        """The task's own folder for files it writes, emptied first unless `clean` is false."""
        folder = self.path / "tasks" / key
        if clean and folder.exists():
            shutil.rmtree(folder)
        folder.mkdir(parents=True, exist_ok=True)
        return str(folder)

    def remove(self) -> None:
        """Delete the folder and everything in it (after the outputs are in place).

        The results go first: a removal stopped midway leaves tasks to run
        again, never a result whose files are gone.
        """
        self.__exit__()
        shutil.rmtree(self.path / "results", ignore_errors=True)
        shutil.rmtree(self.path, ignore_errors=True)

    def _write(self, target: Path, data: bytes) -> None:
        fd, tmp = tempfile.mkstemp(prefix=".tmp-", dir=target.parent)
        try:
            with os.fdopen(fd, "wb") as handle:
                handle.write(data)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise
