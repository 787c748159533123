"""Rigid scans scored by term groups (kernels.rigidscan) vs full energies of reference grids."""

from __future__ import annotations

import itertools

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from torsionkit.kernels import rigidscan as krigid
from torsionkit.scan import terms as _scanterms

from conftest import DATA  # isort: skip
from reference import set_torsion


def reference_grid(start, torsions, angles):
    """Every grid point set torsion by torsion with the numpy reference: (G, N, 3) float64."""
    out = []
    for row in np.deg2rad(angles):
        frame = np.asarray(start, dtype=np.float64)
        for t, value in enumerate(row):
            last = torsions.signs[t] > 0  # the l side moves; otherwise the i side
            frame = set_torsion(frame, torsions.quartets[t], torsions.moving_atoms(t), value, last)
        out.append(frame)
    return np.array(out)


@pytest.fixture(scope="module")
def ibuprofen():
    traj = md.load(DATA / "ligands" / "ibuprofen.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    return traj, mol, mol.rotatable_torsions(move="smaller")


@pytest.fixture(scope="module")
def dipeptide():
    traj = md.load(DATA / "dipeptide.pdb")
    return traj, tk.Molecule.from_trajectory(traj)


@settings(max_examples=12, deadline=None)
@given(
    picks=st.lists(st.integers(0, 20), min_size=1, max_size=3, unique=True),
    n_values=st.integers(1, 4),
    seed=st.integers(0, 2**32 - 1),
    cutoff=st.sampled_from([None, 0.45]),
)
def test_grouped_energies_equal_full_energies_of_reference_frames(
    ibuprofen, picks, n_values, seed, cutoff
):
    # Torsions of both moving sides (move="smaller"), 1-D to 3-D grids, with and
    # without a cutoff: each term group must depend on its torsions only.
    traj, mol, rotors = ibuprofen
    picks = [p % len(rotors) for p in dict.fromkeys(picks)]
    picks = list(dict.fromkeys(picks))
    torsions = rotors[picks]
    ff = tk.ForceField.steric(mol) if cutoff is None else tk.ForceField.steric(mol, cutoff=cutoff)
    rng = np.random.default_rng(seed)
    grids = [sorted(rng.uniform(-180.0, 180.0, n_values).round(3)) for _ in picks]
    res = tk.scan(traj, torsions, grids=grids, forcefield=ff, molecule=mol)
    exact = reference_grid(traj.xyz[0], torsions, res.angles)
    np.testing.assert_allclose(res.trajectory.xyz, exact, atol=2e-6)
    np.testing.assert_allclose(res.energies, ff.energy(exact), rtol=1e-9, atol=1e-9)


@pytest.mark.parametrize("xml", ["amber14-all.xml", "amber19-all.xml"])
def test_grouped_energies_with_charges_torsions_and_cmap(dipeptide, xml):
    pytest.importorskip("openmm")
    traj, mol = dipeptide
    ff = tk.ForceField.from_openmm_xml(traj.topology, xml)
    phi, psi = mol.named_torsions("phi"), mol.named_torsions("psi")
    torsions = mol.torsions(np.vstack([phi.quartets, psi.quartets]), move="last")
    res = tk.scan(traj, [phi, psi], spacing=45, forcefield=ff, molecule=mol)
    exact = reference_grid(traj.xyz[0], torsions, res.angles)
    np.testing.assert_allclose(res.energies, ff.energy(exact), rtol=1e-9, atol=1e-9)
    # The terms this force field puts on phi and psi really vary over the grid.
    varying = "cmap" if xml == "amber19-all.xml" else "torsion"
    assert np.ptp(ff.components(exact)[varying]) > 1.0


def test_groups_follow_the_rigid_bodies(dipeptide):
    _, mol = dipeptide
    phi, psi = mol.named_torsions("phi"), mol.named_torsions("psi")
    ff = tk.ForceField.steric(mol)
    quartets = np.vstack([phi.quartets, psi.quartets])
    moving = np.concatenate([phi.moving, psi.moving])
    offsets = np.array([0, phi.moving.size, moving.size])
    grouped = _scanterms.rigid_terms(ff.kernel_params(), quartets, moving, offsets, [3, 5])
    group_tors, group_tor_off, reps, unit_group, unit_first, unit_stop, proj, full_group, moved = (
        grouped.groups
    )
    # Groups: no torsion, phi only, psi only, both; the one of both is scored on the full grid.
    per_group = [list(group_tors[a:b]) for a, b in itertools.pairwise(group_tor_off)]
    assert per_group == [[], [0], [1], [0, 1]]
    assert full_group == 3
    # Sub-grids of 1, 3, 5 and 15 points, each point represented by a full grid point.
    starts = proj.min(axis=1)
    np.testing.assert_array_equal(starts, [0, 1, 4, 9])
    np.testing.assert_array_equal(reps[starts[3] :], np.arange(15))
    # proj maps each of the 15 points to the sub-grid point of its phi (or psi) value.
    np.testing.assert_array_equal(proj[1] - starts[1], np.repeat(np.arange(3), 5))
    np.testing.assert_array_equal(proj[2] - starts[2], np.tile(np.arange(5), 3))
    np.testing.assert_array_equal(proj[3] - starts[3], np.arange(15))
    # Units are runs along each group's last torsion: psi's 5 points in one run each.
    runs = [(g, b - a) for g, a, b in zip(unit_group, unit_first, unit_stop, strict=True)]
    assert runs == [(0, 1), (1, 3), (2, 5), (3, 5), (3, 5), (3, 5)]
    expected = np.zeros(moved.size, dtype=np.int64)
    expected[phi.moving] |= 1
    expected[psi.moving] |= 2
    np.testing.assert_array_equal(moved, expected)
    # A pair with an atom on the phi bond (N or CA) does not depend on phi.
    plain, plain_off = grouped.terms[0], grouped.terms[2]
    n, ca = phi.quartets[0, 1], phi.quartets[0, 2]
    phi_pairs = plain[plain_off[1] : plain_off[2]]
    assert phi_pairs.size and not np.isin(phi_pairs, [n, ca]).any()


def test_large_systems_are_scored_point_by_point_with_the_same_energies(dipeptide, monkeypatch):
    traj, mol = dipeptide
    phi, psi = mol.named_torsions("phi"), mol.named_torsions("psi")
    grouped = tk.scan(traj, [phi, psi], spacing=60, forcefield=tk.ForceField.steric(mol))
    monkeypatch.setattr(_scanterms, "MAX_GROUPED_ATOMS", traj.n_atoms - 1)
    ff = tk.ForceField.steric(mol)  # a new force field: nothing cached for it
    params = ff.kernel_params()
    assert _scanterms.rigid_terms(params, phi.quartets, phi.moving, phi.offsets, [2]) is None
    full = tk.scan(traj, [phi, psi], spacing=60, forcefield=ff)
    np.testing.assert_array_equal(full.trajectory.xyz, grouped.trajectory.xyz)
    np.testing.assert_allclose(full.energies, grouped.energies, rtol=1e-10, atol=1e-10)


@settings(max_examples=5, deadline=None)
@given(st.integers(0, 2**32 - 1))
def test_serial_and_parallel_grouped_kernels_give_the_same_bits(ibuprofen, seed):
    traj, mol, rotors = ibuprofen
    torsions = rotors[:3]
    ff = tk.ForceField.steric(mol)
    params = ff.kernel_params()
    sizes = [3, 2, 4]
    grouped = _scanterms.rigid_terms(
        params, torsions.quartets, torsions.moving, torsions.offsets, sizes
    )
    axes = [np.random.default_rng(seed + t).uniform(-np.pi, np.pi, n) for t, n in enumerate(sizes)]
    values = np.ascontiguousarray(
        np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(sizes))
    )
    base = traj.xyz[0].astype(np.float64)
    args = (params, base, torsions.quartets, torsions.moving, torsions.offsets, torsions.signs)
    outs = [np.empty((values.shape[0], traj.n_atoms, 3), dtype=np.float32) for _ in range(3)]
    e_par = krigid.rigid_grid(*args, values, grouped.groups, grouped.terms, outs[0])
    e_ser = krigid.rigid_grid_serial(*args, values, grouped.groups, grouped.terms, outs[1])
    e_full = krigid.rigid_frames_serial(*args, values, outs[2])
    np.testing.assert_array_equal(e_par, e_ser)
    np.testing.assert_array_equal(outs[0], outs[1])
    np.testing.assert_array_equal(outs[1], outs[2])
    np.testing.assert_allclose(e_ser, e_full, rtol=1e-10, atol=1e-10)


# MMFF94: buffered 14-7 + buffered Coulomb pairs, 1-4 pairs as exceptions (vdW in
# full, electrostatics x 0.75), grouped like LJ with their own folded constants.
MMFF_SETTINGS = [
    ("MMFF94", "constant", 1.0),
    ("MMFF94", "distance", 1.0),
    ("MMFF94s", "constant", 1.0),
    ("MMFF94s", "distance", 4.0),
]


def _rdkit_ligand(name):
    chem = pytest.importorskip("rdkit.Chem")
    if name.startswith("cdk2"):
        records = chem.SDMolSupplier(str(DATA / "cdk2.sdf"), removeHs=False)
        rdmol = chem.AddHs(records[int(name[4:])], addCoords=True)
    else:
        rdmol = chem.MolFromMolFile(str(DATA / "ligands" / f"{name}.sdf"), removeHs=False)
    traj, mol = tk.from_rdkit(rdmol)
    return rdmol, traj, mol


def _rdkit_energies(rdmol, frames_nm, variant, dielectric, constant):
    """RDKit's total MMFF energy (kJ/mol) of frames (F, N, 3) nm."""
    from rdkit.Chem import rdForceFieldHelpers

    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(rdmol, mmffVariant=variant)
    props.SetMMFFDielectricModel(1 if dielectric == "constant" else 2)
    props.SetMMFFDielectricConstant(constant)
    field = rdForceFieldHelpers.MMFFGetMoleculeForceField(rdmol, props)
    kcal = [field.CalcEnergy((frame * 10.0).ravel().tolist()) for frame in frames_nm]
    return np.array(kcal) * 4.184


@pytest.mark.parametrize(("variant", "dielectric", "constant"), MMFF_SETTINGS)
@pytest.mark.parametrize("name", ["cdk2_0", "cdk2_7", "imatinib", "atorvastatin"])
def test_grouped_mmff_energies_equal_full_energies_and_rdkit(name, variant, dielectric, constant):
    rdmol, traj, mol = _rdkit_ligand(name.replace("_", ""))
    ff = tk.ForceField.mmff94(
        rdmol, variant=variant, dielectric=dielectric, dielectric_constant=constant
    )
    rotors = mol.rotatable_torsions(move="smaller")
    torsions = rotors[[0, len(rotors) - 1]]  # both ends of the molecule, 2-D
    assert _scanterms.rigid_terms(
        ff.kernel_params(), torsions.quartets, torsions.moving, torsions.offsets, [7, 5]
    ) is not None  # fmt: skip
    grids = [np.arange(-180.0, 180.0, 360.0 / 7), np.arange(-150.0, 180.0, 72.0)]
    res = tk.scan(traj, torsions, grids=grids, forcefield=ff, molecule=mol)
    exact = reference_grid(traj.xyz[0], torsions, res.angles)
    np.testing.assert_allclose(res.trajectory.xyz, exact, atol=2e-6)
    np.testing.assert_allclose(res.energies, ff.energy(exact), rtol=1e-9, atol=1e-9)
    # The stored float32 frames score the same up to their rounding.
    np.testing.assert_allclose(res.energies, ff.energy(res.trajectory), rtol=1e-5, atol=1e-3)
    # Bonds, angles, stretch-bend and out-of-plane do not change under rigid turns:
    # RDKit's total energies differ from point to point as the scan's do.
    rd = _rdkit_energies(rdmol, exact, variant, dielectric, constant)
    scale = max(1.0, np.abs(rd - rd[0]).max())
    np.testing.assert_allclose(res.energies - res.energies[0], rd - rd[0], atol=1e-6 * scale)
    assert np.ptp(res.energies) > 1.0  # the grid really moves the pairs


def test_grouped_mmff_kernels_equal_point_by_point_scoring():
    rdmol, traj, mol = _rdkit_ligand("cdk23")
    ff = tk.ForceField.mmff94(rdmol, dielectric="distance")
    params = ff.kernel_params()
    torsions = mol.rotatable_torsions(move="smaller")[:3]
    sizes = [3, 2, 4]
    grouped = _scanterms.rigid_terms(
        params, torsions.quartets, torsions.moving, torsions.offsets, sizes
    )
    axes = [np.linspace(-np.pi, np.pi, n, endpoint=False) + 0.1 * t for t, n in enumerate(sizes)]
    values = np.ascontiguousarray(
        np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, len(sizes))
    )
    base = traj.xyz[0].astype(np.float64)
    args = (params, base, torsions.quartets, torsions.moving, torsions.offsets, torsions.signs)
    outs = [np.empty((values.shape[0], traj.n_atoms, 3), dtype=np.float32) for _ in range(3)]
    e_par = krigid.rigid_grid(*args, values, grouped.groups, grouped.terms, outs[0])
    e_ser = krigid.rigid_grid_serial(*args, values, grouped.groups, grouped.terms, outs[1])
    e_full = krigid.rigid_frames_serial(*args, values, outs[2])
    np.testing.assert_array_equal(e_par, e_ser)
    np.testing.assert_array_equal(outs[1], outs[2])
    np.testing.assert_allclose(e_ser, e_full, rtol=1e-10, atol=1e-10)
