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
from hypothesis import given, settings
from hypothesis import strategies as st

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


# ----------------------------------------------------------------- in process
# The pair sums are plain IEEE arithmetic added in source order, so every
# compiled copy gives the bits of a left-to-right loop; with fastmath reassoc
# back in, LLVM's vectorised order would not match these references.


@pytest.fixture(scope="module")
def peptide():
    import mdtraj as md

    import torsionkit as tk
    from conftest import DATA

    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ffs = {
        "steric": tk.ForceField.steric(mol),
        "amber14": tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml"),
    }
    return mol, traj.xyz[0].astype(np.float64), ffs


@settings(max_examples=12, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), name=st.sampled_from(["steric", "amber14"]))
def test_pair_sums_are_left_to_right_sums(peptide, seed, name):
    from torsionkit.kernels.energy import nonbonded as knb
    from torsionkit.kernels.energy import total as kenergy

    from reference import ordered_delta_pairs, ordered_pairs

    mol, frame, ffs = peptide
    params = ffs[name].kernel_params()
    rng = np.random.default_rng(seed)
    xyz = frame + rng.normal(0.0, 0.02, frame.shape)
    out = np.zeros(kenergy.N_COMPONENTS)
    knb.pairs_all(params, xyz, out)
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    offsets, partners = params.exc_offsets, params.exc_partner
    want = ordered_pairs(hs, se, q, offsets, partners, xyz, params.coulomb, knb.MIN_VECTOR_ROW)
    assert (out[0].hex(), out[1].hex()) == (want[0].hex(), want[1].hex())

    ts = mol.rotatable_torsions(move="smaller")
    moving = np.ascontiguousarray(ts.moving_atoms(int(rng.integers(len(ts)))), dtype=np.int64)
    mask = np.zeros(xyz.shape[0], dtype=np.uint8)
    mask[moving] = 1
    new = np.ascontiguousarray(xyz[moving] + rng.normal(0.0, 0.05, (moving.size, 3)))
    work = kenergy.delta_workspace(params, xyz.shape[0])
    work[7, moving] = np.arange(moving.size)
    # As the Monte Carlo plan passes it: None (no Coulomb loops compiled) if uncharged.
    charged = True if np.any(q != 0.0) else None
    got = knb.delta_pairs_all(hs, se, q, offsets, partners, xyz, moving, mask, new, work, charged)
    want = ordered_delta_pairs(hs, se, q, offsets, partners, xyz, moving, new, knb.PAD)
    assert (got[0].hex(), got[1].hex()) == (want[0].hex(), want[1].hex())
    # The same place: before and after sums are the same sums, so exactly 0.
    same = knb.delta_pairs_all(
        hs,
        se,
        q,
        offsets,
        partners,
        xyz,
        moving,
        mask,
        np.ascontiguousarray(xyz[moving]),
        work,
        charged,
    )
    assert same == (0.0, 0.0)
