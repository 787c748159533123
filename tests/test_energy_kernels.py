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

from reference import (
    bonded_distances,
    buffered_energy,
    metropolis_chain,
    nonbonded_energy,
    rotate,
    torsion_energy,
)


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


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), n_atoms=st.integers(1, 40), density=st.floats(0.0, 0.3))
def test_exclusion_pairs_match_breadth_first_search_on_any_graph(seed, n_atoms, density):
    # Random graphs: rings of 3 and 4, hubs, bonds listed twice or both ways round.
    rng = np.random.default_rng(seed)
    upper = np.triu(rng.uniform(size=(n_atoms, n_atoms)) < density, k=1)
    bonds = np.argwhere(upper)
    if bonds.size and rng.uniform() < 0.5:
        bonds = np.concatenate([bonds, bonds[: len(bonds) // 2, ::-1]])
    excluded, pairs14 = exclusion_pairs(n_atoms, bonds.astype(np.int64).reshape(-1, 2))
    dist = bonded_distances(n_atoms, bonds)
    assert [tuple(p) for p in excluded.tolist()] == sorted(p for p, d in dist.items() if d <= 2)
    assert [tuple(p) for p in pairs14.tolist()] == sorted(p for p, d in dist.items() if d == 3)
    assert excluded.dtype == pairs14.dtype == np.int64


@pytest.mark.parametrize("bonds", [[[0, 1], [1, 2], [2, -4]], [[0, 1], [1, 3]]])
def test_exclusion_pairs_refuse_an_atom_index_out_of_range(bonds):
    with pytest.raises(ValueError, match="out of range for 3 atoms"):
        exclusion_pairs(3, np.array(bonds))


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


@njit
def _delta_for(form, params, frame, atoms, mask, new, work):
    return kenergy.delta_energy_for(form, params, frame, atoms, mask, new, work)


@pytest.mark.parametrize(
    ("n", "cutoff", "n_tors"), [(20, None, 0), (20, None, 10), (80, None, 10), (80, 0.9, 10)]
)
def test_form_specialised_kernels_give_the_bits_of_the_run_time_ones(n, cutoff, n_tors):
    # The Monte Carlo loop is compiled for form_of's marker: its energies and
    # changes are those of the kernels that pick the form at run time, bit for bit.
    rng = np.random.default_rng(n + n_tors)
    ff = _random_ff(n, rng, n_tors=n_tors, cutoff=cutoff)
    xyz = _spread_points(n, rng, box=2.0)
    params = ff.kernel_params()
    form = kenergy.form_of(params, n)
    want_class = kenergy.LJCutoff if cutoff else kenergy.LJScalar if n < 64 else kenergy.LJVector
    assert type(form) is want_class
    assert (form.torsions is None) == (n_tors == 0) and form.cmap is None
    got = kenergy.energy_components_for(form, params, xyz)
    np.testing.assert_array_equal(got, kenergy.energy_components(params, xyz))
    assert kenergy.total_energy_for(form, params, xyz) == kenergy.total_energy(params, xyz)
    work = kenergy.delta_workspace(params, n)
    mask = np.zeros(n, dtype=np.uint8)
    for size in (1, n // 3, n - 1):
        atoms = np.sort(rng.choice(n, size, replace=False)).astype(np.int64)
        mask[atoms] = 1
        new = xyz[atoms] + rng.normal(0, 0.05, (size, 3))
        want = kenergy.delta_energy(params, xyz, atoms, mask, new)
        assert _delta_for(form, params, xyz, atoms, mask, new, work) == want
        mask[atoms] = 0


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


# ------------------------------------------------------- MMFF94's buffered forms


def _buffered_params(rng, n, n_types, power):
    """Random atoms with buffered 14-7 tables, charges, exclusions and 1-4 pairs."""
    from torsionkit.forcefield.layout import PAIR_BUFFERED_14_7, energy_params

    types = rng.integers(0, n_types, n)
    rstar = rng.uniform(0.25, 0.45, (n_types, n_types))
    eps = rng.uniform(0.05, 0.5, (n_types, n_types))
    rstar, eps = (rstar + rstar.T) / 2, (eps + eps.T) / 2
    charge = rng.normal(0.0, 0.4, n)
    charge[rng.random(n) < 0.2] = 0.0
    pairs = sorted({tuple(sorted(rng.choice(n, 2, replace=False).tolist())) for _ in range(n)})
    pairs = np.array(pairs, dtype=np.int64)
    is14 = rng.random(len(pairs)) < 0.5
    excluded, pairs14 = pairs[~is14], pairs[is14]
    a, b = pairs[:, 0], pairs[:, 1]
    prefactor, buffer = 55.6, 0.005
    zeros = np.zeros(n)
    params = energy_params(
        sigma=zeros, epsilon=zeros, charge=charge, exceptions=pairs,
        exception_charge_prod=np.where(is14, 0.75 * charge[a] * charge[b], 0.0),
        exception_sigma=np.where(is14, rstar[types[a], types[b]], 0.0),
        exception_epsilon=np.where(is14, eps[types[a], types[b]], 0.0),
        torsions=np.zeros((0, 4), np.int64), torsion_periodicity=np.zeros(0),
        torsion_phase=np.zeros(0), torsion_k=np.zeros(0), cmap_atoms=np.zeros((0, 8), np.int64),
        cmap_map=np.zeros(0, np.int64), cmap_maps=[], coulomb=prefactor,
        pair_form=PAIR_BUFFERED_14_7, vdw_type=types, vdw_rstar=rstar, vdw_eps=eps,
        elec_buffer=buffer, elec_power=power,
    )  # fmt: skip

    def reference(xyz):
        terms = buffered_energy(
            xyz, types, rstar, eps, charge, excluded, pairs14, prefactor, buffer, power
        )
        return np.array(terms)

    return params, reference


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), power=st.sampled_from([1, 2]))
def test_buffered_pairs_and_their_change_match_the_reference(seed, power):
    rng = np.random.default_rng(seed)
    n = 30
    params, reference = _buffered_params(rng, n, 4, power)
    xyz = _spread_points(n, rng, box=1.6, min_dist=0.15)
    got = kenergy.energy_components(params, xyz)
    want = reference(xyz)
    np.testing.assert_allclose(got[:4], want, rtol=1e-12, atol=1e-10)
    assert got[4] == got[5] == 0.0
    moving = np.sort(rng.choice(n, 9, replace=False)).astype(np.int64)
    mask = np.zeros(n, dtype=np.uint8)
    mask[moving] = 1
    moved = xyz.copy()
    moved[moving] = rotate(xyz[moving], xyz[moving[0]], rng.normal(size=3), rng.uniform(-3, 3))
    delta = kenergy.delta_energy(params, xyz, moving, mask, np.ascontiguousarray(moved[moving]))
    assert delta == pytest.approx(reference(moved).sum() - want.sum(), rel=1e-10, abs=1e-9)
    same = kenergy.delta_energy(params, xyz, moving, mask, np.ascontiguousarray(xyz[moving]))
    assert same == 0.0


def test_buffered_forms_give_mmff94_on_a_ligand():
    # The layout of MMFF94's parameters (torsionkit.forcefield.mmff, from
    # RDKit) gives its vdW, electrostatics and torsions (reference_mmff).
    Chem = pytest.importorskip("rdkit.Chem")
    from reference_mmff import mmff_terms
    from torsionkit.forcefield.layout import PAIR_BUFFERED_14_7, energy_params
    from torsionkit.forcefield.mmff import mmff94_parameters

    mol = Chem.MolFromMolFile(str(DATA / "ligands" / "salbutamol.sdf"), removeHs=False)
    xyz = mol.GetConformer().GetPositions() / 10.0
    for dielectric in ("constant", "distance"):
        p = mmff94_parameters(mol, dielectric=dielectric, dielectric_constant=2.0)
        n = p.n_atoms
        pairs = np.concatenate([p.excluded, p.pairs14])
        is14 = np.arange(len(pairs)) >= len(p.excluded)
        a, b = pairs[:, 0], pairs[:, 1]
        rstar, eps = p.vdw_pair(a, b)
        v = np.asarray(p.torsion_v)
        # 0.5 (V1 (1 + cos phi) + V2 (1 - cos 2 phi) + V3 (1 + cos 3 phi)) as three
        # terms k (1 + cos(n phi - phase)).
        tors = np.repeat(np.asarray(p.torsions, dtype=np.int64).reshape(-1, 4), 3, axis=0)
        params = energy_params(
            sigma=np.zeros(n), epsilon=np.zeros(n), charge=p.charges, exceptions=pairs,
            exception_charge_prod=np.where(
                is14, p.scale14_electrostatic * p.charges[a] * p.charges[b], 0.0
            ),
            exception_sigma=np.where(is14, rstar, 0.0),
            exception_epsilon=np.where(is14, eps, 0.0),
            torsions=tors, torsion_periodicity=np.tile([1.0, 2.0, 3.0], len(v)),
            torsion_phase=np.tile([0.0, 180.0, 0.0], len(v)), torsion_k=0.5 * v.reshape(-1),
            cmap_atoms=np.zeros((0, 8), np.int64), cmap_map=np.zeros(0, np.int64), cmap_maps=[],
            coulomb=p.electrostatic_prefactor, pair_form=PAIR_BUFFERED_14_7,
            vdw_type=p.type_index, vdw_rstar=p.vdw_rstar, vdw_eps=p.vdw_epsilon,
            elec_buffer=p.electrostatic_buffer, elec_power=p.electrostatic_exponent,
        )  # fmt: skip
        got = kenergy.energy_components(params, xyz)
        want = mmff_terms(p, xyz)
        assert got[0] + got[2] == pytest.approx(want["vdw"], rel=1e-10, abs=1e-8)
        assert got[1] + got[3] == pytest.approx(want["electrostatic"], rel=1e-10, abs=1e-8)
        assert got[4] == pytest.approx(want["torsion"], rel=1e-10, abs=1e-8)


def test_buffered_pairs_in_the_monte_carlo_loop():
    # Other pair forms than LJ 12-6 take the loop's generic step (try_move):
    # the chain is the plain Metropolis chain of the reference energies.
    from torsionkit.kernels import montecarlo as kmc

    rng = np.random.default_rng(3)
    n = 24
    params, reference = _buffered_params(rng, n, 3, 2)
    xyz = _spread_points(n, rng, box=1.4, min_dist=0.2)
    # Two "torsions": rigid turns of atoms 12.. and 18.. about two axes.
    quartets = np.array([[0, 1, 2, 3], [4, 5, 6, 7]], dtype=np.int64)
    moving = np.concatenate([np.arange(12, n), np.arange(18, n)]).astype(np.int64)
    offsets = np.array([0, n - 12, n - 12 + n - 18], dtype=np.int64)
    signs = np.ones(2)
    n_steps = 200
    out, out_e = np.empty((n_steps, n, 3)), np.empty(n_steps)
    att, acc = np.zeros(2, np.int64), np.zeros(2, np.int64)
    state = xyz.copy()
    randoms = rng.random((n_steps, 3))
    cdf, steps = np.array([0.5, 1.0]), np.full(2, 0.5)
    kmc.run_chunk(
        params, state, 0.4, quartets, moving, offsets, signs, np.arange(2, dtype=np.int64),
        np.ones(2), np.arange(3, dtype=np.int64), cdf, steps, randoms, 1, 0, out, out_e, att,
        acc,
    )  # fmt: skip
    want, accepted = metropolis_chain(
        xyz, lambda x: reference(x).sum(), quartets.tolist(), [moving[: n - 12],
        moving[n - 12 :]], signs, [[(0, 1.0)], [(1, 1.0)]], cdf, steps, 0.4, randoms,
    )  # fmt: skip
    assert 0.1 < accepted.mean() < 0.9 and acc.sum() == accepted.sum()
    np.testing.assert_allclose(out, want, atol=1e-9)
    np.testing.assert_allclose(out_e, [reference(x).sum() for x in out], rtol=1e-10, atol=1e-8)
    # Rigid scans group their terms too (tested against full energies in test_rigidscan.py).
    from torsionkit.scan import terms as scan_terms

    assert scan_terms.rigid_terms(params, quartets, moving, offsets, [2, 2]) is not None
    # The two bodies that turn (atoms 12-17 and 18-23) stay rigid.
    for body in (slice(12, 18), slice(18, n)):
        d = np.linalg.norm(out[:, body, None] - out[:, None, body], axis=-1)
        np.testing.assert_allclose(d, d[:1].repeat(n_steps, 0), atol=1e-9)


@pytest.mark.parametrize("cutoff", [None, 0.8])
def test_frames_on_threads_give_each_frames_own_bits(cutoff):
    """energy_components_frames in blocks on threads = energy_components frame by frame."""
    import numba

    from torsionkit.kernels.threads import MIN_THREADED_WORK, blocks

    traj = md.load(DATA / "peptide.pdb")
    ff = tk.ForceField.steric(tk.Molecule.from_trajectory(traj), cutoff=cutoff)
    params = ff.kernel_params()
    rng = np.random.default_rng(3)
    n_frames = MIN_THREADED_WORK // traj.n_atoms**2 + 7  # just above the threshold
    xyz = traj.xyz[0].astype(np.float64) + rng.normal(0.0, 0.02, (n_frames, traj.n_atoms, 3))
    assert len(blocks(n_frames, traj.n_atoms)) - 1 == min(n_frames, 4 * numba.get_num_threads())
    assert len(blocks(n_frames - 8, traj.n_atoms)) == 2  # below it: one block
    want = np.array([kenergy.energy_components(params, frame) for frame in xyz])
    before = xyz.copy()
    threads = numba.get_num_threads()
    try:
        for n in sorted({1, threads}):
            numba.set_num_threads(n)
            np.testing.assert_array_equal(kenergy.energy_components_frames(params, xyz), want)
    finally:
        numba.set_num_threads(threads)
    np.testing.assert_array_equal(xyz, before)
