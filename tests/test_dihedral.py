"""The dihedral kernel against the arccos reference and against mdtraj."""

from __future__ import annotations

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

import torsionkit as tk
from torsionkit.kernels import dihedral as kd

from reference import dihedral, rotate

quads = arrays(np.float64, (4, 3), elements=st.floats(-10, 10))


def bond_angle_sines(p):
    """Sines of the angles i-j-k and j-k-l (nan where two atoms coincide)."""
    b = np.diff(p, axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return [
            np.linalg.norm(np.cross(b[n], b[n + 1]))
            / (np.linalg.norm(b[n]) * np.linalg.norm(b[n + 1]))
            for n in range(2)
        ]


def angular_difference(a, b):
    """Smallest difference between angles in degrees, so 180 and -179.9 are 0.1 apart."""
    return np.abs((np.asarray(a) - np.asarray(b) + 180.0) % 360.0 - 180.0)


@given(quads)
def test_matches_arccos_reference(p):
    got = tk.compute_dihedrals(p, [0, 1, 2, 3])[0, 0]
    ref = dihedral(*p)
    if np.isnan(ref) or np.isnan(got):
        # Both must call a nearly collinear quartet undefined, up to the threshold's edge.
        sines = bond_angle_sines(p)
        assert not (sines[0] >= 2e-6 and sines[1] >= 2e-6)  # nan (coincident atoms) passes
        return
    # arccos loses digits near 0 and 180 degrees, so the tolerance is the reference's.
    assert angular_difference(got, np.rad2deg(ref)) < 1e-5
    assert -180.0 < got <= 180.0


@given(quads, st.floats(-179.0, 179.0))
def test_turning_the_last_atom_adds_to_the_angle(p, delta):
    sines = bond_angle_sines(p)
    if not (sines[0] > 1e-2 and sines[1] > 1e-2):
        return  # too close to collinear for a well-conditioned comparison
    before = tk.compute_dihedrals(p, [0, 1, 2, 3])[0, 0]
    moved = p.copy()
    moved[3] = rotate(p[3], p[1], p[2] - p[1], np.deg2rad(delta))
    after = tk.compute_dihedrals(moved, [0, 1, 2, 3])[0, 0]
    assert angular_difference(after, before + delta) < 1e-6


def test_collinear_atoms_give_nan():
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0]], dtype=float)
    assert np.isnan(tk.compute_dihedrals(line, [0, 1, 2, 3])[0, 0])
    assert np.isnan(tk.compute_dihedrals(line[::-1].copy(), [0, 1, 2, 3])[0, 0])


def test_exact_trans_is_plus_180_and_known_values():
    # i along +x, j at the origin, k along +y; l turned about y.
    i, j, k = [1, 0, 0], [0, 0, 0], [0, 1, 0]
    for l_pos, expected in [
        ([1, 1, 0], 0.0),
        ([-1, 1, 0], 180.0),
        ([0, 1, 1], -90.0),
        ([0, 1, -1], 90.0),
    ]:
        got = tk.compute_dihedrals(np.array([i, j, k, l_pos], float), [0, 1, 2, 3])[0, 0]
        assert got == pytest.approx(expected, abs=1e-12)
    # mdtraj agrees on the sign convention.
    top = md.Topology()
    res = top.add_residue("UNK", top.add_chain())
    for n in range(4):
        top.add_atom(f"C{n}", md.element.carbon, res)
    traj = md.Trajectory(np.array([[i, j, k, [0, 1, 1]]], np.float32), top)
    assert np.rad2deg(md.compute_dihedrals(traj, [[0, 1, 2, 3]]))[0, 0] == pytest.approx(-90.0)


def test_minus_pi_is_folded_to_plus_180():
    assert (
        kd.dihedral_one(np.array([[1, 0, 0], [0, 0, 0], [0, 1, 0], [-1, 1, -0.0]]), 0, 1, 2, 3)
        == np.pi
    )
    frame = np.array([[1, 0, 0], [0, 0, 0], [0, 1, 0], [-1, 1, -1e-300]], float)
    assert tk.compute_dihedrals(frame, [0, 1, 2, 3])[0, 0] == 180.0


def test_float32_and_float64_agree():
    rng = np.random.default_rng(3)
    xyz = rng.normal(size=(7, 30, 3))
    quartets = rng.permuted(np.tile(np.arange(30), (12, 1)), axis=1)[:, :4]
    a = tk.compute_dihedrals(xyz, quartets)
    b = tk.compute_dihedrals(xyz.astype(np.float32), quartets)
    assert a.shape == (7, 12)
    assert np.max(angular_difference(a, b)) < 1e-3


def test_trajectory_input_and_empty_quartets():
    rng = np.random.default_rng(4)
    top = md.Topology()
    res = top.add_residue("UNK", top.add_chain())
    for n in range(6):
        top.add_atom(f"C{n}", md.element.carbon, res)
    traj = md.Trajectory(rng.normal(size=(3, 6, 3)).astype(np.float32), top)
    quartets = [[0, 1, 2, 3], [2, 3, 4, 5]]
    ours = tk.compute_dihedrals(traj, quartets)
    theirs = np.rad2deg(md.compute_dihedrals(traj, quartets))
    assert np.max(angular_difference(ours, theirs)) < 1e-3
    assert tk.compute_dihedrals(traj, np.zeros((0, 4), int)).shape == (3, 0)


def test_matches_mdtraj_on_a_real_protein_trajectory(data_dir):
    traj = md.load(data_dir / "protein.xtc", top=data_dir / "protein.pdb")
    assert traj.n_frames >= 10
    for compute in (md.compute_phi, md.compute_psi, md.compute_omega, md.compute_chi1):
        quartets, theirs = compute(traj)
        ours = tk.compute_dihedrals(traj, quartets)
        assert ours.shape == theirs.shape == (traj.n_frames, len(quartets))
        assert np.max(angular_difference(ours, np.rad2deg(theirs))) < 1e-3
        assert np.all((ours > -180.0) & (ours <= 180.0))
    # omega sits near +-180: the wrap must agree, not just the magnitude.
    _, omega = md.compute_omega(traj)
    ours = tk.compute_dihedrals(traj, md.compute_omega(traj)[0])
    assert np.any(ours > 170) and np.any(ours < -170)
    assert np.all(np.sign(ours[np.abs(ours) < 179]) == np.sign(omega[np.abs(ours) < 179]))


def test_serial_and_parallel_kernels_give_the_same_bits():
    rng = np.random.default_rng(5)
    xyz = rng.normal(size=(6, 20, 3)).astype(np.float32)
    quartets = rng.permuted(np.tile(np.arange(20), (9, 1)), axis=1)[:, :4].copy()
    np.testing.assert_array_equal(kd.dihedrals(xyz, quartets), kd.dihedrals_serial(xyz, quartets))


@pytest.fixture(scope="module")
def peptide():
    import warnings

    from conftest import DATA

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        traj = md.load(str(DATA / "peptide.pdb"))
    return traj, tk.Molecule.from_trajectory(traj)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("move", ["last", "smaller"])
@given(seed=st.integers(0, 2**32 - 1), relative=st.booleans())
def test_run_kernels_equal_the_indexed_kernel_bit_for_bit(peptide, dtype, move, seed, relative):
    traj, mol = peptide
    ts = mol.rotatable_torsions(move=move)
    rng = np.random.default_rng(seed)
    picked = ts[rng.permutation(len(ts))[: rng.integers(1, 6)]]
    start = np.stack([traj.xyz[0], traj.xyz[0] + 0.01]).astype(dtype)
    values = rng.uniform(-np.pi, np.pi, size=(2, len(picked)))
    expected = start.copy()
    for f in range(2):
        kd.torsion_moves(
            expected[f], picked.quartets, picked.moving, picked.offsets, picked.signs,
            values[f], relative,
        )  # fmt: skip
    args = (picked.quartets, picked.runs, picked.run_offsets, picked.signs, values, relative)
    serial = start.copy()
    kd.torsion_runs(serial, *args)
    np.testing.assert_array_equal(serial, expected)
    parallel = start.copy()
    kd.torsion_runs_frames(parallel, *args)
    np.testing.assert_array_equal(parallel, expected)
    one = picked[:1]
    single = start.copy()
    i, j, k, l = one.quartets[0].tolist()  # noqa: E741
    kd.turn_torsion(single, i, j, k, l, one.runs, one.signs[0], values[0, 0], relative)
    indexed = start.copy()
    for f in range(2):
        kd.torsion_moves(
            indexed[f], one.quartets, one.moving, one.offsets, one.signs, values[0, :1], relative
        )
    np.testing.assert_array_equal(single, indexed)


def test_run_kernels_leave_undefined_torsions_alone():
    # i, j, k collinear: the dihedral is undefined, so setting it changes nothing
    xyz = np.array([[[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [2, 1, 0], [3, 1, 0]]])
    runs = np.array([[3, 5]])
    before = xyz.copy()
    kd.turn_torsion(xyz, 0, 1, 2, 3, runs, 1.0, 1.0, False)
    np.testing.assert_array_equal(xyz, before)
    kd.turn_torsion(xyz, 0, 1, 2, 3, runs, 1.0, 1.0, True)  # turning needs only the axis
    assert not np.array_equal(xyz, before)
    same = np.array([[[0.0, 0, 0], [1, 0, 0], [1, 0, 0], [2, 1, 0], [3, 1, 0]]])  # j = k
    copy = same.copy()
    kd.turn_torsion(same, 0, 1, 2, 3, runs, 1.0, 1.0, True)
    np.testing.assert_array_equal(same, copy)
