"""Same bits whatever the order numba compiles or loads the kernels.

A compiled callee shared by several kernels (the pair sums of
kernels.nonbonded and kernels.cells) exists in several copies: its own, and
one linked into each caller, which numba's cache stores with that caller.
When the sums were compiled with fastmath reassoc, LLVM ordered the copies'
vectorised reductions differently, and a kernel loaded from the cache gave
other last bits once a fresh copy of the callee had been compiled in the
process. Here three processes share one cache: the first fills it, the
second first compiles (uncached) functions that call the callees and then
runs the cached kernels, the third runs them with nothing before. Energies,
energy changes and Monte Carlo chains must agree bit for bit.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("openmm")

PROBE = Path(__file__).with_name("determinism_probe.py")


def _run(mode, cache_dir):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(cache_dir))
    done = subprocess.run(
        [sys.executable, str(PROBE), mode],
        env=env,
        capture_output=True,
        text=True,
        timeout=600,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


def _differences(a, b):
    """(system, index, bits a, bits b) of every value that differs."""
    out = []
    for key in a:
        for i, (x, y) in enumerate(zip(a[key]["values"], b[key]["values"], strict=True)):
            if x != y:
                out.append((key, i, x, y))
    return out


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    cache = tmp_path_factory.mktemp("numba_cache")
    first = _run("plain", cache)
    assert any(cache.rglob("*.nbi")), "the first process cached nothing"
    return first, _run("fresh-first", cache), _run("plain", cache)


def test_cached_kernels_after_fresh_callees_give_the_same_bits(runs):
    first, fresh_first, plain = runs
    assert first.keys() == fresh_first.keys() == plain.keys()
    assert _differences(plain, fresh_first) == []
    assert _differences(first, plain) == []


def test_probe_really_moves_and_measures(runs):
    # A chain that rejected everything, or energies that are all equal, would
    # compare equal whatever the kernels did.
    plain = runs[2]
    for key, got in plain.items():
        values = np.array([float.fromhex(v) for v in got["values"]])
        assert np.isfinite(values).all(), key
        assert got["accepted"] > 0, key
        assert np.unique(values).size > values.size // 2, key
