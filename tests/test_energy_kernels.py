"""Energy kernels against the numpy references, and the change of energy of a move."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

import torsionkit as tk
from conftest import DATA
from torsionkit.forcefield import exclusion_pairs
from torsionkit.kernels import dihedral as kdihedral
from torsionkit.kernels.energy import total as kenergy

from reference import bonded_distances, nonbonded_energy, torsion_energy


def _random_ff(n, rng, *, n_exc=None, n_tors=10, cutoff=None, switch=None):
    """A force field with random parameters, random exceptions and torsions."""
    sigma = rng.uniform(0.1, 0.35, n)
    epsilon = rng.uniform(0.0, 0.8, n)
    epsilon[rng.random(n) < 0.1] = 0.0
    charge = rng.normal(0, 0.4, n)
    n_exc = n if n_exc is None else n_exc
    pairs = set()
    while len(pairs) < n_exc:
        a, b = sorted(rng.choice(n, 2, replace=False).tolist())
        pairs.add((a, b))
    pairs = np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2)
    exc = np.column_stack(
        [rng.normal(0, 0.1, n_exc), rng.uniform(0.1, 0.3, n_exc), rng.uniform(0, 0.5, n_exc)]
    )
    exc[rng.random(n_exc) < 0.5] = 0.0  # pure exclusions
    quartets = np.array([rng.choice(n, 4, replace=False) for _ in range(n_tors)], dtype=np.int64)
    tparams = np.column_stack(
        [rng.integers(1, 5, n_tors), rng.uniform(-180, 180, n_tors), rng.uniform(0, 10, n_tors)]
    )
    return tk.ForceField(
        sigma,
        epsilon,
        charge,
        pairs,
        exc,
        quartets.reshape(-1, 4),
        tparams.reshape(-1, 3),
        cutoff=cutoff,
        switch_distance=switch,
    )


def _reference_total(ff, xyz):
    lj, el, lj14, el14 = nonbonded_energy(
        xyz,
        ff.sigma,
        ff.epsilon,
        ff.charge,
        ff.exceptions,
        np.column_stack([ff.exception_charge_prod, ff.exception_sigma, ff.exception_epsilon]),
        cutoff=ff.cutoff,
        switch=ff.switch_distance,
        dielectric=ff.reaction_field_dielectric,
    )
    tors = torsion_energy(xyz, ff.torsions, ff.torsion_periodicity, ff.torsion_phase, ff.torsion_k)
    return np.array([lj, el, lj14, el14, tors])


def _spread_points(n, rng, box=2.5, min_dist=0.12):
    """Random points in a box no closer than min_dist (keeps LJ moderate)."""
    pts = []
    while len(pts) < n:
        p = rng.uniform(0, box, 3)
        if all(np.linalg.norm(p - q) >= min_dist for q in pts):
            pts.append(p)
    return np.array(pts)


@pytest.mark.parametrize(("cutoff", "switch"), [(None, None), (0.6, None), (0.9, 0.7), (3.0, None)])
def test_components_match_reference(cutoff, switch):
    rng = np.random.default_rng(1)
    ff = _random_ff(120, rng, cutoff=cutoff, switch=switch)
    xyz = _spread_points(120, rng)
    got = ff.components(xyz)
    want = _reference_total(ff, xyz)
    names = ("lj", "coulomb", "lj14", "coulomb14", "torsion")
    for name, value in zip(names, want, strict=True):
        np.testing.assert_allclose(got[name][0], value, rtol=1e-10, atol=1e-9, err_msg=name)
    assert got["cmap"][0] == 0.0
    np.testing.assert_allclose(ff.energy(xyz)[0], want.sum(), rtol=1e-10, atol=1e-9)


def test_cell_list_equals_all_pairs_with_cutoff_on_protein():
    """On ~3300 atoms the cell list finds exactly the pairs the reference does."""
    traj = md.load(DATA / "protein.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.steric(mol, charges=np.random.default_rng(0).normal(0, 0.3, mol.n_atoms),
                              cutoff=0.8)  # fmt: skip
    xyz = traj.xyz[0].astype(np.float64)
    want = _reference_total(ff, xyz)
    got = ff.components(xyz)
    np.testing.assert_allclose(got["lj"][0], want[0], rtol=1e-9)
    np.testing.assert_allclose(got["coulomb"][0], want[1], rtol=1e-9)
    np.testing.assert_allclose(got["lj14"][0] + got["coulomb14"][0], want[2] + want[3], rtol=1e-9)


def test_exclusion_pairs_match_breadth_first_search():
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    excluded, pairs14 = exclusion_pairs(mol.n_atoms, mol.bonds)
    dist = bonded_distances(mol.n_atoms, mol.bonds)
    want_excl = sorted(p for p, d in dist.items() if d in (1, 2))
    want_14 = sorted(p for p, d in dist.items() if d == 3)
    assert [tuple(p) for p in excluded.tolist()] == want_excl
    assert [tuple(p) for p in pairs14.tolist()] == want_14


def _move(frame, ts, t, angle):
    """Moving atoms of torsion t, and their positions after turning it by `angle` radians."""
    moving = ts.moving_atoms(t)
    after = frame.copy()
    kdihedral.torsion_moves(
        after, ts.quartets[t : t + 1], moving, np.array([0, moving.size]), ts.signs[t : t + 1],
        np.array([angle]), True,
    )  # fmt: skip
    return moving, after


def _check_deltas(ff, traj, n_moves, seed, move="smaller"):
    mol = tk.Molecule.from_trajectory(traj)
    ts = mol.rotatable_torsions(move=move)
    rng = np.random.default_rng(seed)
    params = ff.kernel_params()
    frame = traj.xyz[0].astype(np.float64)
    for _ in range(n_moves):
        t = int(rng.integers(len(ts)))
        moving, after = _move(frame, ts, t, rng.uniform(-np.pi, np.pi))
        mask = np.zeros(mol.n_atoms, dtype=np.uint8)
        mask[moving] = 1
        before_copy = frame.copy()
        delta = kenergy.delta_energy(params, frame, moving, mask, after[moving])
        np.testing.assert_array_equal(frame, before_copy)  # frame untouched
        e_before = kenergy.total_energy(params, frame)
        e_after = kenergy.total_energy(params, after)
        want = e_after - e_before
        # The difference of two totals is itself only good to a few ulps of the totals.
        rounding = 1e-12 * max(abs(e_before), abs(e_after))
        assert abs(delta - want) <= 1e-6 * abs(want) + rounding + 1e-9
        if e_after < e_before + 500.0:  # walk on, as a sampler would, away from clashes
            frame = after


@pytest.mark.parametrize("cutoff", [None, 0.9])
def test_delta_equals_difference_of_totals_small_molecule(cutoff):
    traj = md.load(DATA / "ligands" / "atorvastatin.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    charges = np.random.default_rng(3).normal(0, 0.3, mol.n_atoms)
    ff = tk.ForceField.steric(mol, charges=charges, cutoff=cutoff)
    _check_deltas(ff, traj, 40, seed=4)


@pytest.mark.parametrize("cutoff", [None, 1.0])
def test_delta_equals_difference_of_totals_protein(cutoff):
    traj = md.load(DATA / "protein.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    charges = np.random.default_rng(5).normal(0, 0.3, mol.n_atoms)
    ff = tk.ForceField.steric(mol, charges=charges, cutoff=cutoff)
    _check_deltas(ff, traj, 6 if cutoff is None else 15, seed=6)


def test_delta_with_torsion_terms_across_the_bond():
    """Random parameters with torsions: every straddling torsion term changes exactly."""
    rng = np.random.default_rng(7)
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ts = mol.rotatable_torsions()
    quartets = np.concatenate([ts.quartets, rng.integers(0, mol.n_atoms, (30, 4))])
    quartets = np.array([q for q in quartets if len(set(q.tolist())) == 4])
    n_t = quartets.shape[0]
    tparams = np.column_stack(
        [rng.integers(1, 4, n_t), rng.uniform(-180, 180, n_t), rng.uniform(0, 5, n_t)]
    )
    base = tk.ForceField.steric(mol)
    ff = tk.ForceField(
        base.sigma, base.epsilon, base.charge, base.exceptions,
        np.column_stack([base.exception_charge_prod, base.exception_sigma,
                         base.exception_epsilon]),
        quartets, tparams,
    )  # fmt: skip
    _check_deltas(ff, traj, 30, seed=8, move="last")


def test_coincident_atoms_are_finite_and_huge():
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.steric(mol, charges=np.linspace(-0.5, 0.5, mol.n_atoms))
    xyz = traj.xyz[0].astype(np.float64)
    far_apart = np.argmax(np.linalg.norm(xyz - xyz[0], axis=1))
    clash = xyz.copy()
    clash[far_apart] = clash[0]
    e0, e1 = ff.energy(xyz)[0], ff.energy(clash)[0]
    assert np.isfinite(e1)
    assert e1 - e0 > 1e6


points = st.integers(min_value=0, max_value=2**32 - 1)


@settings(max_examples=25)
@given(seed=points)
def test_energy_invariant_under_rigid_motion(seed):
    rng = np.random.default_rng(seed)
    ff = _random_ff(40, rng, cutoff=None if seed % 2 else 0.7)
    xyz = _spread_points(40, rng, box=1.5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    moved = xyz @ q.T + rng.normal(0, 5, 3)
    np.testing.assert_allclose(ff.energy(moved), ff.energy(xyz), rtol=1e-9, atol=1e-8)


@settings(max_examples=25)
@given(seed=points)
def test_delta_is_antisymmetric_and_zero_for_no_move(seed):
    rng = np.random.default_rng(seed)
    ff = _random_ff(50, rng, cutoff=None if seed % 2 else 0.8)
    params = ff.kernel_params()
    xyz = _spread_points(50, rng, box=1.8)
    moving = np.sort(rng.choice(50, int(rng.integers(1, 50)), replace=False)).astype(np.int64)
    mask = np.zeros(50, dtype=np.uint8)
    mask[moving] = 1
    assert kenergy.delta_energy(params, xyz, moving, mask, xyz[moving].copy()) == 0.0
    # A rigid rotation of the moving set about its centroid, then back.
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    centre = xyz[moving].mean(axis=0)
    new = (xyz[moving] - centre) @ q.T + centre
    after = xyz.copy()
    after[moving] = new
    forward = kenergy.delta_energy(params, xyz, moving, mask, new)
    backward = kenergy.delta_energy(params, after, moving, mask, xyz[moving].copy())
    assert forward == pytest.approx(-backward, rel=1e-9, abs=1e-9)
    want = kenergy.total_energy(params, after) - kenergy.total_energy(params, xyz)
    assert forward == pytest.approx(want, rel=1e-6, abs=1e-6)


def test_empty_move_and_float32_frames():
    rng = np.random.default_rng(9)
    ff = _random_ff(30, rng)
    xyz = _spread_points(30, rng, box=1.5)
    params = ff.kernel_params()
    empty = np.zeros(0, dtype=np.int64)
    assert kenergy.delta_energy(params, xyz, empty, np.zeros(30, np.uint8), xyz[:0]) == 0.0
    e32 = ff.energy(xyz.astype(np.float32))[0]
    assert e32 == pytest.approx(ff.energy(xyz.astype(np.float32).astype(np.float64))[0])


@njit
def _deltas_reusing_work(params, frame, movings, offsets, new_xyz, mask, work):
    """delta_energy_into over many moves with one work space, from compiled code."""
    out = np.empty(offsets.shape[0] - 1)
    for t in range(out.shape[0]):
        atoms = movings[offsets[t] : offsets[t + 1]]
        for a in atoms:
            mask[a] = 1
        new = new_xyz[offsets[t] : offsets[t + 1]]
        out[t] = kenergy.delta_energy_into(params, frame, atoms, mask, new, work)
        for a in atoms:
            mask[a] = 0
    return out


@pytest.mark.parametrize("cutoff", [None, 0.9])
def test_delta_into_reused_work_space_equals_delta_energy(cutoff):
    # One work space, dirtied by every call (and filled with nan first), must
    # give exactly what the allocating delta_energy gives, move after move.
    rng = np.random.default_rng(11)
    ff = _random_ff(70, rng, n_tors=40, cutoff=cutoff)
    xyz = _spread_points(70, rng, box=2.0)
    params = ff.kernel_params()
    movings, offsets, new_xyz = [], [0], []
    for size in rng.integers(1, 40, 25):
        atoms = np.sort(rng.choice(70, size, replace=False))
        movings.append(atoms)
        offsets.append(offsets[-1] + size)
        new_xyz.append(xyz[atoms] + rng.normal(0, 0.05, (size, 3)))
    movings = np.concatenate(movings).astype(np.int64)
    new_xyz = np.concatenate(new_xyz)
    offsets = np.array(offsets, dtype=np.int64)
    work = kenergy.delta_workspace(params, 70)
    work[:] = np.nan
    mask = np.zeros(70, dtype=np.uint8)
    got = _deltas_reusing_work(params, xyz, movings, offsets, new_xyz, mask, work)
    for t in range(len(got)):
        atoms = movings[offsets[t] : offsets[t + 1]]
        mask[atoms] = 1
        want = kenergy.delta_energy(params, xyz, atoms, mask, new_xyz[offsets[t] : offsets[t + 1]])
        mask[atoms] = 0
        assert got[t] == want


def _on_the_cutoff(xyz, rng, cutoff, n_pairs):
    """Move some atoms to exactly the cutoff (along an axis) or just inside it from another."""
    xyz = xyz.copy()
    n = xyz.shape[0]
    for _ in range(n_pairs):
        a, b = rng.choice(n, 2, replace=False)
        axis = np.zeros(3)
        axis[rng.integers(3)] = 1.0
        factor = 1.0 if rng.random() < 0.5 else 1.0 - 1e-12
        xyz[b] = xyz[a] + factor * cutoff * axis
    return xyz


@pytest.mark.parametrize("seed", range(6))
def test_cutoff_kernels_match_pair_matrix_reference(seed):
    from torsionkit.kernels.energy import cells as kcells

    from reference import cutoff_pair_matrix

    rng = np.random.default_rng(100 + seed)
    n = 150
    cutoff = float(rng.uniform(0.5, 1.0))
    switch = None if seed % 2 else 0.8 * cutoff
    ff = _random_ff(n, rng, n_exc=2 * n, cutoff=cutoff, switch=switch)
    params = ff.kernel_params()
    xyz = _on_the_cutoff(_spread_points(n, rng, box=2.2), rng, cutoff, 10)

    def matrix(coords):
        return cutoff_pair_matrix(coords, ff.sigma, ff.epsilon, ff.charge, ff.exceptions,
                                  cutoff, switch, ff.reaction_field_dielectric)  # fmt: skip

    e = matrix(xyz)
    out = np.zeros(kenergy.N_COMPONENTS)
    kcells.pairs_cells(params, xyz, out)
    want = np.triu(e).sum()
    scale = np.abs(np.triu(e)).sum()
    assert abs(out[0] + out[1] - want) <= 1e-11 * scale + 1e-12

    moving = np.sort(rng.choice(n, int(rng.integers(1, n // 2)), replace=False)).astype(np.int64)
    fixed = np.setdiff1d(np.arange(n), moving)
    mask = np.zeros(n, dtype=np.uint8)
    mask[moving] = 1
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    centre = xyz[moving].mean(axis=0)
    after = xyz.copy()
    after[moving] = (xyz[moving] - centre) @ q.T + centre
    e_after = matrix(after)
    want = e_after[np.ix_(moving, fixed)].sum() - e[np.ix_(moving, fixed)].sum()
    scale = np.abs(e_after[np.ix_(moving, fixed)]).sum() + np.abs(e[np.ix_(moving, fixed)]).sum()
    got = kcells.delta_pairs_cutoff(params, xyz, moving, mask, after[moving].copy())
    assert abs(got - want) <= 1e-11 * scale + 1e-12
    # Not moving at all changes nothing, exactly.
    assert kcells.delta_pairs_cutoff(params, xyz, moving, mask, xyz[moving].copy()) == 0.0
