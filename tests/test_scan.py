"""Dihedral scans: grids, rigid and relaxed scans, ScanResult outputs and bad input."""

from __future__ import annotations

import csv
import itertools
import json
import sys

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numba import njit

import torsionkit as tk
from torsionkit.kernels import descent as kdescent
from torsionkit.kernels import dihedral as kdihedral
from torsionkit.kernels import gradient as kgrad
from torsionkit.kernels import relax as krelax
from torsionkit.kernels import rigidscan as krigid
from torsionkit.kernels.energy import paircache as kpaircache
from torsionkit.kernels.transfer import TRANSFER_DAMPING
from torsionkit.scan.grid import grid_axis, grid_neighbors, grid_points, scan_grid
from torsionkit.scan.relaxed import TRANSFER_STEP

from conftest import DATA, load_quietly  # isort: skip
from reference import carried, dihedral, rotate, scan_axis, set_torsion, splitmix64

DIVISORS = [d for d in range(1, 361) if 360 % d == 0] + [7.5, 2.5, 22.5]


def wrapped_difference(a, b):
    return (np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0


def reference_conformers(start, torsion_sets, angles):
    """Each grid point set by the numpy reference, in float64: (G, N, 3)."""
    out = []
    for row in np.deg2rad(angles):
        frame = np.asarray(start, dtype=np.float64)
        for ts, value in zip(torsion_sets, row, strict=True):
            frame = set_torsion(frame, ts.quartets[0], ts.moving_atoms(0), value)
        out.append(frame)
    return np.array(out)


def assert_energies_of_stored_frames(energies, ff, traj):
    """Scan energies (of float64 conformers) against the same frames stored in float32.

    Rounding to float32 moves atoms by up to ~1e-7 nm, which changes an LJ
    energy by ~1e-5 of itself (more on the steep wall of a clash).
    """
    np.testing.assert_allclose(ff.energy(traj), energies, rtol=1e-4, atol=1e-2)


@pytest.fixture(scope="module")
def dipeptide():
    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    phi = mol.named_torsions("phi")
    psi = mol.named_torsions("psi")
    return traj, mol, phi, psi


@pytest.fixture(scope="module")
def steric(dipeptide):
    return tk.ForceField.steric(dipeptide[1])


@pytest.fixture(scope="module")
def amber(dipeptide):
    pytest.importorskip("openmm")
    return tk.ForceField.from_openmm_xml(dipeptide[0].topology, "amber14-all.xml")


# ------------------------------------------------------------------------------------- grids


@given(st.sampled_from(DIVISORS))
def test_full_axis_matches_reference(spacing):
    axis = grid_axis(spacing)
    np.testing.assert_allclose(axis, scan_axis(spacing), atol=1e-9)
    assert axis[-1] == 180.0 and np.all(axis > -180.0)


@given(
    st.sampled_from(DIVISORS),
    st.floats(-180.0, 180.0),
    st.floats(0.0, 359.0),
)
def test_windowed_axis_matches_reference(spacing, lo, width):
    hi = lo + width
    expected = scan_axis(spacing, lo, hi)
    if not expected:
        with pytest.raises(ValueError, match="holds no grid point"):
            grid_axis(spacing, (lo, hi))
        return
    axis = grid_axis(spacing, (lo, hi))
    np.testing.assert_allclose(axis, expected, atol=1e-9)
    assert np.all((axis > -180.0) & (axis <= 180.0))
    # Neighbouring entries are one spacing apart on the circle (the window walks through 180).
    steps = np.mod(np.diff(axis), 360.0)
    np.testing.assert_allclose(steps, spacing, atol=1e-9)


def test_wrapping_range_walks_through_180():
    np.testing.assert_array_equal(grid_axis(30, (150, 210)), [150.0, 180.0, -150.0])
    np.testing.assert_array_equal(grid_axis(90, (-180, 0)), [-90.0, 0.0])


def test_grid_points_are_c_order_and_neighbours_wrap():
    axes = scan_grid(2, spacing=[90, 120])
    points = grid_points(axes)
    assert points.shape == (12, 2)
    np.testing.assert_array_equal(points[:3], [[-90, -60], [-90, 60], [-90, 180]])
    neighbors = grid_neighbors(axes)
    # Point 0 = (-90, -60): along axis 0 it wraps to (180, -60) = index 9.
    assert set(neighbors[0][neighbors[0] >= 0]) == {9, 3, 2, 1}
    window = scan_grid(1, 30, (150, 210))
    np.testing.assert_array_equal(grid_neighbors(window), [[1, -1], [0, 2], [1, -1]])


@given(st.lists(st.lists(st.floats(-180.0, 180.0), min_size=1, max_size=5), min_size=1, max_size=4))
def test_grid_points_match_itertools_product(axes):
    expected = np.array(list(itertools.product(*axes)), dtype=np.float64).reshape(-1, len(axes))
    got = grid_points([np.asarray(a) for a in axes])
    np.testing.assert_array_equal(got, expected)
    assert got.dtype == np.float64 and got.flags.c_contiguous


def test_ranges_per_torsion_may_leave_one_axis_full():
    axes = scan_grid(2, 90, [(0, 180), None])
    np.testing.assert_array_equal(axes[0], [0.0, 90.0, 180.0])
    np.testing.assert_array_equal(axes[1], grid_axis(90))
    np.testing.assert_array_equal(scan_grid(2, 90, np.array([[0, 90], [-90, 0]]))[1], [-90, 0])
    for bad in ({"ranges": 5}, {"ranges": "0 90"}, {"grids": 5}):
        with pytest.raises(TypeError, match=f"{next(iter(bad))} must be a sequence"):
            scan_grid(2, 90, **bad)


def test_explicit_grids_are_wrapped_and_checked():
    axes = scan_grid(2, grids=[[0, 90, 270], [-60.0]])
    np.testing.assert_array_equal(axes[0], [0.0, 90.0, -90.0])
    with pytest.raises(ValueError, match=r"grids\[0\] repeats an angle"):
        scan_grid(1, grids=[[10, 370]])
    with pytest.raises(ValueError, match="either grids or ranges"):
        scan_grid(1, grids=[[0]], ranges=(0, 10))


def test_bad_spacing_and_empty_ranges_are_named():
    with pytest.raises(ValueError, match=r"spacing must divide 360.*got 7\.0"):
        scan_grid(1, 7)
    with pytest.raises(ValueError, match=r"spacing\[1\] must divide 360"):
        scan_grid(2, [15, 25])
    with pytest.raises(ValueError, match="positive"):
        scan_grid(1, -15)
    with pytest.raises(ValueError, match=r"\(10, 5\) is empty"):
        scan_grid(1, 15, (10, 5))
    with pytest.raises(ValueError, match="holds no grid point of spacing 15"):
        scan_grid(1, 15, (1, 14))
    with pytest.raises(ValueError, match="spans 360"):
        scan_grid(1, 15, (0, 360))
    with pytest.raises(TypeError, match="pair"):
        scan_grid(1, 15, [(0, 1, 2)])


# ------------------------------------------------------------------------------- rigid scans


def test_rigid_scan_sets_the_grid_and_reports_forcefield_energies(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    res = tk.scan(traj, [phi, psi], spacing=30, forcefield=steric, molecule=mol)
    assert res.trajectory.n_frames == 144 == res.n_points
    assert res.shape == (12, 12) and not res.relaxed
    measured = tk.compute_dihedrals(res.trajectory, res.quartets)
    assert np.abs(wrapped_difference(measured, res.angles)).max() < 1e-3
    exact = steric.energy(reference_conformers(traj.xyz[0], [phi, psi], res.angles))
    np.testing.assert_allclose(res.energies, exact, rtol=1e-9, atol=1e-9)
    assert_energies_of_stored_frames(res.energies, steric, res.trajectory)
    np.testing.assert_allclose(res.relative_energies, res.energies - res.energies.min())
    assert res.relative_energies.min() == 0.0
    np.testing.assert_array_equal(res.angles, grid_points(res.axes))


def test_rigid_frames_match_the_numpy_reference(dipeptide, steric):
    traj, _, phi, psi = dipeptide
    res = tk.scan(traj, [phi, psi], grids=[[-60.0, 175.0], [45.0]], forcefield=steric)
    start = traj.xyz[0].astype(np.float64)
    for frame, (a_phi, a_psi) in zip(res.trajectory.xyz, res.angles, strict=True):
        ref = set_torsion(start, phi.quartets[0], phi.moving_atoms(0), np.deg2rad(a_phi))
        ref = set_torsion(ref, psi.quartets[0], psi.moving_atoms(0), np.deg2rad(a_psi))
        np.testing.assert_allclose(frame, ref, atol=2e-6)
        i, j, k, l = psi.quartets[0]  # noqa: E741
        assert abs(np.rad2deg(dihedral(ref[i], ref[j], ref[k], ref[l])) - a_psi) < 1e-9


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_serial_and_parallel_rigid_kernels_give_the_same_bits(dipeptide, steric, seed):
    traj, _, phi, psi = dipeptide
    quartets = np.vstack([phi.quartets, psi.quartets])
    moving = np.concatenate([phi.moving, psi.moving])
    offsets = np.array([0, phi.moving.size, phi.moving.size + psi.moving.size])
    signs = np.concatenate([phi.signs, psi.signs])
    values = np.random.default_rng(seed).uniform(-np.pi, np.pi, size=(7, 2))
    base = traj.xyz[0].astype(np.float64)
    params = steric.kernel_params()
    out_p = np.empty((7, traj.n_atoms, 3), dtype=np.float32)
    out_s = np.empty_like(out_p)
    e_p = krigid.rigid_frames(params, base, quartets, moving, offsets, signs, values, out_p)
    e_s = krigid.rigid_frames_serial(params, base, quartets, moving, offsets, signs, values, out_s)
    np.testing.assert_array_equal(out_p, out_s)
    np.testing.assert_array_equal(e_p, e_s)
    exact = reference_conformers(base, [phi, psi], np.rad2deg(values))
    np.testing.assert_allclose(out_s, exact, atol=2e-6)
    np.testing.assert_allclose(e_s, steric.energy(exact), rtol=1e-9, atol=1e-9)


def test_rigid_scan_accepts_quartets_ranges_and_leaves_input_alone(dipeptide, steric):
    traj, _, phi, _ = dipeptide
    before = traj.xyz.copy()
    res = tk.scan(traj, phi.quartets[0].tolist(), spacing=30, ranges=(150, 210), forcefield=steric)
    np.testing.assert_array_equal(res.axes[0], [150.0, 180.0, -150.0])
    measured = tk.compute_dihedrals(res.trajectory, res.quartets)[:, 0]
    assert np.abs(wrapped_difference(measured, res.angles[:, 0])).max() < 1e-3
    np.testing.assert_array_equal(traj.xyz, before)


# ----------------------------------------------------------------------------- relaxed scans


def test_splitmix64_matches_reference():
    state = np.array([12345], dtype=np.uint64)
    got = [int(krelax.splitmix64(state)) for _ in range(5)]
    assert got == splitmix64(12345, 5)
    u = krelax.uniform(np.array([7], dtype=np.uint64))
    assert u == (splitmix64(7, 1)[0] >> 11) / 2.0**53


def test_relaxed_scan_is_no_higher_and_holds_the_grid(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    rigid = tk.scan(traj, [phi, psi], spacing=60, forcefield=steric, molecule=mol)
    relaxed = tk.scan(
        traj, [phi, psi], spacing=60, forcefield=steric, molecule=mol, relax=True, seed=3
    )
    assert relaxed.relaxed and relaxed.info["relaxed_torsions"]
    assert np.all(relaxed.energies <= rigid.energies)
    assert np.any(relaxed.energies < rigid.energies - 0.1)  # the methyls found better places
    measured = tk.compute_dihedrals(relaxed.trajectory, relaxed.quartets)
    assert np.abs(wrapped_difference(measured, relaxed.angles)).max() < 1e-3
    assert_energies_of_stored_frames(relaxed.energies, steric, relaxed.trajectory)
    assert relaxed.info["converged"]


def test_a_relaxed_scan_with_nothing_to_relax_is_the_rigid_scan(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    rigid = tk.scan(traj, [phi, psi], spacing=60, forcefield=steric, molecule=mol)
    # the only torsions offered are the scanned ones, which are held
    none = tk.scan(traj, [phi, psi], spacing=60, forcefield=steric, molecule=mol, relax=True,
                   relax_torsions=np.vstack([phi.quartets, psi.quartets]), seed=3)  # fmt: skip
    assert none.relaxed and none.info["relaxed_torsions"] == []
    assert np.array_equal(none.energies, rigid.energies)
    assert np.array_equal(none.trajectory.xyz, rigid.trajectory.xyz)


def test_relaxed_scan_is_reproducible_bit_for_bit(dipeptide, steric):
    traj, mol, phi, _ = dipeptide
    runs = [
        tk.scan(traj, phi, spacing=90, forcefield=steric, relax=True, seed=11, molecule=mol)
        for _ in range(2)
    ]
    np.testing.assert_array_equal(runs[0].trajectory.xyz, runs[1].trajectory.xyz)
    np.testing.assert_array_equal(runs[0].energies, runs[1].energies)
    rng_run = tk.scan(
        traj, phi, spacing=90, forcefield=steric, relax=True, seed=np.random.default_rng(11)
    )
    np.testing.assert_array_equal(rng_run.energies, runs[0].energies)


@settings(max_examples=10)
@given(st.integers(0, 2**32))
def test_relax_kernel_never_raises_the_energy(dipeptide, steric, seed):
    traj, mol, phi, psi = dipeptide
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    keep = [t for t, q in enumerate(others.quartets) if {q[1], q[2]} not in ({6, 8}, {8, 14})]
    others = others[keep]
    frame = traj.xyz[0].astype(np.float64)
    params = steric.kernel_params()
    start = steric.energy(frame)[0]
    state = np.array([seed], dtype=np.uint64)
    q, m, o = others.quartets, others.moving, others.offsets
    searched = krelax.relax_frame(
        params, frame, q, m, o, krelax.NO_TRIAL_TERMS, 5, 5.0, 0.1, 1.0, 0.1, 0.2, 0.01, state
    )
    assert searched <= start + 1e-9
    np.testing.assert_allclose(searched, steric.energy(frame)[0], rtol=1e-9, atol=1e-6)
    energy = kdescent.descend(params, frame, q, m, o, 50)
    assert energy <= searched + 1e-9
    np.testing.assert_allclose(energy, steric.energy(frame)[0], rtol=1e-9, atol=1e-9)
    # Turning other bonds never changes phi and psi.
    held = np.vstack([phi.quartets, psi.quartets])
    np.testing.assert_allclose(
        tk.compute_dihedrals(frame, held), tk.compute_dihedrals(traj, held), atol=1e-6
    )


def test_cached_trials_give_the_uncached_relaxation():
    """The pair-cache trials (charged LJ, >= 64 atoms) follow delta_energy_into's, step by step."""
    pytest.importorskip("openmm")
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    params = ff.kernel_params()
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    q, m, o = others.quartets, others.moving, others.offsets
    terms = krelax.trial_terms(params, q, m, o, traj.n_atoms)
    assert terms[1].shape[0] == len(others) + 1  # the cached path is taken
    assert krelax.trial_terms(ff.kernel_params(), q, m, o, 63) is krelax.NO_TRIAL_TERMS
    results = []
    for which in (terms, krelax.NO_TRIAL_TERMS):
        frame = traj.xyz[0].astype(np.float64)
        state = np.array([7], dtype=np.uint64)
        energy = krelax.relax_frame(
            params, frame, q, m, o, which, 10, 5.0, 0.1, 1.0, 0.1, 0.2, 0.01, state
        )
        results.append((energy, frame))
    (cached, frame), (plain, reference) = results
    assert cached < ff.energy(traj)[0] - 10.0
    np.testing.assert_allclose(cached, plain, rtol=0, atol=1e-7)
    np.testing.assert_allclose(frame, reference, rtol=0, atol=1e-9)
    np.testing.assert_allclose(cached, ff.energy(frame)[0], rtol=0, atol=1e-6)


def test_relax_plan_compiles_one_pair_form_and_one_path(dipeptide, steric, amber):
    """The relaxations' kernels are compiled for the pair form and the paths a job takes."""
    traj, mol, _, _ = dipeptide
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    q, m, o = others.quartets, others.moving, others.offsets
    n = traj.n_atoms
    # LJ, scalar loop (22 atoms) or vectorised rows: one marker; analytic gradients;
    # torsion code only for a force field with torsion terms (amber14, not steric).
    for ff, torsions in ((steric, None), (amber, True)):
        form, analytic, differences = krelax.relax_plan(ff.kernel_params(), n)
        assert type(form).__name__ == "LJAll" and form.cmap is None
        assert form.torsions is torsions
        assert (analytic, differences) == (True, None)
    peptide = load_quietly(DATA / "peptide.pdb")
    params = tk.ForceField.steric(tk.Molecule.from_trajectory(peptide)).kernel_params()
    assert type(krelax.relax_plan(params, peptide.n_atoms)[0]).__name__ == "LJAll"
    # A cutoff: the cell list's form, gradients by differences.
    cut = tk.ForceField.steric(mol, cutoff=0.9).kernel_params()
    form, analytic, differences = krelax.relax_plan(cut, n)
    assert type(form).__name__ == "LJCutoff" and (analytic, differences) == (None, True)
    # The one-torsion trial: cached where trial_terms lists crossing terms, else plain.
    plain = krelax.trial_terms(steric.kernel_params(), q, m, o, n)
    assert krelax.trial_flags(form, plain, len(others)) == (None, True, None)
    cached = krelax.trial_terms(amber.kernel_params(), q, m, o, kpaircache.MIN_CACHED_ATOMS)
    lj = krelax.relax_plan(amber.kernel_params(), kpaircache.MIN_CACHED_ATOMS)[0]
    assert krelax.trial_flags(lj, cached, len(others)) == (True, None, None)


def test_relaxed_phi_psi_minimum_is_c7eq(dipeptide, amber):
    traj, mol, phi, psi = dipeptide
    # The C7eq basin is narrow: a 30-degree grid steps over it (and lands in C5), 15 does not.
    res = tk.scan(traj, [phi, psi], spacing=15, forcefield=amber, molecule=mol, relax=True)
    low_phi, low_psi = res.angles[res.minimum]
    # C7eq: phi about -80, psi about +70 degrees (bond angles here stay as in the input).
    assert -110.0 <= low_phi <= -60.0, res
    assert 30.0 <= low_psi <= 100.0, res
    # ... and it is C7eq because the seven-membered ring closes: O(ACE1) ... H-N(NME3).
    o_ace, h_nme = 5, 17
    assert [str(traj.topology.atom(a)) for a in (o_ace, h_nme)] == ["ACE1-O", "NME3-H"]
    hbond = md.compute_distances(res.trajectory[res.minimum], [[o_ace, h_nme]])[0, 0]
    assert hbond < 0.23
    rigid = tk.scan(traj, [phi, psi], spacing=15, forcefield=amber, molecule=mol)
    assert np.all(res.energies <= rigid.energies)
    measured = tk.compute_dihedrals(res.trajectory, res.quartets)
    assert np.abs(wrapped_difference(measured, res.angles)).max() < 1e-3


@pytest.fixture(scope="module")
def ibuprofen():
    traj = md.load(DATA / "ligands" / "ibuprofen.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    return traj, mol, mol.rotatable_torsions(exclude_hydrogen_rotors=True)


@pytest.mark.parametrize(("n_torsions", "spacing"), [(1, 30), (3, 180)])
def test_relaxed_ligand_scans_in_1d_and_3d(ibuprofen, n_torsions, spacing):
    traj, mol, rotors = ibuprofen
    ff = tk.ForceField.steric(mol)
    scanned = rotors[:n_torsions]
    rigid = tk.scan(traj, scanned, spacing=spacing, forcefield=ff, molecule=mol)
    res = tk.scan(traj, scanned, spacing=spacing, forcefield=ff, molecule=mol, relax=True)
    assert res.shape == (360 // spacing,) * n_torsions
    np.testing.assert_array_equal(res.angles, rigid.angles)
    measured = tk.compute_dihedrals(res.trajectory, res.quartets)
    assert np.abs(wrapped_difference(measured, res.angles)).max() < 1e-3
    assert np.all(res.energies <= rigid.energies)
    assert np.any(res.energies < rigid.energies - 1.0)
    assert_energies_of_stored_frames(res.energies, ff, res.trajectory)
    # The relaxed torsions are the other rotors, including the hydrogen ones, not the scanned.
    assert set(res.info["relaxed_torsions"]).isdisjoint(res.labels)
    assert len(res.info["relaxed_torsions"]) > len(rotors) - n_torsions


def test_energy_upper_limit_restricts_propagation(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    free = tk.scan(traj, [phi, psi], spacing=90, forcefield=steric, relax=True, molecule=mol)
    tight = tk.scan(
        traj, [phi, psi], spacing=90, forcefield=steric, relax=True, molecule=mol,
        energy_upper_limit=1e-6,
    )  # fmt: skip
    assert tight.info["n_relaxations"] < free.info["n_relaxations"]
    # A limit that excludes no point changes nothing, bit for bit.
    loose = tk.scan(
        traj, [phi, psi], spacing=90, forcefield=steric, relax=True, molecule=mol,
        energy_upper_limit=1e12,
    )  # fmt: skip
    np.testing.assert_array_equal(loose.trajectory.xyz, free.trajectory.xyz)
    assert loose.info["n_relaxations"] == free.info["n_relaxations"]
    with pytest.raises(ValueError, match="relaxed scans only"):
        tk.scan(traj, phi, forcefield=steric, energy_upper_limit=10.0)


# ------------------------------------------------------------------------------------ output


@pytest.fixture(scope="module")
def small_result(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    return tk.scan(traj, [phi, psi], spacing=[90, 120], forcefield=steric, molecule=mol)


def test_csv_and_json_hold_every_grid_point(small_result, tmp_path):
    small_result.to_csv(tmp_path / "scan.csv")
    with open(tmp_path / "scan.csv") as handle:
        rows = list(csv.reader(handle))
    assert rows[0] == [
        "phi:ALA2 (deg)", "psi:ALA2 (deg)", "energy (kJ/mol)", "relative energy (kJ/mol)"
    ]  # fmt: skip
    table = np.array(rows[1:], dtype=float)
    np.testing.assert_allclose(table[:, :2], small_result.angles)
    np.testing.assert_allclose(table[:, 2], small_result.energies, rtol=1e-7)
    np.testing.assert_allclose(table[:, 3], small_result.relative_energies, rtol=1e-6, atol=1e-6)
    small_result.to_json(tmp_path / "scan.json")
    data = json.loads((tmp_path / "scan.json").read_text())
    assert data["shape"] == [4, 3] and len(data["points"]) == 12
    assert data["torsions"][1]["atoms"] == small_result.quartets[1].tolist()
    assert data["points"][5]["energy"] == small_result.energies[5]


@pytest.mark.parametrize("suffix", [".pdb", ".dcd", ".xtc", ".gro"])
def test_save_writes_mdtraj_formats(small_result, tmp_path, suffix):
    path = tmp_path / f"scan{suffix}"
    small_result.save(path)
    back = md.load(path, top=small_result.trajectory.topology)
    assert back.n_frames == 12
    np.testing.assert_allclose(back.xyz, small_result.trajectory.xyz, atol=2e-3)
    assert [p.name for p in tmp_path.iterdir()] == [path.name]


def test_failed_save_leaves_nothing_behind(small_result, tmp_path):
    with pytest.raises(ValueError, match=r"scan\.nosuchformat.: mdtraj cannot write format.*\.dcd"):
        small_result.save(tmp_path / "scan.nosuchformat")
    for method in (small_result.save, small_result.to_csv, small_result.to_json):
        with pytest.raises(ValueError, match="is a directory"):
            method(tmp_path)
    assert list(tmp_path.iterdir()) == []


def test_csv_keeps_explicit_angles_in_full(dipeptide, steric, tmp_path):
    traj, mol, phi, _ = dipeptide
    res = tk.scan(traj, phi, grids=[[-63.123456789, 12.5]], forcefield=steric, molecule=mol)
    res.to_csv(tmp_path / "scan.csv")
    with open(tmp_path / "scan.csv") as handle:
        _, *rows = list(csv.reader(handle))
    assert [float(r[0]) for r in rows] == res.angles[:, 0].tolist()
    np.testing.assert_allclose([float(r[1]) for r in rows], res.energies, rtol=1e-9)


def test_plots_write_images(dipeptide, small_result, steric, tmp_path):
    pytest.importorskip("matplotlib")
    small_result.plot(tmp_path / "map.png")
    assert (tmp_path / "map.png").read_bytes()[:4] == b"\x89PNG"
    traj, mol, phi, _ = dipeptide
    profile = tk.scan(traj, phi, spacing=30, forcefield=steric, molecule=mol)
    figure = profile.plot(tmp_path / "profile.png")
    assert (tmp_path / "profile.png").read_bytes()[:4] == b"\x89PNG"
    line = figure.axes[0].lines[0]
    np.testing.assert_allclose(line.get_ydata(), profile.relative_energies)


def test_heat_map_is_labelled_and_survives_clashes(tmp_path):
    pytest.importorskip("matplotlib")
    # A rigid ligand scan: a quarter of the points clash at 1e5-1e8 kJ/mol.
    traj = md.load(DATA / "ligands" / "ibuprofen.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    rotors = mol.rotatable_torsions(exclude_hydrogen_rotors=True)[:2]
    res = tk.scan(traj, rotors, spacing=15, ranges=[(120, 240), (-60, 60)], molecule=mol)
    figure = res.plot(tmp_path / "map.png")
    ax, bar = figure.axes
    assert ax.get_xlabel() == f"{res.labels[0]} (deg)"
    assert ax.get_ylabel() == f"{res.labels[1]} (deg)"
    assert bar.get_ylabel() == "relative energy (kJ/mol)"
    mesh = ax.collections[0]
    rel = res.relative_energies
    assert rel.max() > 1e5
    # The colour scale shows the low half of the map, not only the clashes.
    assert mesh.norm.vmax < 20 * np.median(rel) and mesh.norm.vmax < rel.max()
    assert np.median(rel) / mesh.norm.vmax > 0.05
    # The window through 180 is drawn in one piece, left to right: 120 ... 240.
    x_edges = mesh.get_coordinates()[0, :, 0]
    assert np.all(np.diff(x_edges) > 0) and x_edges[0] < 120 < 240 < x_edges[-1]


def test_explicit_grid_in_any_order_is_drawn_increasing(dipeptide, steric, tmp_path):
    pytest.importorskip("matplotlib")
    traj, mol, phi, psi = dipeptide
    res = tk.scan(traj, phi, grids=[[90, -90, 0, 180]], forcefield=steric, molecule=mol)
    line = res.plot().axes[0].lines[0]
    order = np.argsort(res.angles[:, 0])
    np.testing.assert_array_equal(line.get_xdata(), res.angles[order, 0])
    np.testing.assert_array_equal(line.get_ydata(), res.relative_energies[order])
    res2 = tk.scan(traj, [phi, psi], grids=[[90, -90, 0], [60, -60]], forcefield=steric)
    mesh = res2.plot().axes[0].collections[0]
    expected = res2.energy_grid(relative=True)[np.ix_([1, 2, 0], [1, 0])].T
    np.testing.assert_array_equal(np.asarray(mesh.get_array()).reshape(expected.shape), expected)
    with pytest.raises(ValueError, match=r"scan\.bmpx: matplotlib has no writer"):
        res2.plot(tmp_path / "scan.bmpx")
    assert list(tmp_path.iterdir()) == []


def test_plot_without_matplotlib_says_what_to_install(small_result, monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    monkeypatch.setitem(sys.modules, "matplotlib.figure", None)
    with pytest.raises(ImportError, match=r"pip install 'torsionkit\[plot\]'"):
        small_result.plot(tmp_path / "x.png")
    assert not (tmp_path / "x.png").exists()


def test_plot_refuses_three_dimensions(dipeptide, steric):
    traj, mol, phi, psi = dipeptide
    chi = mol.rotatable_torsions(exclude_amides=True)
    methyl = [t for t, q in enumerate(chi.quartets) if {q[1], q[2]} == {8, 10}]
    res = tk.scan(traj, [phi, psi, chi[methyl]], spacing=180, forcefield=steric, molecule=mol)
    assert res.shape == (2, 2, 2)
    with pytest.raises(ValueError, match="3 torsions"):
        res.plot()


# --------------------------------------------------------------------------------- bad input


def test_ring_torsion_is_a_clear_error():
    traj = md.load(DATA / "ligands" / "ibuprofen.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ring = mol.rings[0]
    outside = next(int(a) for a in mol.neighbors(int(ring[0])) if a != ring[1])
    beyond = next(int(a) for a in mol.neighbors(int(ring[1])) if a != ring[0])
    with pytest.raises(ValueError, match="ring"):
        tk.scan(traj, [outside, int(ring[0]), int(ring[1]), beyond], spacing=30)


def test_undefined_and_non_finite_starting_torsions_are_named(dipeptide, steric):
    traj, mol, phi, _ = dipeptide
    i, j, k, _ = phi.quartets[0]
    bent = traj[0]
    bent.xyz = bent.xyz.copy()
    bent.xyz[0, i] = 2 * bent.xyz[0, j] - bent.xyz[0, k]  # i-j-k in a straight line
    with pytest.raises(ValueError, match=r"torsion 0 \(phi:ALA2\) is undefined.*collinear"):
        tk.scan(bent, phi, spacing=90, forcefield=steric, molecule=mol)
    broken = traj[0]
    broken.xyz = broken.xyz.copy()
    broken.xyz[0, 20, 1] = np.nan  # an atom no scanned torsion uses
    with pytest.raises(ValueError, match=r"frame\.xyz\[0\] must be finite.*\[20, 1\]"):
        tk.scan(broken, phi, spacing=90, forcefield=steric, molecule=mol)


def test_bad_scan_arguments_are_named(dipeptide, steric):
    traj, _, phi, psi = dipeptide
    with pytest.raises(ValueError, match="spacing must divide 360"):
        tk.scan(traj, phi, spacing=25, forcefield=steric)
    with pytest.raises(ValueError, match="is empty"):
        tk.scan(traj, phi, ranges=(30, -30), forcefield=steric)
    with pytest.raises(ValueError, match="exactly one frame"):
        tk.scan(md.join([traj, traj]), phi, forcefield=steric)
    with pytest.raises(TypeError, match=r"mdtraj\.Trajectory"):
        tk.scan(traj.xyz[0], phi, forcefield=steric)
    with pytest.raises(ValueError, match="turn the same bond"):
        tk.scan(traj, [phi, [7, 6, 8, 14]], forcefield=steric)
    with pytest.raises(ValueError, match="out of range"):
        tk.scan(traj, [0, 1, 2, 99], forcefield=steric)
    with pytest.raises(ValueError, match="allow_large_grid"):
        tk.scan(traj, [phi, psi], spacing=1, forcefield=steric)
    with pytest.raises(ValueError, match="16 points, more than max_grid_points=10"):
        tk.scan(traj, [phi, psi], spacing=90, forcefield=steric, max_grid_points=10)
    big = tk.scan(
        traj, [phi, psi], spacing=90, forcefield=steric, max_grid_points=10, allow_large_grid=True
    )
    assert big.n_points == 16
    with pytest.raises(TypeError, match="seed"):
        tk.scan(traj, phi, spacing=90, forcefield=steric, relax=True, seed="x")


# ------------------------------------------------------------------ torsion-space descent


def _relaxed_set(mol, held):
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    keep = [t for t, q in enumerate(others.quartets) if {int(q[1]), int(q[2])} not in held]
    return others[keep]


def _finite_difference_gradient(ff, frame, delta=1e-6):
    """dE/dr (N, 3) by central differences of ForceField.energy, kJ/mol/nm."""
    grad = np.empty_like(frame)
    for a in range(frame.shape[0]):
        for d in range(3):
            up, down = frame.copy(), frame.copy()
            up[a, d] += delta
            down[a, d] -= delta
            grad[a, d] = (ff.energy(up)[0] - ff.energy(down)[0]) / (2 * delta)
    return grad


@njit
def _gradient_for(form, params, frame, grad):
    return kgrad.cartesian_gradient_for(form, params, frame, grad)


@pytest.mark.parametrize(
    "which", ["steric", "amber", "mmff94", "mmff94s-distance", "peptide-steric"]
)
def test_cartesian_gradient_is_the_derivative_of_the_energy(
    dipeptide, steric, amber, mmff_ligand, which
):
    traj = dipeptide[0]
    ff = {"steric": steric, "amber": amber}.get(which)
    if which == "peptide-steric":
        # 140 atoms: the vectorised pair pass's full vectors and its remainder
        traj = load_quietly(DATA / "peptide.pdb")
        ff = tk.ForceField.steric(tk.Molecule.from_trajectory(traj))
    elif ff is None:
        rdmol, traj, _, ff = mmff_ligand
        if which == "mmff94s-distance":
            ff = tk.ForceField.mmff94(rdmol, variant="MMFF94s", dielectric="distance")
    params = ff.kernel_params()
    assert kgrad.analytic_gradient_supported(params)
    frame = traj.xyz[0].astype(np.float64)
    grad = np.empty_like(frame)
    energy = kgrad.cartesian_gradient(params, frame, grad)
    # The energy summed in the gradient's pass is the total energy, to rounding.
    np.testing.assert_allclose(energy, ff.energy(frame)[0], rtol=1e-12, atol=1e-9)
    # The descents' gradient, compiled for the pair form alone, gives the same bits.
    form = krelax.relax_plan(params, traj.n_atoms)[0]
    grad_for = np.empty_like(frame)
    assert _gradient_for(form, params, frame, grad_for) == energy
    np.testing.assert_array_equal(grad_for, grad)
    expected = _finite_difference_gradient(ff, frame)
    np.testing.assert_allclose(grad, expected, rtol=1e-5, atol=1e-3 * np.abs(expected).max())
    assert np.abs(grad).max() > 1.0  # not trivially zero


def test_torsion_gradient_matches_one_torsion_energy_changes(dipeptide, amber):
    traj, mol, _, _ = dipeptide
    others = mol.rotatable_torsions(exclude_amides=True, move="smaller")
    params = amber.kernel_params()
    frame = traj.xyz[0].astype(np.float64)
    cartesian = np.empty_like(frame)
    kgrad.cartesian_gradient(params, frame, cartesian)
    got = np.empty(len(others))
    kgrad.torsion_gradient(frame, others.quartets, others.moving, others.offsets, cartesian, got)
    h = 1e-5
    for t in range(len(others)):
        j, k = others.quartets[t, 1], others.quartets[t, 2]
        side = others.moving_atoms(t)
        energies = []
        for theta in (h, -h):
            moved = frame.copy()
            moved[side] = rotate(frame[side], frame[j], frame[k] - frame[j], theta)
            energies.append(amber.energy(moved)[0])
        expected = (energies[0] - energies[1]) / (2 * h)
        np.testing.assert_allclose(got[t], expected, rtol=1e-4, atol=1e-4)


@pytest.mark.parametrize("which", ["steric", "amber"])
def test_descent_ends_at_a_stationary_point_no_higher(dipeptide, steric, amber, which):
    traj, mol, _, _ = dipeptide
    ff = steric if which == "steric" else amber
    others = _relaxed_set(mol, held=())
    frame = traj.xyz[0].astype(np.float64)
    start = ff.energy(frame)[0]
    params = ff.kernel_params()
    energy = kdescent.descend(params, frame, others.quartets, others.moving, others.offsets, 500)
    assert energy < start
    np.testing.assert_allclose(energy, ff.energy(frame)[0], rtol=1e-12, atol=1e-9)
    cartesian = np.empty_like(frame)
    grad = np.empty(len(others))
    kgrad.cartesian_gradient(params, frame, cartesian)
    kgrad.torsion_gradient(frame, others.quartets, others.moving, others.offsets, cartesian, grad)
    assert np.abs(grad).max() < 0.05
    # Bonds and angles are untouched: every interatomic distance inside a moving side is kept.
    before = traj.xyz[0].astype(np.float64)
    for a, b in mol.bonds:
        np.testing.assert_allclose(
            np.linalg.norm(frame[a] - frame[b]), np.linalg.norm(before[a] - before[b]), atol=1e-9
        )


def _reference_minimum(ff, frame, torsions):
    """Local minimum over the torsions from `frame`, by scipy (reference set_torsion + energy)."""
    from scipy.optimize import minimize

    quartets = torsions.quartets
    start = np.array([dihedral(*frame[q]) for q in quartets])

    def build(values):
        out = frame
        for t, value in enumerate(values):
            last = torsions.signs[t] > 0
            out = set_torsion(out, quartets[t], torsions.moving_atoms(t), value, last)
        return out

    res = minimize(
        lambda v: ff.energy(build(v))[0], start, method="L-BFGS-B",
        options={"ftol": 1e-13, "gtol": 1e-8, "maxiter": 2000},
    )  # fmt: skip
    return res.fun


@pytest.mark.parametrize("which", ["steric", "amber"])
def test_relaxed_points_are_no_higher_than_rigid_or_a_reference_minimisation(
    dipeptide, steric, amber, which
):
    traj, mol, phi, _ = dipeptide
    ff = steric if which == "steric" else amber
    rigid = tk.scan(traj, phi, spacing=60, forcefield=ff, molecule=mol)
    relaxed = tk.scan(traj, phi, spacing=60, forcefield=ff, molecule=mol, relax=True)
    assert np.all(relaxed.energies <= rigid.energies)
    others = _relaxed_set(mol, held=({6, 8},))
    assert sorted(relaxed.info["relaxed_torsions"]) == sorted(others.labels)
    n = rigid.energies.size
    assert phi.signs[0] > 0  # the reference carries the l side
    sides = [(others.quartets[t], others.moving_atoms(t)) for t in range(len(others))]
    for g in range(n):
        # Starts: the point's rigid conformation and both neighbours' relaxed
        # ones carried to this point's angle (the relaxed torsions compensating).
        starts = [rigid.trajectory.xyz[g].astype(np.float64)]
        for nb in ((g - 1) % n, (g + 1) % n):
            frame = relaxed.trajectory.xyz[nb].astype(np.float64)
            target = np.deg2rad(relaxed.angles[g, 0])
            starts.append(carried(frame, sides, phi.quartets[0], phi.moving_atoms(0), target,
                                  TRANSFER_STEP, TRANSFER_DAMPING))  # fmt: skip
        references = [_reference_minimum(ff, frame, others) for frame in starts]
        # A global search from every point and its neighbours, with warm starts
        # from the neighbours: at or below the local minimum from each start.
        assert relaxed.energies[g] <= min(references) + 1e-3, (g, relaxed.energies[g], references)


@pytest.fixture(scope="module")
def atorvastatin():
    traj = md.load(DATA / "ligands" / "atorvastatin.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    return traj, mol, mol.rotatable_torsions(exclude_hydrogen_rotors=True)


def test_basin_hops_only_lower_relaxed_points(atorvastatin, monkeypatch):
    """Each point is at or below the scan without basin hopping, same seed."""
    from torsionkit.scan import relaxed

    traj, mol, rotors = atorvastatin
    ff = tk.ForceField.steric(mol)
    lowered = 0
    for seed in (0, 1):
        kwargs = dict(spacing=30, forcefield=ff, molecule=mol, relax=True, seed=seed)
        hopped = tk.scan(traj, rotors[0], **kwargs)
        with monkeypatch.context() as patch:
            patch.setattr(relaxed, "HOP_ROUNDS", 0)
            plain = tk.scan(traj, rotors[0], **kwargs)
        assert np.all(hopped.energies <= plain.energies), (seed, hopped.energies - plain.energies)
        assert hopped.info["n_relaxations"] > plain.info["n_relaxations"]
        assert hopped.info["converged"] and plain.info["converged"]
        lowered += int(np.sum(hopped.energies < plain.energies - 1e-3))
    assert lowered >= 2  # the hops find basins the first relaxations and the wavefront missed


def test_descent_from_its_own_minimum_hessian_stays_there(dipeptide, amber):
    """A warm descent (the inverse Hessian of the minimum) from that minimum does not move."""
    traj, mol, _, _ = dipeptide
    others = _relaxed_set(mol, held=())
    params = amber.kernel_params()
    frame = traj.xyz[0].astype(np.float64)
    n = len(others)
    hess = np.empty((n, n))
    q, m, o = others.quartets, others.moving, others.offsets
    energy = kdescent.descend_from(params, frame, q, m, o, 500, hess, False, 1e-2, 0, np.inf)
    assert np.all(np.isfinite(hess)) and np.allclose(hess, hess.T, atol=1e-9)
    again = frame.copy()
    assert (
        kdescent.descend_from(params, again, q, m, o, 500, hess.copy(), True, 1e-2, 0, np.inf)
        <= energy
    )
    np.testing.assert_allclose(again, frame, atol=1e-6)
    # Turned away from it, the warm descent comes back no higher than the cold one.
    turns = np.zeros(n)
    turns[0] = 2.0
    start = np.empty_like(frame)
    kdihedral.turn_torsions(frame, q, m, o, turns, start)
    warm, cold = start.copy(), start.copy()
    e_warm = kdescent.descend_from(params, warm, q, m, o, 500, hess.copy(), True, 1e-2, 0, np.inf)
    e_cold = kdescent.descend(params, cold, q, m, o, 500)
    assert e_warm <= amber.energy(start)[0] and e_cold <= amber.energy(start)[0]
    np.testing.assert_allclose(e_warm, amber.energy(warm)[0], rtol=1e-12, atol=1e-9)
    # Abandoned at step 2 (ceiling below any energy): the descent capped at 2 steps.
    capped, abandoned = start.copy(), start.copy()
    e_capped = kdescent.descend_from(params, capped, q, m, o, 2, hess.copy(), True, 1e-2, 0, np.inf)
    e_abandoned = kdescent.descend_from(
        params, abandoned, q, m, o, 500, hess.copy(), True, 1e-2, 2, -np.inf
    )
    assert e_abandoned == e_capped
    np.testing.assert_array_equal(abandoned, capped)


def test_descent_out_of_a_clash_forgets_its_curvature_and_counts(atorvastatin):
    """A descent given `clash` ends lower than its clashing start, at the tolerance.

    Without `clash` (np.inf) the descent is the former one bit for bit, counted or not;
    the counter holds one evaluation per trial point and one for the start.
    """
    traj, mol, _ = atorvastatin
    ff = tk.ForceField.steric(mol)
    params = ff.kernel_params()
    others = _relaxed_set(mol, held=())
    q, m, o = others.quartets, others.moving, others.offsets
    frame = traj.xyz[0].astype(np.float64)
    start = np.empty_like(frame)
    rng = np.random.default_rng(0)
    for _ in range(100):  # turn three torsions until atoms overlap
        turns = np.zeros(len(others))
        turns[rng.choice(len(others), 3, replace=False)] = rng.uniform(-np.pi, np.pi, 3)
        kdihedral.turn_torsions(frame, q, m, o, turns, start)
        if ff.energy(start)[0] > 1e4:
            break
    e_start = ff.energy(start)[0]
    assert e_start > 1e4
    n = len(others)
    hess = np.empty((n, n))
    plain, counted, reset = start.copy(), start.copy(), start.copy()
    e_plain = kdescent.descend_from(
        params, plain, q, m, o, 500, hess.copy(), False, 1e-2, 0, np.inf
    )
    counter = np.zeros(1, dtype=np.int64)
    e_counted = kdescent.descend_from(
        params, counted, q, m, o, 500, hess.copy(), False, 1e-2, 0, np.inf, np.inf, counter
    )
    assert e_counted == e_plain
    np.testing.assert_array_equal(counted, plain)
    assert counter[0] >= 2
    resets = np.zeros(1, dtype=np.int64)
    e_reset = kdescent.descend_from(
        params, reset, q, m, o, 500, hess.copy(), False, 1e-2, 0, np.inf, 1e3, resets
    )
    assert e_reset < e_start and np.isfinite(e_reset)
    np.testing.assert_allclose(e_reset, ff.energy(reset)[0], rtol=1e-9, atol=1e-6)
    cartesian = np.empty_like(reset)
    grad = np.empty(n)
    kgrad.cartesian_gradient(params, reset, cartesian)
    kgrad.torsion_gradient(reset, q, m, o, cartesian, grad)
    assert np.abs(grad).max() < 1e-2
    assert resets[0] != counter[0]  # the resets changed the path


@pytest.fixture(scope="module")
def mmff_ligand():
    rdkit_chem = pytest.importorskip("rdkit.Chem")
    rdmol = rdkit_chem.MolFromMolFile(str(DATA / "ligands" / "ibuprofen.sdf"), removeHs=False)
    traj, mol = tk.from_rdkit(rdmol)
    return rdmol, traj, mol, tk.ForceField.mmff94(rdmol)


def test_relax_plan_of_mmff94_is_its_buffered_form(mmff_ligand):
    _, traj, mol, ff = mmff_ligand
    params = ff.kernel_params()
    form, analytic, differences = krelax.relax_plan(params, traj.n_atoms)
    assert type(form).__name__ == "Buffered" and (analytic, differences) == (True, None)
    # No CMAP; the cached trial (the buffered form's cache pays at any small
    # size) sums the buffered exceptions.
    assert form.cmap is None
    rotors = mol.rotatable_torsions(exclude_hydrogen_rotors=True)
    q, m, o = rotors.quartets, rotors.moving, rotors.offsets
    terms = krelax.trial_terms(params, q, m, o, traj.n_atoms)
    assert krelax.trial_flags(form, terms, len(rotors)) == (True, None, True)


@pytest.mark.parametrize("relax", [False, True])
def test_mmff94_scans_report_the_energies_of_their_frames(mmff_ligand, relax):
    from rdkit.Chem import rdForceFieldHelpers

    rdmol, traj, mol, ff = mmff_ligand
    rotors = mol.rotatable_torsions(exclude_hydrogen_rotors=True)
    res = tk.scan(traj, rotors[0], spacing=30, forcefield=ff, molecule=mol, relax=relax)
    assert res.relaxed == relax
    assert_energies_of_stored_frames(res.energies, ff, res.trajectory)
    measured = tk.compute_dihedrals(res.trajectory, res.quartets)
    assert np.abs(wrapped_difference(measured, res.angles)).max() < 1e-3
    if relax:
        rigid = tk.scan(traj, rotors[0], spacing=30, forcefield=ff, molecule=mol)
        assert np.all(res.energies <= rigid.energies)
        assert np.any(res.energies < rigid.energies - 1.0)
        return
    # Rigid turns change only torsions, vdW and electrostatics: RDKit's total MMFF energy
    # of the stored frames differs from point to point as torsionkit's does.
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(rdmol)
    field = rdForceFieldHelpers.MMFFGetMoleculeForceField(rdmol, props)
    rd = (
        np.array(
            [
                field.CalcEnergy((xyz.astype(np.float64) * 10.0).ravel().tolist())
                for xyz in res.trajectory.xyz
            ]
        )
        * 4.184
    )
    np.testing.assert_allclose(
        ff.energy(res.trajectory) - ff.energy(res.trajectory)[0], rd - rd[0], atol=2e-3
    )
