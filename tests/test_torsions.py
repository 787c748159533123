"""set_dihedral / rotate_dihedral / set_dihedrals on real structures and trajectories."""

from __future__ import annotations

import warnings

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from conftest import DATA

from reference import dihedral, set_torsion


def load(name: str, **kwargs) -> md.Trajectory:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return md.load(str(DATA / name), **kwargs)


@pytest.fixture(scope="module")
def protein():
    return load("protein.pdb")


@pytest.fixture(scope="module")
def protein_mol(protein):
    return tk.Molecule.from_trajectory(protein)


@pytest.fixture(scope="module")
def trajectory():
    return load("protein.xtc", top=str(DATA / "protein.pdb"))


def bond_lengths(xyz, bonds):
    return np.linalg.norm(xyz[..., bonds[:, 0], :] - xyz[..., bonds[:, 1], :], axis=-1)


def wrap(deg):
    return (np.asarray(deg) + 180.0) % 360.0 - 180.0


def assert_angle(actual, target, tol=1e-3):
    assert np.all(np.abs(wrap(np.asarray(actual) - target)) < tol), (actual, target)


def check_move(before, after, mol, ts, t):
    """Fixed atoms bit-identical, bond lengths kept to 1e-5 nm."""
    fixed = np.setdiff1d(np.arange(mol.n_atoms), ts.moving_atoms(t))
    assert np.array_equal(after[:, fixed], before[:, fixed])
    assert np.abs(bond_lengths(after, mol.bonds) - bond_lengths(before, mol.bonds)).max() < 1e-5


def test_protein_mid_chain_phi(protein, protein_mol):
    phi = protein_mol.named_torsions("phi")
    t = len(phi) // 2
    quartet = phi.quartets[t]
    before = protein.xyz.copy()
    out = tk.set_dihedral(protein, quartet, 60.0, molecule=protein_mol)
    assert isinstance(out, md.Trajectory) and out is not protein
    assert np.array_equal(protein.xyz, before)  # input untouched
    assert_angle(tk.compute_dihedrals(out, quartet), 60.0)
    check_move(before, out.xyz, protein_mol, phi, t)
    assert phi.moving_atoms(t).size >= 1000
    assert out.topology is protein.topology or out.n_atoms == protein.n_atoms


def test_every_frame_of_a_trajectory(trajectory, protein_mol):
    psi = protein_mol.named_torsions("psi")
    t = 50
    quartet = psi.quartets[t]
    out = tk.set_dihedral(trajectory, quartet, -45.0, molecule=protein_mol)
    assert out.n_frames == 100
    assert_angle(tk.compute_dihedrals(out, quartet)[:, 0], -45.0)
    check_move(trajectory.xyz, out.xyz, protein_mol, psi, t)
    assert np.array_equal(out.time, trajectory.time)


def test_per_frame_angles(trajectory, protein_mol):
    quartet = protein_mol.named_torsions("phi").quartets[10]
    targets = np.linspace(-179.0, 179.0, trajectory.n_frames)
    out = tk.set_dihedral(trajectory, quartet, targets, molecule=protein_mol)
    assert_angle(tk.compute_dihedrals(out, quartet)[:, 0], targets)


@pytest.mark.parametrize("name", ["aspirin", "imatinib", "atorvastatin"])
def test_ligand_from_hetatm_against_reference(name):
    traj = load(f"ligands/{name}.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ts = mol.rotatable_torsions()
    rng = np.random.default_rng(3)
    for t in range(len(ts)):
        target = float(rng.uniform(-180, 180))
        out = tk.set_dihedral(traj, ts.quartets[t], target, molecule=mol)
        expected = set_torsion(traj.xyz[0], ts.quartets[t], ts.moving_atoms(t), np.deg2rad(target))
        assert np.abs(out.xyz[0] - expected).max() < 1e-5
        assert_angle(tk.compute_dihedrals(out, ts.quartets[t]), target)
        check_move(traj.xyz, out.xyz, mol, ts, t)


def test_rotate_dihedral_adds(trajectory, protein_mol):
    quartet = protein_mol.named_torsions("chi1").quartets[5]
    start = tk.compute_dihedrals(trajectory, quartet)[:, 0]
    out = tk.rotate_dihedral(trajectory, quartet, 25.0, molecule=protein_mol)
    assert_angle(tk.compute_dihedrals(out, quartet)[:, 0], start + 25.0)


def test_move_smaller_moves_the_i_side():
    traj = load("peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    psi = mol.named_torsions("psi", move="smaller")
    t = 0  # near the N-terminus: i's side is the small one
    assert psi.signs[t] == -1.0
    i, _, _, l = psi.quartets[t].tolist()  # noqa: E741
    out = tk.set_dihedral(traj, psi.quartets[t], 150.0, move="smaller", molecule=mol)
    assert_angle(tk.compute_dihedrals(out, psi.quartets[t]), 150.0)
    assert np.array_equal(out.xyz[0, l], traj.xyz[0, l])
    assert not np.array_equal(out.xyz[0, i], traj.xyz[0, i])
    check_move(traj.xyz, out.xyz, mol, psi, t)


def test_set_dihedrals_backbone(trajectory, protein_mol):
    phi = protein_mol.named_torsions("phi")[20:30]
    psi = protein_mol.named_torsions("psi")[20:30]
    ts = tk.TorsionSet.concatenate([phi, psi])
    order = np.argsort(ts.quartets[:, 1], kind="stable")  # along the chain, N to C
    ts = ts[order]
    rng = np.random.default_rng(0)
    targets = rng.uniform(-180, 180, size=(trajectory.n_frames, len(ts)))
    out = tk.set_dihedrals(trajectory[:7], ts, targets[:7], molecule=protein_mol)
    assert_angle(tk.compute_dihedrals(out, ts.quartets), targets[:7])
    flat = tk.set_dihedrals(trajectory[:3], ts.quartets, targets[0], molecule=protein_mol)
    assert_angle(tk.compute_dihedrals(flat, ts.quartets), targets[0][None])


def test_inplace(protein_mol, protein):
    traj = protein[:]
    quartet = protein_mol.named_torsions("omega").quartets[3]
    xyz = traj.xyz
    out = tk.set_dihedral(traj, quartet, 170.0, inplace=True, molecule=protein_mol)
    assert out is traj and traj.xyz is xyz
    assert_angle(tk.compute_dihedrals(traj, quartet), 170.0)


def test_array_input_with_molecule(protein, protein_mol):
    quartet = protein_mol.named_torsions("phi").quartets[3]
    frame = protein.xyz[0].astype(np.float64)
    out = tk.set_dihedral(frame, quartet, -120.0, molecule=protein_mol)
    assert out.shape == frame.shape and out.dtype == np.float64
    assert_angle(tk.compute_dihedrals(out, quartet), -120.0)
    assert (
        abs(np.rad2deg(dihedral(*(out[a] for a in quartet))) - (-120.0)) < 1e-6
    )  # float64 arithmetic all the way
    same = tk.set_dihedral(frame, quartet, 10.0, molecule=protein_mol, inplace=True)
    assert same is frame
    assert_angle(tk.compute_dihedrals(frame, quartet), 10.0)


def test_molecule_cached_per_topology():
    traj = load("dipeptide.pdb")
    first = tk.molecule_of(traj)
    assert tk.molecule_of(traj) is first
    out = tk.set_dihedral(traj, [4, 6, 8, 14], 33.0)
    assert_angle(tk.compute_dihedrals(out, [4, 6, 8, 14]), 33.0)
    assert first._torsion_cache  # the moving side was found once and kept
    traj.topology.add_bond(traj.topology.atom(0), traj.topology.atom(6))
    rebuilt = tk.molecule_of(traj)  # the topology changed: a new graph
    assert rebuilt is not first and len(rebuilt.bonds) == len(first.bonds) + 1


@settings(max_examples=40)
@given(st.integers(0, 53), st.floats(-720, 720, allow_nan=False), st.booleans())
def test_property_any_rotatable_torsion(peptide_case, t, angle, smaller):
    traj, mol = peptide_case
    move = "smaller" if smaller else "last"
    ts = mol.rotatable_torsions(move=move)
    t = t % len(ts)
    out = tk.set_dihedral(traj, ts.quartets[t], angle, move=move, molecule=mol)
    assert_angle(tk.compute_dihedrals(out, ts.quartets[t]), wrap(angle))
    check_move(traj.xyz, out.xyz, mol, ts, t)
    turned = tk.rotate_dihedral(traj, ts.quartets[t], angle, move=move, molecule=mol)
    start = tk.compute_dihedrals(traj, ts.quartets[t])
    assert_angle(tk.compute_dihedrals(turned, ts.quartets[t]), start + angle)
    check_move(traj.xyz, turned.xyz, mol, ts, t)


@pytest.fixture(scope="module")
def peptide_case():
    traj = load("peptide.pdb")
    return traj, tk.Molecule.from_trajectory(traj)


def test_moving_side_runs_rebuild_the_moving_atoms(protein_mol):
    ts = tk.TorsionSet.concatenate(
        [protein_mol.named_torsions("phi"), protein_mol.named_torsions("chi1", move="smaller")]
    )
    for t in range(len(ts)):
        rows = ts.runs[ts.run_offsets[t] : ts.run_offsets[t + 1]]
        atoms = np.concatenate([np.arange(a, b) for a, b in rows])
        assert np.array_equal(atoms, ts.moving_atoms(t))
        assert np.all(rows[1:, 0] > rows[:-1, 1])  # maximal runs
    phi = protein_mol.named_torsions("phi")
    t = len(phi) // 2
    assert phi.run_offsets[t + 1] - phi.run_offsets[t] <= 3  # a chain's side: a few runs


@pytest.mark.parametrize("relative", [False, True])
def test_prepared_torsion_equals_set_dihedral_bit_for_bit(trajectory, protein_mol, relative):
    call = tk.rotate_dihedral if relative else tk.set_dihedral
    rng = np.random.default_rng(5)
    for name, t, move in [("phi", 107, "last"), ("psi", 40, "smaller"), ("chi1", 9, "last")]:
        quartet = protein_mol.named_torsions(name).quartets[t]
        h = tk.prepare_torsion(trajectory, quartet, move=move, molecule=protein_mol)
        assert h.quartet == tuple(quartet.tolist())
        for frames in (trajectory[3], trajectory[:5]):
            for angle in (float(rng.uniform(-180, 180)), np.float32(-12.5), 7):
                expected = call(frames, quartet, angle, move=move, molecule=protein_mol)
                work = frames[:]
                got = (h.rotate if relative else h.set)(work, angle)
                assert got is work
                np.testing.assert_array_equal(work.xyz, expected.xyz)
            per_frame = rng.uniform(-180, 180, frames.n_frames)
            expected = call(frames, quartet, per_frame, move=move, molecule=protein_mol)
            work = frames[:]
            (h.rotate if relative else h.set)(work, per_frame)
            np.testing.assert_array_equal(work.xyz, expected.xyz)
            array = frames.xyz.astype(np.float64)
            (h.rotate if relative else h.set)(array, 33.0)
            expected = call(frames.xyz.astype(np.float64), quartet, 33.0, move=move,
                            molecule=protein_mol)  # fmt: skip
            np.testing.assert_array_equal(array, expected)
        one = trajectory.xyz[0].copy()
        assert (h.rotate if relative else h.set)(one, 10.0) is one  # (n_atoms, 3) works


def test_set_dihedral_equals_the_indexed_kernel_scans_use(protein, protein_mol):
    from torsionkit.kernels import dihedral as kd

    phi = protein_mol.named_torsions("phi")
    for t in (3, len(phi) // 2):
        got = tk.set_dihedral(protein, phi.quartets[t], -75.0, molecule=protein_mol)
        expected = protein.xyz[0].copy()
        one = phi[t]
        kd.torsion_moves(
            expected, one.quartets, one.moving, one.offsets, one.signs, np.deg2rad([-75.0]), False
        )
        np.testing.assert_array_equal(got.xyz[0], expected)


def test_prepared_torsion_checks_its_target(protein, protein_mol):
    q = protein_mol.named_torsions("phi").quartets[4]
    h = tk.prepare_torsion(protein, q, molecule=protein_mol)
    assert "PreparedTorsion" in repr(h) and h.torsion.labels[0] in repr(h)
    with pytest.raises(ValueError, match=r"traj must have shape \(n_frames, 3341, 3\)"):
        h.set(np.zeros((5, 3), np.float32), 1.0)
    with pytest.raises(TypeError, match="float32 or float64"):
        h.set(np.zeros((3341, 3), np.int64), 1.0)
    with pytest.raises(ValueError, match="C-contiguous and writeable"):
        h.set(np.zeros((3341, 6), np.float32)[:, ::2], 1.0)
    locked = protein.xyz.copy()
    locked.flags.writeable = False
    with pytest.raises(ValueError, match="C-contiguous and writeable"):
        h.set(locked, 1.0)
    with pytest.raises(TypeError, match="Trajectory or a coordinate array"):
        h.set("frame.pdb", 1.0)
    work = protein[:]
    with pytest.raises(ValueError, match="finite"):
        h.set(work, float("inf"))
    with pytest.raises(TypeError, match="real number"):
        h.set(work, "90")
    with pytest.raises(ValueError, match="per frame"):
        h.set(work, [1.0, 2.0])
    np.testing.assert_array_equal(work.xyz, protein.xyz)  # refused calls changed nothing
    with pytest.raises(ValueError, match="ring"):
        tk.prepare_torsion(load("ligands/caffeine.pdb"), [0, 1, 2, 3])
    with pytest.raises(TypeError, match="molecule="):
        tk.prepare_torsion(protein.xyz, q)
    with pytest.raises(ValueError, match="one torsion"):
        tk.prepare_torsion(protein, np.stack([q, q]), molecule=protein_mol)


def test_in_place_set_dihedral_refuses_arrays_it_cannot_change(protein, protein_mol):
    q = protein_mol.named_torsions("phi").quartets[4]
    locked = protein.xyz[0].copy()
    locked.flags.writeable = False
    with pytest.raises(ValueError, match="read-only"):
        tk.set_dihedral(locked, q, 1.0, molecule=protein_mol, inplace=True)
    with pytest.raises(TypeError, match="float32 or float64 to be changed in place"):
        tk.set_dihedral(protein.xyz[0].astype(np.float16), q, 1.0, molecule=protein_mol,
                        inplace=True)  # fmt: skip


# ---------------------------------------------------------------------- errors


def test_errors(protein, protein_mol):
    q = protein_mol.named_torsions("phi").quartets[0]
    with pytest.raises(ValueError, match=r"one value per frame and torsion|per frame"):
        tk.set_dihedral(protein, q, [1.0, 2.0], molecule=protein_mol)
    with pytest.raises(ValueError, match="finite"):
        tk.set_dihedral(protein, q, float("nan"), molecule=protein_mol)
    with pytest.raises(TypeError, match="real number"):
        tk.set_dihedral(protein, q, True, molecule=protein_mol)
    with pytest.raises(ValueError, match=r"shape \(4,\)"):
        tk.set_dihedral(protein, q[:3], 1.0, molecule=protein_mol)
    with pytest.raises(ValueError, match="one torsion"):
        tk.set_dihedral(protein, np.stack([q, q]), 1.0, molecule=protein_mol)
    with pytest.raises(TypeError, match="integer"):
        tk.set_dihedral(protein, [float(a) for a in q], 1.0, molecule=protein_mol)
    with pytest.raises(ValueError, match="not the same system"):
        tk.set_dihedral(load("dipeptide.pdb"), [4, 6, 8, 14], 1.0, molecule=protein_mol)
    with pytest.raises(TypeError, match="Trajectory"):
        tk.set_dihedral(protein.xyz, q, 1.0)
    with pytest.raises(TypeError, match="Molecule"):
        tk.set_dihedral(protein, q, 1.0, molecule="mol")
    with pytest.raises(ValueError, match="move"):
        tk.set_dihedral(protein, q, 1.0, move="first", molecule=protein_mol)


def test_ring_error_from_set_dihedral():
    traj = load("ligands/caffeine.pdb")
    with pytest.raises(ValueError, match=r"ring .*N1, LIG1"):
        tk.set_dihedral(traj, [0, 1, 2, 3], 10.0)
