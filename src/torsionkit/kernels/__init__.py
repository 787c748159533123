"""Compiled kernels: numba ``@njit`` functions on arrays and scalars only.

Nothing here validates its input or imports the rest of the package; the
public modules check arguments once and call these.

This module sets up two things before any kernel module is imported (see
docs/reproducibility.md):

- Numba's on-disk cache (``cache=True``) checks only the source file of the
  function it compiled, yet kernels inline kernels from other files (the
  Monte Carlo loop inlines the energy terms). So the kernels are cached in
  one folder per version of all the kernel sources together (a hash of
  them and of the LLVM options), never deleted from under a process, and
  a cross-process file lock makes one process compile a missing kernel
  while the others wait for it and then load what it wrote.
- The pair sums are plain IEEE arithmetic (no reassoc: see
  kernels.energy.nonbonded), which LLVM's loop vectoriser leaves scalar on
  x86 unless it may vectorise in-order reductions: `ordered_reductions`
  lets it, unless ``TORSIONKIT_ORDERED_REDUCTIONS=0``.
"""

from __future__ import annotations

import contextlib
import hashlib
import inspect
import os
import shutil
import sys
import tempfile
import time
from pathlib import Path

try:
    import fcntl
except ImportError:  # Windows: no locking, numba's own behaviour
    fcntl = None

from numba.core import event
from numba.core.caching import (
    CompileResultCacheImpl,
    FunctionCache,
    NullCache,
    _CacheLocator,
)
from numba.core.registry import CPUDispatcher
from numba.misc.appdirs import AppDirs

__all__: list[str] = []

HERE = Path(__file__).resolve().parent
ORDERED_REDUCTIONS_VARIABLE = "TORSIONKIT_ORDERED_REDUCTIONS"
# Cache folders of other source versions kept beside the current one (e.g.
# the other ordered-reductions setting, or a branch switched back to).
KEEP_OTHER_FOLDERS = 3
# Seconds a process waits for another one's compilation before compiling
# by itself (without saving: only the lock holder writes the cache).
LOCK_TIMEOUT = 900.0
LOCK_NAME = "compile.lock"


def ordered_reductions_wanted(environ=os.environ) -> bool:
    """Whether ``TORSIONKIT_ORDERED_REDUCTIONS`` asks for the LLVM option (default yes).

    Raises
    ------
    ValueError
        If the variable is set to something other than 1/0, true/false, yes/no, on/off.
    """
    value = environ.get(ORDERED_REDUCTIONS_VARIABLE, "").strip().lower()
    if value in ("", "1", "true", "yes", "on"):
        return True
    if value in ("0", "false", "no", "off"):
        return False
    raise ValueError(
        f"{ORDERED_REDUCTIONS_VARIABLE}={value!r}: expected 1 or 0 (true/false, yes/no, on/off)"
    )


def ordered_reductions() -> bool:
    """Let LLVM vectorise floating-point sums that must keep their order (process-wide).

    A loop ``s += term(j)`` without fastmath reassoc is then vectorised as
    an ordered reduction: the terms are computed in vector registers
    (packed divide and square root) and added one by one in source order.
    The option decides only which loops are vectorised, never a result (an
    ordered reduction is the scalar loop's sum, bit for bit), so code that
    numba compiled before, or in a process without it, gives the same bits.
    Returns whether the option was set (LLVM 13 or later has it).
    """
    import llvmlite.binding as llvm

    if llvm.llvm_version_info < (13,):
        return False
    llvm.set_option("torsionkit", "-force-ordered-reductions")
    return True


def sources_key(folder: Path, options: str = "", files: dict | None = None) -> str:
    """Hex digest of every ``*.py`` under `folder` (paths and bytes) and of `options`.

    `files`, if given, gets the digest of each file's bytes, by resolved path.
    """
    here = Path(folder)
    digest = hashlib.sha1(options.encode())
    for source in sorted(here.rglob("*.py")):
        data = source.read_bytes()
        digest.update(source.relative_to(here).as_posix().encode())
        digest.update(data)
        if files is not None:
            files[source.resolve()] = hashlib.sha1(data).hexdigest()
    return digest.hexdigest()[:20]


def cache_roots() -> list[Path]:
    """Where the kernels' cache folders may live, in order of preference.

    ``$NUMBA_CACHE_DIR/torsionkit-kernels`` if that variable is set, else
    the package's own ``kernels/__pycache__``, then the user's cache
    directory (``$XDG_CACHE_HOME/torsionkit/kernels`` on Linux) for a
    read-only install.
    """
    from numba.core import config

    if config.CACHE_DIR:
        return [Path(config.CACHE_DIR) / "torsionkit-kernels"]
    user = Path(AppDirs(appname="torsionkit", appauthor=False).user_cache_dir)
    return [HERE / "__pycache__", user / "kernels"]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        tempfile.TemporaryFile(dir=folder).close()
    except OSError:
        return False
    return True


def choose_folder(key: str, roots: list[Path]) -> Path | None:
    """The cache folder ``<root>/numba-<key>``: the first writable, else the first existing one.

    An existing read-only folder (a cache built into an image) is only read
    from. None if there is neither: the kernels are then not cached.
    """
    folders = [root / f"numba-{key}" for root in roots]
    for folder in folders:
        if _writable(folder):
            return folder
    for folder in folders:
        if folder.is_dir():
            return folder
    return None


def prune(folder: Path, keep: int = KEEP_OTHER_FOLDERS) -> list[Path]:
    """Delete the cache folders beside `folder` but the `keep` most recently used; legacy files.

    A folder whose lock another process holds (it is compiling into it) is
    left. A process still running older sources that loads from a deleted
    folder just compiles again. Errors are ignored. Returns what was removed.
    """
    removed = []
    try:
        os.utime(folder)  # marks it used
        others = [p for p in folder.parent.glob("numba-*") if p.is_dir() and p != folder]
        others.sort(key=lambda p: p.stat().st_mtime, reverse=True)
    except OSError:
        return removed
    for old in others[keep:]:
        lock = _lock(old / LOCK_NAME)
        if lock is None:
            continue
        try:
            shutil.rmtree(old, ignore_errors=True)
        finally:
            lock.close()
        removed.append(old)
    if folder.parent == HERE / "__pycache__":
        # Files of the scheme before this one (one cache per source file, in place).
        for entry in [
            *HERE.rglob("__pycache__/*.nb[ic]"),
            folder.parent / "torsionkit-kernels.sha1",
        ]:
            try:
                entry.unlink()
                removed.append(entry)
            except OSError:
                pass
    return removed


# ---------------------------------------------------------------- file lock
class _NoLock:
    def close(self) -> None:
        pass


def _try_lock(handle) -> bool:
    try:
        fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        return False
    return True


def _lock(path: Path, timeout: float = 0.0):
    """The file at `path`, locked once no other process holds it.

    None if it is still held after `timeout` seconds, or cannot be opened
    (a read-only folder: nothing may be written there anyway).
    """
    if fcntl is None:
        return _NoLock()
    try:
        handle = open(path, "a+b")  # noqa: SIM115 (open while the lock is held)
    except OSError:
        return None
    deadline = time.monotonic() + timeout
    pause = 0.01
    try:
        while not _try_lock(handle):
            if time.monotonic() > deadline:
                handle.close()
                return None
            time.sleep(pause)
            pause = min(2 * pause, 0.25)
    except OSError:  # a file system without locks: numba's own behaviour
        handle.close()
        return _NoLock()
    return handle


class CompileLock:
    """A cross-process lock (``flock``) on ``<folder>/compile.lock``, re-entrant in a process.

    Taken when a kernel misses the cache and released when it is saved (or
    its compilation failed); a kernel compiled inside another's compilation
    (a callee) only counts one level deeper. Numba compiles under its
    process-wide compiler lock, so one thread at a time gets here.
    """

    def __init__(self, path: Path, timeout: float = LOCK_TIMEOUT):
        self.path = path
        self.timeout = timeout
        self.depth = 0
        self._handle = None
        self._pid = os.getpid()

    @property
    def held(self) -> bool:
        """Whether this process holds the lock (so it may write the cache).

        False too if the lock file was deleted meanwhile (its folder pruned by
        a process of other sources): another process may then hold a new one.
        """
        if self._handle is None:
            return False
        if isinstance(self._handle, _NoLock):
            return True
        try:
            return os.stat(self.path).st_ino == os.fstat(self._handle.fileno()).st_ino
        except OSError:
            return False

    def acquire(self) -> None:
        if self._pid != os.getpid():  # a forked child does not hold its parent's lock
            self._pid, self.depth, self._handle = os.getpid(), 0, None
        if self.depth == 0:
            with contextlib.suppress(OSError):
                self.path.parent.mkdir(parents=True, exist_ok=True)
            self._handle = _lock(self.path, self.timeout)
        self.depth += 1  # only once the wait is over (it may be interrupted)

    def release(self) -> None:
        if self.depth == 0:
            return
        self.depth -= 1
        if self.depth == 0 and self._handle is not None:
            self._handle.close()  # closing the file releases the flock
            self._handle = None


# ------------------------------------------------------------- numba hooks
class KernelLocator(_CacheLocator):
    """Numba cache locator: ``<cache folder>/<folder of the source relative to kernels/>``.

    The source stamp is the key of all kernel sources, not the file's own.
    """

    def __init__(self, py_func, py_file):
        self._py_file = py_file
        self._lineno = py_func.__code__.co_firstlineno
        relative = Path(py_file).resolve().parent.relative_to(HERE)
        self._cache_path = str(FOLDER / relative)

    def get_cache_path(self):
        return self._cache_path

    def get_source_stamp(self):
        return KEY

    def get_disambiguator(self):
        return str(self._lineno)

    @classmethod
    def from_function(cls, py_func, py_file):
        return cls(py_func, py_file)


class KernelCacheImpl(CompileResultCacheImpl):
    """numba's CompileResultCacheImpl with the one locator of the kernels."""

    def __init__(self, py_func):
        # numba's CacheImpl.__init__ minus its search over locator classes
        # (and NUMBA_CACHE_LOCATOR_CLASSES), which could pick a per-file one.
        self._lineno = py_func.__code__.co_firstlineno
        qualname = getattr(py_func, "__qualname__", py_func.__name__)
        source = inspect.getfile(py_func)
        self._locator = KernelLocator(py_func, source)
        fullname = f"{Path(source).stem}.{qualname}"
        self._filename_base = self.get_filename_base(fullname, getattr(sys, "abiflags", ""))


class KernelCache(FunctionCache):
    """numba's FunctionCache; a miss waits for any process that is compiling, then looks again."""

    _impl_class = KernelCacheImpl

    def load_overload(self, sig, target_context):
        data = super().load_overload(sig, target_context)
        if data is not None:
            return data
        LOCK.acquire()
        try:
            # Another process may have saved it while this one waited.
            data = super().load_overload(sig, target_context)
        except BaseException:
            LOCK.release()
            raise
        if data is not None:
            LOCK.release()
        else:  # numba compiles now, holding the lock, and calls save_overload
            _announce_compile()
        return data

    def save_overload(self, sig, data):
        try:
            if LOCK.held:
                super().save_overload(sig, data)
        except OSError:
            pass  # a folder pruned or made read-only meanwhile: compiled again next time
        finally:
            LOCK.release()


#: Functions called (without arguments) once per process, when a kernel misses
#: the cache and is about to compile: the command line prints one line.
COMPILE_HOOKS: list = []
_announced = False


def _announce_compile() -> None:
    global _announced
    if _announced:
        return
    _announced = True
    for hook in COMPILE_HOOKS:
        hook()


class _FailedCompiles(event.Listener):
    """Releases the lock level of a kernel compilation that raised (no save_overload follows)."""

    def on_start(self, event):
        pass

    def on_end(self, event):
        dispatcher = event.data["dispatcher"]
        if not isinstance(getattr(dispatcher, "_cache", None), KernelCache):
            return
        # numba adds the overload inside the event, and saves it just after.
        if tuple(event.data["args"]) not in dispatcher.overloads:
            LOCK.release()


def _source(py_func) -> Path | None:
    """The resolved source file of `py_func` if it is under kernels/, else None."""
    try:
        path = Path(inspect.getfile(py_func)).resolve()
    except (TypeError, OSError):
        return None
    return path if path.is_relative_to(HERE) else None


def _unchanged(path: Path) -> bool:
    """Whether the source `path` (read when its module is imported) is the one KEY covers.

    A kernel module imported after an edit of its file would else be cached
    under the key of the sources before the edit.
    """
    if path not in _IMPORTED:
        try:
            _IMPORTED[path] = hashlib.sha1(path.read_bytes()).hexdigest()
        except OSError:
            _IMPORTED[path] = None
    return _IMPORTED[path] is not None and _IMPORTED[path] == _KEYED.get(path)


def _install() -> None:
    """Make ``@njit(cache=True)`` functions of this folder use KernelCache (others: numba's)."""
    numba_enable_caching = CPUDispatcher.enable_caching

    def enable_caching(self):
        path = _source(self.py_func)
        if path is None:
            numba_enable_caching(self)
        elif FOLDER is None or not _unchanged(path):
            self._cache = NullCache()  # compiled in memory, in every process
        else:
            self._cache = KernelCache(self.py_func)

    enable_caching.__doc__ = numba_enable_caching.__doc__
    CPUDispatcher.enable_caching = enable_caching
    event.register("numba:compile", _FailedCompiles())


ORDERED_REDUCTIONS = ordered_reductions_wanted() and ordered_reductions()
_KEYED: dict = {}  # digest of each kernel source as KEY saw it
_IMPORTED: dict = {}  # ... and as its module was imported
KEY = sources_key(HERE, f"ordered-reductions={ORDERED_REDUCTIONS}", _KEYED)
FOLDER = choose_folder(KEY, cache_roots())
LOCK = CompileLock(FOLDER / LOCK_NAME if FOLDER is not None else HERE / LOCK_NAME)
if FOLDER is not None:
    prune(FOLDER)
_install()
