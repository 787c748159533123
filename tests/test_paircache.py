"""The Monte Carlo loop's aids (pair cache, crossing terms) and the step that uses them."""

from __future__ import annotations

import importlib.util

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from torsionkit.kernels import dihedral as kdihedral
from torsionkit.kernels import montecarlo as kmc
from torsionkit.kernels.energy import bonded as kbonded
from torsionkit.kernels.energy import crossing as kcrossing
from torsionkit.kernels.energy import paircache as kcache

from conftest import DATA  # isort: skip
from reference import nonbonded_energy, rotate, torsion_energy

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


def cache_of(params, xyz):
    return kcache.pair_cache(params, xyz)


def form_of(params):
    """`delta_pairs_cached`'s leading arguments: the pair form's scalars."""
    return params.pair_form, params.coulomb, params.elec_buffer, params.elec_power


@settings(max_examples=25, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(8, 60), st.floats(-3.0, 3.0))
def test_cached_delta_equals_reference_and_accept_updates_the_cache(seed, n, angle):
    ff, xyz, sigma, epsilon, charge, exceptions = system(seed, n)
    params = ff.kernel_params()
    rng = np.random.default_rng(seed + 1)
    moving = np.sort(rng.choice(n, size=rng.integers(1, n), replace=False)).astype(np.int64)
    moved = xyz.copy()
    moved[moving] = rotate(xyz[moving], xyz[0], rng.normal(size=3), angle)
    matrix, cols, kept = cache_of(params, xyz)
    after = np.empty((moving.size, cols.shape[1]))
    got = kcache.delta_pairs_cached(
        *form_of(params), xyz, moving, moved[moving], matrix, cols, kept, after
    )
    want = ordinary(moved, sigma, epsilon, charge, exceptions) - ordinary(
        xyz, sigma, epsilon, charge, exceptions
    )
    scale = np.abs(matrix).sum() + np.abs(cache_of(params, moved)[0]).sum() + 1.0
    assert abs(got - want) <= 1e-12 * scale
    np.testing.assert_array_equal(cols, cache_of(params, xyz)[1])  # columns restored
    # Accepting brings the cache to what a fresh one of the moved frame holds, bit for bit.
    kcache.accept_pairs(moving, moved[moving], matrix, cols, after)
    fresh_matrix, fresh_cols, _ = cache_of(params, moved)
    np.testing.assert_array_equal(matrix, fresh_matrix)
    np.testing.assert_array_equal(cols, fresh_cols)


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_a_move_to_the_same_place_gives_exactly_zero(seed):
    ff, xyz, *_ = system(seed, 40)
    params = ff.kernel_params()
    moving = np.arange(5, 30, 3, dtype=np.int64)
    matrix, cols, kept = cache_of(params, xyz)
    after = np.empty((moving.size, cols.shape[1]))
    same = kcache.delta_pairs_cached(
        *form_of(params), xyz, moving, xyz[moving], matrix, cols, kept, after
    )
    assert same == 0.0


@settings(max_examples=10, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_refresh_rows_after_any_motion(seed):
    ff, xyz, *_ = system(seed, 30)
    params = ff.kernel_params()
    matrix, cols, kept = cache_of(params, xyz)
    rng = np.random.default_rng(seed)
    atoms = rng.choice(30, size=7, replace=False).astype(np.int64)
    moved = xyz.copy()
    moved[atoms] += rng.normal(scale=0.1, size=(7, 3))  # not rigid
    kcache.refresh_rows(*form_of(params), moved, atoms, matrix, cols, kept)
    fresh_matrix, fresh_cols, _ = cache_of(params, moved)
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
    crossing = kcrossing.crossing_terms(
        params, torsions.quartets, torsions.moving, torsions.offsets
    )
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


def reference_energy(ff):
    """The total energy of one frame by the numpy references (no cutoff)."""
    exc = np.stack([ff.exception_charge_prod, ff.exception_sigma, ff.exception_epsilon], axis=1)

    def energy(xyz):
        pairs = nonbonded_energy(
            xyz, ff.sigma, ff.epsilon, ff.charge, ff.exceptions, exc, coulomb=ff.coulomb
        )
        return sum(pairs) + torsion_energy(
            xyz, ff.torsions, ff.torsion_periodicity, ff.torsion_phase, ff.torsion_k
        )

    return energy


def check_steps_against_reference(
    params, energy, xyz, ts, n_steps=120, tol=1e-7, seed=5, cached=True
):
    """Drive the loop's one-torsion steps against the reference energies `energy(xyz)`.

    With `cached` False the steps sum the LJ pairs afresh (the fast step's
    path outside ``paircache.cache_pays``) instead of keeping the cache.

    Each step's Metropolis uniform is set from the reference change dE of
    that step, at exp(-beta (dE + tol)) on even steps (accept iff the
    kernel's change is below dE + tol) and exp(-beta (dE - tol)) on odd ones
    (reject iff above dE - tol): the chain is the reference chain only if
    every uphill change the loop computes is within tol of the reference's.
    The loop's frames and stored energies must then be the reference's too.
    """
    n_t, start = len(ts), xyz.copy()
    steps = np.full(n_t, np.radians(30.0))
    cdf = np.arange(1, n_t + 1) / n_t
    beta = 1.0 / (0.0083144626 * 600.0)
    randoms = np.random.default_rng(seed).random((n_steps, 3))
    e_now = energy(xyz)
    want, want_e, tested = [], [], []
    for s, (u_move, u_angle, _) in enumerate(randoms):
        t = min(int(np.searchsorted(cdf, u_move, side="right")), n_t - 1)
        j, k = ts.quartets[t, 1], ts.quartets[t, 2]
        atoms = ts.moving_atoms(t)
        trial = xyz.copy()
        theta = ts.signs[t] * steps[t] * (2.0 * u_angle - 1.0)
        trial[atoms] = rotate(trial[atoms], trial[j], trial[k] - trial[j], theta)
        e_new = energy(trial)
        bound = e_new - e_now + (tol if s % 2 == 0 else -tol)
        randoms[s, 2] = np.exp(-beta * bound) if bound > 0 else 0.5
        if bound > 0 and randoms[s, 2] > 0:
            tested.append(s % 2 == 0)
        if e_new - e_now <= 0 or randoms[s, 2] < np.exp(-beta * (e_new - e_now)):
            xyz, e_now = trial, e_new
        want.append(xyz)
        want_e.append(e_now)
    assert sum(tested) >= 20 and len(tested) - sum(tested) >= 20
    out = np.empty((n_steps, start.shape[0], 3))
    out_e = np.empty(n_steps)
    att = np.zeros(n_t, np.int64)
    acc = np.zeros(n_t, np.int64)
    comps = np.arange(n_t, dtype=np.int64), np.ones(n_t), np.arange(n_t + 1, dtype=np.int64)
    # The fast step with the pair cache, or summing the LJ pairs afresh, whatever
    # the plan picks for this size (both give the reference's chain).
    paths = list(kmc.plan(params, start.shape[0], comps[2]))
    paths[2], paths[3] = (True, None) if cached else (None, True)
    args = params, ts.quartets, ts.moving, ts.offsets
    stored = kmc._run_chunk(
        params, start, beta, ts.quartets, ts.moving, ts.offsets, ts.signs, *comps,
        cdf, steps, randoms, 1, 0, out, out_e, att, acc, kmc._crossing(*args, True),
        kmc.chunk_workspace(params, start, ts.offsets, paths[2]), *paths,
    )  # fmt: skip
    assert stored == n_steps
    np.testing.assert_allclose(out, np.array(want), atol=1e-9)
    np.testing.assert_allclose(out_e, want_e, rtol=1e-9, atol=1e-6)


@pytest.mark.parametrize(
    ("name", "cached"), [("dipeptide", True), ("dipeptide", False), ("peptide", True)]
)
def test_one_torsion_steps_match_the_reference_energy_changes(name, cached):
    # The Monte Carlo loop's one-torsion step puts the terms together itself,
    # with the pair cache or without it (summing the LJ pairs afresh, as the
    # loop does below MIN_CACHED_ATOMS), and the crossing terms.
    pytest.importorskip("openmm")
    traj = md.load(DATA / f"{name}.pdb")
    ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    ts = tk.Molecule.from_trajectory(traj).rotatable_torsions(move="smaller")
    xyz = traj.xyz[0].astype(np.float64)
    params = ff.kernel_params()
    check_steps_against_reference(params, reference_energy(ff), xyz, ts, cached=cached)


def test_crossing_terms_give_the_generic_bonded_change(amber_peptide):
    _, params, frame, torsions, (tor_ids, tor_off, exc_ids, exc_off) = amber_peptide
    n_atoms = frame.shape[0]
    slot = np.zeros(n_atoms)
    mask = np.zeros(n_atoms, dtype=np.uint8)
    for t in range(len(torsions)):
        moving = torsions.moving_atoms(t)
        # The listed terms are exactly those with a moving atom and a fixed one
        # off the axis j-k (the others keep their geometry under the turn).
        axis = torsions.quartets[t, 1:3]
        on_moving = np.isin(params.tor_atoms, moving)
        off_axis = ~on_moving & ~np.isin(params.tor_atoms, axis)
        crossing = np.flatnonzero(on_moving.any(axis=1) & off_axis.any(axis=1))
        np.testing.assert_array_equal(tor_ids[tor_off[t] : tor_off[t + 1]], crossing)
        # ... which, for a rotatable bond, are the quartets about the bond itself.
        np.testing.assert_array_equal(
            np.sort(params.tor_atoms[crossing][:, 1:3], axis=1),
            np.broadcast_to(np.sort(axis), (crossing.size, 2)),
        )
        pair_moving = np.isin(params.exc_pairs, moving)
        pair_off = ~pair_moving & ~np.isin(params.exc_pairs, axis)
        one_side = pair_moving.any(axis=1) & pair_off.any(axis=1)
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
            p.pair_form, None, p.elec_buffer, p.elec_power, p.exc_pairs, p.exc_qq, p.exc_sigma,
            p.exc_eps, exc_ids[exc_off[t] : exc_off[t + 1]], frame, mask, new, slot,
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


def axis_turn_cases():
    """(params, frame, torsions) of the amber14 peptide and of MMFF94 atorvastatin."""
    cases = []
    if importlib.util.find_spec("openmm") is not None:
        traj = md.load(DATA / "peptide.pdb")
        ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
        mol = tk.Molecule.from_trajectory(traj)
        cases.append((ff.kernel_params(), traj.xyz[0].astype(np.float64), mol))
    if importlib.util.find_spec("rdkit") is not None:
        from rdkit import Chem

        rdmol = Chem.MolFromMolFile(str(DATA / "ligands" / "atorvastatin.sdf"), removeHs=False)
        traj, mol = tk.from_rdkit(rdmol)
        ff = tk.ForceField.mmff94(rdmol, variant="MMFF94s")
        cases.append((ff.kernel_params(), traj.xyz[0].astype(np.float64), mol))
    return cases


@pytest.mark.parametrize("case", range(2))
def test_axis_quartets_change_as_the_reference_torsion_energy(case):
    # The quartets on a turned bond change their dihedral by exactly the turn:
    # their Fourier series, turned by angle addition, give the reference's change.
    cases = axis_turn_cases()
    assert len(cases) == 2, "openmm and rdkit are in the test extra"
    params, frame, mol = cases[case]
    p = params
    torsions = mol.rotatable_torsions(move="smaller")
    tor_ids, tor_off, _, _ = kcrossing.crossing_terms(
        params, torsions.quartets, torsions.moving, torsions.offsets
    )
    atoms, sign, coef, off, rest_ids, _ = kcrossing.axis_quartets(
        params, torsions.quartets, torsions.moving, torsions.offsets, tor_ids, tor_off
    )
    assert rest_ids.size == 0  # every crossing term of a rotatable bond is on the bond
    assert off[-1] > len(torsions)
    rng = np.random.default_rng(case)
    for t in range(len(torsions)):
        angle = rng.uniform(-np.pi, np.pi)
        turn = torsions.signs[t] * angle
        got = kcrossing.delta_axis_torsions(
            atoms, sign, coef, off[t], off[t + 1], frame, np.cos(turn), np.sin(turn)
        )
        same = kcrossing.delta_axis_torsions(atoms, sign, coef, off[t], off[t + 1], frame, 1.0, 0.0)
        assert same == 0.0
        terms = tor_ids[tor_off[t] : tor_off[t + 1]]
        moving, new = turned(frame, torsions, t, angle)
        moved = frame.copy()
        moved[moving] = new
        args = (p.tor_atoms[terms], p.tor_n[terms], np.rad2deg(p.tor_phase[terms]), p.tor_k[terms])
        want = torsion_energy(moved, *args) - torsion_energy(frame, *args)
        assert got == pytest.approx(want, rel=1e-9, abs=1e-9)


@pytest.fixture(scope="module", params=["constant", "distance"])
def mmff_ligand(request):
    """Atorvastatin (76 atoms) under MMFF94, both dielectric models, and its torsions."""
    chem = pytest.importorskip("rdkit.Chem")
    rdmol = chem.MolFromMolFile(str(DATA / "ligands" / "atorvastatin.sdf"), removeHs=False)
    traj, molecule = tk.from_rdkit(rdmol)
    ff = tk.ForceField.mmff94(rdmol, dielectric=request.param)
    torsions = molecule.rotatable_torsions(move="smaller")
    return ff.kernel_params(), traj.xyz[0].astype(np.float64), torsions


def test_buffered_cache_scores_moves_as_the_total_energy(mmff_ligand):
    # Under MMFF's buffered 14-7 the cache and the crossing terms together give
    # the change of the total energy; accepting leaves exactly a fresh cache.
    from torsionkit.kernels.energy import total as ktotal

    params, frame, torsions = mmff_ligand
    p = params
    matrix, cols, kept = cache_of(params, frame)
    assert cols.shape[0] == 8 + 3 * p.vdw_rstar.shape[0]  # the last row: a step's scratch
    # Exactly the pairs that are neither the atom itself nor an exception are ordinary.
    want_kept = np.ones(kept.shape, dtype=np.uint8)
    want_kept[:, frame.shape[0] :] = 0
    np.fill_diagonal(want_kept, 0)
    want_kept[p.exc_pairs[:, 0], p.exc_pairs[:, 1]] = 0
    want_kept[p.exc_pairs[:, 1], p.exc_pairs[:, 0]] = 0
    np.testing.assert_array_equal(kept, want_kept)
    n = frame.shape[0]
    np.testing.assert_array_equal(matrix[:, :n], matrix[:, :n].T)  # symmetric, bit for bit
    tor_ids, tor_off, exc_ids, exc_off = kcrossing.crossing_terms(
        params, torsions.quartets, torsions.moving, torsions.offsets
    )
    rng = np.random.default_rng(3)
    n_atoms = frame.shape[0]
    mask = np.zeros(n_atoms, dtype=np.uint8)
    slot = np.zeros(n_atoms)
    for _ in range(12):
        t = int(rng.integers(len(torsions)))
        moving, new = turned(frame, torsions, t, rng.uniform(-np.pi, np.pi))
        mask[moving] = 1
        slot[moving] = np.arange(moving.size)
        after = np.empty((moving.size, cols.shape[1]))
        same = kcache.delta_pairs_cached(
            *form_of(params), frame, moving, frame[moving], matrix, cols, kept, after
        )
        assert same == 0.0
        pairs = kcache.delta_pairs_cached(
            *form_of(params), frame, moving, new, matrix, cols, kept, after
        )
        listed = kcrossing.delta_crossing_exceptions(
            p.pair_form, True, p.elec_buffer, p.elec_power, p.exc_pairs, p.exc_qq, p.exc_sigma,
            p.exc_eps, exc_ids[exc_off[t] : exc_off[t + 1]], frame, mask, new, slot,
        ) + kcrossing.delta_crossing_torsions(
            p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, tor_ids[tor_off[t] : tor_off[t + 1]],
            frame, mask, new, slot,
        )  # fmt: skip
        moved = frame.copy()
        moved[moving] = new
        want = ktotal.total_energy(params, moved) - ktotal.total_energy(params, frame)
        scale = np.abs(ktotal.energy_components(params, frame)).sum()
        assert abs(pairs + listed - want) <= 1e-12 * scale
        kcache.accept_pairs(moving, new, matrix, cols, after)
        mask[moving] = 0
        frame = moved
        fresh_matrix, fresh_cols, _ = cache_of(params, frame)
        np.testing.assert_array_equal(matrix, fresh_matrix)
        np.testing.assert_array_equal(cols, fresh_cols)
    # Any motion: refresh_rows brings the rows to a fresh cache's too.
    atoms = np.array([0, 5, 40], dtype=np.int64)
    frame = frame.copy()
    frame[atoms] += 0.05
    kcache.refresh_rows(*form_of(params), frame, atoms, matrix, cols, kept)
    np.testing.assert_array_equal(matrix, cache_of(params, frame)[0])
