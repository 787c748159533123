"""The kernels' numba cache: one folder per version of all kernel sources, one compiler at a time.

Batches start several processes at once on one node. After a kernel source
changed, none of them may delete a file another one loads, none may run
stale code, and the compilation is done once: one process compiles, the
others wait for it and load what it wrote. Each test runs on a copy of the
package, so the real cache is never touched.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import pytest

import torsionkit.kernels as kernels

SRC = Path(kernels.__file__).resolve().parents[2]
PROBE = Path(__file__).with_name("import_cache_probe.py")
N_PROCESSES = 8


def _environment(src, **extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("NUMBA_", "TORSIONKIT_"))}
    env.update(PYTHONPATH=str(src), NUMBA_NUM_THREADS="1", **extra)
    return env


def _start(src, mode, **extra):
    return subprocess.Popen(
        [sys.executable, str(PROBE), mode],
        env=_environment(src, **extra),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _finish(process):
    out, err = process.communicate(timeout=900)
    assert process.returncode == 0, err[-3000:]
    return json.loads(out)


def _run(src, mode, **extra):
    return _finish(_start(src, mode, **extra))


def _folders(src):
    return sorted(p.name for p in (src / "torsionkit/kernels/__pycache__").glob("numba-*"))


@pytest.fixture
def package(tmp_path):
    """A copy of the torsionkit package without any cache: its `src` folder."""
    shutil.copytree(
        SRC / "torsionkit", tmp_path / "torsionkit", ignore=shutil.ignore_patterns("__pycache__")
    )
    return tmp_path


def test_processes_started_together_after_a_source_change_compile_each_kernel_once(package):
    first = _run(package, "small")
    assert first["file"].startswith(str(package))
    assert first["compiled"], "the first process loaded kernels from some other cache"
    before = _folders(package)
    assert len(before) == 1

    with open(package / "torsionkit/kernels/rotation.py", "a") as source:
        source.write("# an edit: every kernel may inline this file\n")
    start = time.perf_counter()
    runs = [_finish(p) for p in [_start(package, "small") for _ in range(N_PROCESSES)]]
    seconds = time.perf_counter() - start

    for run in runs:
        assert run["values"] == first["values"]
    compiled = [name for run in runs for name in run["compiled"]]
    # Each kernel compiled by exactly one process, the others loaded it.
    assert sorted(compiled) == sorted(first["compiled"]), (seconds, [r["compiled"] for r in runs])
    # The new sources got their own folder; the old one is left to anyone still using it.
    after = _folders(package)
    assert len(after) == 2 and before[0] in after
    assert _run(package, "small")["compiled"] == []


def test_ordered_reductions_can_be_turned_off_and_give_the_same_bits(package):
    on = _start(package, "pairs")
    off = _start(package, "pairs", TORSIONKIT_ORDERED_REDUCTIONS="0")
    on, off = _finish(on), _finish(off)
    assert off["ordered_reductions"] is False
    assert on["values"] == off["values"]
    # The compiled code differs (when LLVM has the option), so does the cache folder.
    assert on["pair_sums_code"] and off["pair_sums_code"]
    if on["ordered_reductions"]:
        assert on["pair_sums_code"] != off["pair_sums_code"]
    assert on["cache_folder"] != off["cache_folder"]
    assert len(_folders(package)) == 2


def test_a_kernel_file_edited_after_the_key_was_taken_is_not_cached(package):
    # Its module's code is newer than the key: cached under it, it would be stale
    # for the next process. (torsionkit's own __init__ imports every kernel at once;
    # here the kernels package is imported alone.)
    script = """
import sys, types
sys.modules["torsionkit"] = types.ModuleType("torsionkit")
sys.modules["torsionkit"].__path__ = [sys.argv[1]]
import torsionkit.kernels as k
with open(k.HERE / "rotation.py", "a") as source:
    source.write("# edited meanwhile\\n")
from torsionkit.kernels import dihedral, rotation
print(type(rotation.murray_matrix._cache).__name__, type(dihedral.dihedrals._cache).__name__)
"""
    done = subprocess.run(
        [sys.executable, "-c", script, str(package / "torsionkit")],
        env=_environment(package),
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == ["NullCache", "KernelCache"]


def test_a_bad_setting_of_the_variable_is_an_error_naming_it():
    assert kernels.ordered_reductions_wanted({}) is True
    assert kernels.ordered_reductions_wanted({"TORSIONKIT_ORDERED_REDUCTIONS": "off"}) is False
    with pytest.raises(ValueError, match="TORSIONKIT_ORDERED_REDUCTIONS='maybe'"):
        kernels.ordered_reductions_wanted({"TORSIONKIT_ORDERED_REDUCTIONS": "maybe"})


def test_the_key_covers_every_source_and_the_options(tmp_path):
    (tmp_path / "a.py").write_text("x = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("y = 2\n")
    (tmp_path / "notes.txt").write_text("not a source")
    key = kernels.sources_key(tmp_path, "o=1")
    assert kernels.sources_key(tmp_path, "o=1") == key
    assert kernels.sources_key(tmp_path, "o=0") != key
    (tmp_path / "notes.txt").write_text("still not a source")
    assert kernels.sources_key(tmp_path, "o=1") == key
    (tmp_path / "sub" / "b.py").write_text("y = 3\n")
    assert kernels.sources_key(tmp_path, "o=1") != key


def test_prune_keeps_the_current_folder_the_recent_ones_and_those_in_use(tmp_path):
    folders = [tmp_path / f"numba-{i}" for i in range(6)]
    for folder in folders:
        folder.mkdir()
        (folder / "f.nbi").write_text("index")
    busy = kernels._lock(folders[5] / kernels.LOCK_NAME)  # the oldest, but compiling
    for age, folder in enumerate(reversed(folders)):
        os.utime(folder, (1e9 + age, 1e9 + age))  # numba-5 oldest, numba-0 newest
    try:
        removed = kernels.prune(folders[4], keep=2)  # the current one (just used)
    finally:
        busy.close()
    assert sorted(removed) == folders[2:4]
    assert [f.exists() for f in folders] == [True, True, False, False, True, True]


def test_the_lock_excludes_other_processes_and_is_reentrant_in_one(tmp_path):
    path = tmp_path / kernels.LOCK_NAME
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import fcntl, sys; f = open(sys.argv[1], 'a+b'); fcntl.flock(f, fcntl.LOCK_EX);"
            " print('locked', flush=True); sys.stdin.read()",
            str(path),
        ],
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline() == "locked\n"
        lock = kernels.CompileLock(path, timeout=0.3)
        lock.acquire()
        assert not lock.held  # gave up waiting: compiles without writing the cache
        lock.release()
    finally:
        holder.communicate("")
    lock = kernels.CompileLock(path, timeout=5.0)
    lock.acquire()
    lock.acquire()  # a callee compiled inside a kernel's compilation
    assert lock.held and lock.depth == 2
    lock.release()
    assert lock.held
    assert kernels._lock(path) is None  # another open file of this process is refused too
    lock.release()
    assert not lock.held and lock.depth == 0
    kernels._lock(path).close()


def test_a_kernel_whose_compilation_fails_releases_the_lock():
    from numba.core.errors import TypingError

    from torsionkit.kernels import rotation

    with pytest.raises(TypingError):
        rotation.murray_matrix("not", "numbers", "at all")
    assert kernels.LOCK.depth == 0 and not kernels.LOCK.held
