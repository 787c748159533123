"""The Monte Carlo loop's aids: the pair cache (kernels.paircache) and the crossing terms."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from torsionkit.kernels import dihedral as kdihedral
from torsionkit.kernels.energy import bonded as kbonded
from torsionkit.kernels.energy import crossing as kcrossing
from torsionkit.kernels.energy import paircache as kcache
from torsionkit.kernels.energy import total as kenergy

from conftest import DATA  # isort: skip
from reference import nonbonded_energy, rotate

COULOMB = 138.93545764438198


def system(seed, n):
    """Random atoms with LJ parameters, charges and ~10% exception pairs (some uncharged)."""
    rng = np.random.default_rng(seed)
    xyz = rng.uniform(0.0, 1.2, (n, 3))
    sigma = rng.uniform(0.1, 0.35, n)
    epsilon = rng.uniform(0.0, 0.8, n) * (rng.random(n) > 0.1)
    charge = rng.uniform(-0.8, 0.8, n) * (rng.random(n) > 0.2)
    pairs = {tuple(sorted(p)) for p in rng.integers(0, n, (n, 2)) if p[0] != p[1]}
    exceptions = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    # Pure exclusions (their own terms are zero): the cache covers ordinary pairs.
    exclusion = np.tile([0.0, 1.0, 0.0], (len(exceptions), 1))
    ff = tk.ForceField(sigma, epsilon, charge, exceptions=exceptions, exception_params=exclusion)
    return ff, xyz, sigma, epsilon, charge, exceptions


def ordinary(xyz, sigma, epsilon, charge, exceptions):
    lj, el, _, _ = nonbonded_energy(
        xyz, sigma, epsilon, charge, exceptions, np.zeros((len(exceptions), 3))
    )
    return lj + el


def rows(params):
    """The per-atom rows of the exception graph: (offsets, partners)."""
    return params.exc_offsets, params.exc_partner


def cache_of(params, xyz):
    p = params
    return kcache.pair_cache(
        p.half_sigma, p.sqrt_eps, p.charge, p.exc_offsets, p.exc_partner, p.coulomb, xyz
    )


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(8, 60), st.floats(-3.0, 3.0))
def test_cached_delta_equals_reference_and_accept_updates_the_cache(seed, n, angle):
    ff, xyz, sigma, epsilon, charge, exceptions = system(seed, n)
    params = ff.kernel_params()
    rng = np.random.default_rng(seed + 1)
    moving = np.sort(rng.choice(n, size=rng.integers(1, n), replace=False)).astype(np.int64)
    mask = np.zeros(n, dtype=np.uint8)
    mask[moving] = 1
    moved = xyz.copy()
    moved[moving] = rotate(xyz[moving], xyz[0], rng.normal(size=3), angle)
    matrix, cols = cache_of(params, xyz)
    after = np.empty((moving.size, cols.shape[1]))
    got = kcache.delta_pairs_cached(
        *rows(params), COULOMB, moving, mask, moved[moving], matrix, cols, after
    )
    want = ordinary(moved, sigma, epsilon, charge, exceptions) - ordinary(
        xyz, sigma, epsilon, charge, exceptions
    )
    scale = np.abs(matrix).sum() + np.abs(cache_of(params, moved)[0]).sum() + 1.0
    assert abs(got - want) <= 1e-12 * scale
    np.testing.assert_array_equal(cols[6, :n], 1.0)  # weights restored
    # Accepting brings the cache to what a fresh one of the moved frame holds, bit for bit.
    kcache.accept_pairs(*rows(params), COULOMB, moving, mask, moved[moving], matrix, cols, after)
    fresh_matrix, fresh_cols = cache_of(params, moved)
    np.testing.assert_array_equal(matrix, fresh_matrix)
    np.testing.assert_array_equal(cols, fresh_cols)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_move_to_the_same_place_gives_exactly_zero(seed):
    ff, xyz, *_ = system(seed, 40)
    params = ff.kernel_params()
    moving = np.arange(5, 30, 3, dtype=np.int64)
    mask = np.zeros(40, dtype=np.uint8)
    mask[moving] = 1
    matrix, cols = cache_of(params, xyz)
    after = np.empty((moving.size, cols.shape[1]))
    same = kcache.delta_pairs_cached(
        *rows(params), COULOMB, moving, mask, xyz[moving], matrix, cols, after
    )
    assert same == 0.0


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_refresh_rows_after_any_motion(seed):
    ff, xyz, *_ = system(seed, 30)
    params = ff.kernel_params()
    matrix, cols = cache_of(params, xyz)
    rng = np.random.default_rng(seed)
    atoms = rng.choice(30, size=7, replace=False).astype(np.int64)
    moved = xyz.copy()
    moved[atoms] += rng.normal(scale=0.1, size=(7, 3))  # not rigid
    kcache.refresh_rows(*rows(params), COULOMB, moved, atoms, matrix, cols)
    fresh_matrix, fresh_cols = cache_of(params, moved)
    np.testing.assert_array_equal(matrix, fresh_matrix)
    np.testing.assert_array_equal(cols, fresh_cols)


@pytest.fixture(scope="module")
def amber_peptide():
    """The capped peptide under amber14, its rotatable torsions and their crossing terms."""
    pytest.importorskip("openmm")
    traj = md.load(DATA / "peptide.pdb")
    ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    params = ff.kernel_params()
    torsions = tk.Molecule.from_trajectory(traj).rotatable_torsions(move="smaller")
    crossing = kcrossing.crossing_terms(params, torsions.moving, torsions.offsets)
    return ff, params, traj.xyz[0].astype(np.float64), torsions, crossing


def turned(frame, torsions, t, angle):
    """The new positions of torsion t's moving side after a rigid turn by angle (float64)."""
    moving = torsions.moving_atoms(t)
    after = frame.copy()
    kdihedral.torsion_moves(
        after, torsions.quartets[t : t + 1], moving, np.array([0, moving.size]),
        torsions.signs[t : t + 1], np.array([angle]), True,
    )  # fmt: skip
    return moving, after[moving]


@pytest.mark.parametrize("cached", [True, False])
def test_cached_energy_change_on_the_amber_peptide(amber_peptide, cached):
    # The Monte Carlo loop's one-torsion step (energy.delta_energy_turn), with
    # the pair cache and, as below 64 atoms, without (a matrix of no rows).
    ff, params, frame, torsions, (tor_ids, tor_off, exc_ids, exc_off) = amber_peptide
    n_atoms = frame.shape[0]
    matrix, cols = cache_of(params, frame) if cached else (np.zeros((0, 1)), np.zeros((7, 1)))
    work = kenergy.delta_workspace(params, n_atoms)
    mask = np.zeros(n_atoms, dtype=np.uint8)
    for t in range(0, len(torsions), 7):
        moving, new = turned(frame, torsions, t, 0.7)
        mask[moving] = 1
        cache = (matrix, cols, np.empty((moving.size, cols.shape[1])))
        crossing = (tor_ids[tor_off[t] : tor_off[t + 1]], exc_ids[exc_off[t] : exc_off[t + 1]])
        got = kenergy.delta_energy_cached_into(
            params, frame, moving, mask, new, work, cache, crossing
        )
        plain = kenergy.delta_energy_into(params, frame, moving, mask, new, work)
        mask[moving] = 0
        moved = frame.copy()
        moved[moving] = new
        full = ff.energy(moved)[0] - ff.energy(frame)[0]
        assert got == pytest.approx(plain, rel=1e-12, abs=1e-9)
        assert got == pytest.approx(full, rel=1e-6, abs=1e-6)


def test_crossing_terms_give_the_generic_bonded_change(amber_peptide):
    _, params, frame, torsions, (tor_ids, tor_off, exc_ids, exc_off) = amber_peptide
    n_atoms = frame.shape[0]
    slot = np.zeros(n_atoms)
    mask = np.zeros(n_atoms, dtype=np.uint8)
    for t in range(len(torsions)):
        moving = torsions.moving_atoms(t)
        # The listed terms are exactly those with atoms on both sides.
        side = np.isin(params.tor_atoms, moving).sum(axis=1)
        crossing = np.flatnonzero((side > 0) & (side < 4))
        np.testing.assert_array_equal(tor_ids[tor_off[t] : tor_off[t + 1]], crossing)
        one_side = np.isin(params.exc_pairs, moving).sum(axis=1) == 1
        live = (params.exc_qq != 0.0) | (params.exc_eps != 0.0)
        np.testing.assert_array_equal(
            np.sort(exc_ids[exc_off[t] : exc_off[t + 1]]), np.flatnonzero(one_side & live)
        )
        moving, new = turned(frame, torsions, t, 1.1)
        mask[moving] = 1
        slot[moving] = np.arange(moving.size)
        p = params
        listed = kcrossing.delta_crossing_torsions(
            p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, tor_ids[tor_off[t] : tor_off[t + 1]],
            frame, mask, new, slot,
        ) + kcrossing.delta_crossing_exceptions(
            p.exc_pairs, p.exc_qq, p.exc_sigma, p.exc_eps, exc_ids[exc_off[t] : exc_off[t + 1]],
            frame, mask, new, slot,
        )  # fmt: skip
        generic = kbonded.delta_torsions(
            p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, p.tor_offsets, p.tor_ids,
            frame, moving, mask, new, slot,
        ) + kbonded.delta_exceptions(
            p.exc_qq, p.exc_sigma, p.exc_eps, p.exc_offsets, p.exc_partner, p.exc_id,
            frame, moving, mask, new,
        )  # fmt: skip
        mask[moving] = 0
        assert listed == pytest.approx(generic, rel=1e-12, abs=1e-10)
