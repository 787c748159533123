"""ForceField: the UFF steric default, OpenMM import and parity, argument errors."""

from __future__ import annotations

import sys

import mdtraj as md
import numpy as np
import pytest

import torsionkit as tk
from conftest import DATA
from torsionkit.forcefield.steric import UFF_NONBOND
from torsionkit.kernels import dihedral as kdihedral

openmm = pytest.importorskip("openmm")
from openmm import app, unit  # noqa: E402


def _conformers(path, n, seed):
    """n clash-free conformers of the file's first frame, each by random torsion moves.

    Each conformer turns 1-3 random rotatable torsions by uniform angles; a
    candidate is kept when its UFF steric energy is within 200 kJ/mol of the
    start, so the set spans real conformational change without overlaps.
    """
    traj = md.load(path)
    mol = tk.Molecule.from_trajectory(traj)
    ts = mol.rotatable_torsions(move="smaller")
    steric = tk.ForceField.steric(mol)
    rng = np.random.default_rng(seed)
    start = traj.xyz[0].astype(np.float64)
    e_start = steric.energy(start)[0]
    kept = [start]
    while len(kept) < n:
        frame = start.copy()
        picks = rng.choice(len(ts), int(rng.integers(1, 4)), replace=False)
        values = np.zeros(len(ts))
        values[picks] = rng.uniform(-np.pi, np.pi, picks.size)
        kdihedral.torsion_moves(frame, ts.quartets, ts.moving, ts.offsets, ts.signs, values, True)
        if steric.energy(frame)[0] < e_start + 200.0:
            kept.append(frame)
    return traj, mol, np.array(kept)


def _openmm_energies(system, xyz, platform="Reference"):
    ctx = openmm.Context(
        system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform)
    )
    out = []
    for frame in xyz:
        ctx.setPositions(frame)
        state = ctx.getState(getEnergy=True)
        out.append(state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole))
    return np.array(out)


@pytest.fixture(scope="module")
def peptide_conformers():
    return _conformers(DATA / "peptide.pdb", 24, seed=11)


@pytest.mark.parametrize(("cutoff", "tol"), [(None, 1e-3), (1.0, 1e-2)])
def test_amber14_parity_with_openmm(peptide_conformers, cutoff, tol):
    traj, _, xyz = peptide_conformers
    assert traj.n_atoms >= 100
    pdb = app.PDBFile(str(DATA / "peptide.pdb"))
    kwargs = {"nonbondedMethod": app.NoCutoff}
    if cutoff is not None:
        kwargs = {
            "nonbondedMethod": app.CutoffNonPeriodic,
            "nonbondedCutoff": cutoff * unit.nanometer,
        }
    system = app.ForceField("amber14-all.xml").createSystem(pdb.topology, **kwargs)
    ff = tk.ForceField.from_openmm(system)
    assert ff.cutoff == cutoff
    ours = ff.energy(xyz)
    theirs = _openmm_energies(system, xyz)
    # Differences between conformers: bonds and angles are constant under torsion moves.
    d_ours = ours - ours[0]
    d_theirs = theirs - theirs[0]
    assert np.ptp(d_theirs) > 1.0  # the conformers really differ
    np.testing.assert_allclose(d_ours, d_theirs, rtol=0, atol=tol)


def test_from_openmm_xml_matches_from_openmm(peptide_conformers):
    _traj, _mol, xyz = peptide_conformers
    pdb = app.PDBFile(str(DATA / "peptide.pdb"))
    system = app.ForceField("amber14-all.xml").createSystem(
        pdb.topology, nonbondedMethod=app.NoCutoff
    )
    direct = tk.ForceField.from_openmm(system).energy(xyz[:3])
    via_xml = tk.ForceField.from_openmm_xml(pdb.topology, "amber14-all.xml").energy(xyz[:3])
    np.testing.assert_allclose(via_xml, direct, rtol=1e-12)
    with pytest.raises(TypeError, match="topology must be"):
        tk.ForceField.from_openmm_xml("peptide.pdb", "amber14-all.xml")
    with pytest.raises(ValueError, match="at least one force-field file"):
        tk.ForceField.from_openmm_xml(pdb.topology)


def test_cmap_parity_with_openmm_amber19():
    """ff19SB has CMAP terms: each term's energy equals OpenMM's on perturbed structures."""
    pdb = app.PDBFile(str(DATA / "peptide.pdb"))
    system = app.ForceField("amber19-all.xml").createSystem(
        pdb.topology, nonbondedMethod=app.NoCutoff
    )
    groups = {}
    for n, force in enumerate(system.getForces()):
        force.setForceGroup(n)
        groups[type(force).__name__] = n
    assert "CMAPTorsionForce" in groups
    ff = tk.ForceField.from_openmm(system)
    assert ff.cmap_atoms.shape[0] > 0
    ctx = openmm.Context(
        system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName("Reference")
    )
    xyz0 = np.array(pdb.positions.value_in_unit(unit.nanometer))
    rng = np.random.default_rng(12)
    for _ in range(5):
        xyz = xyz0 + rng.normal(0, 0.03, xyz0.shape)
        ctx.setPositions(xyz)
        comps = ff.components(xyz)
        for name, key in (("CMAPTorsionForce", "cmap"), ("PeriodicTorsionForce", "torsion")):
            state = ctx.getState(getEnergy=True, groups={groups[name]})
            want = state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole)
            assert comps[key][0] == pytest.approx(want, abs=1e-6), name


def _tiny_system():
    system = openmm.System()
    nb = openmm.NonbondedForce()
    for _ in range(3):
        system.addParticle(1.0)
        nb.addParticle(0.1, 0.3, 0.5)
    system.addForce(nb)
    return system, nb


def test_from_openmm_refuses_what_it_cannot_reproduce():
    system, _ = _tiny_system()
    system.addForce(openmm.CustomExternalForce("x"))
    with pytest.raises(ValueError, match="CustomExternalForce"):
        tk.ForceField.from_openmm(system)
    system, nb = _tiny_system()
    nb.setNonbondedMethod(openmm.NonbondedForce.PME)
    with pytest.raises(ValueError, match="PME, a periodic method"):
        tk.ForceField.from_openmm(system)
    system, _ = _tiny_system()
    system.setVirtualSite(2, openmm.TwoParticleAverageSite(0, 1, 0.5, 0.5))
    with pytest.raises(ValueError, match="particle 2 is a virtual site"):
        tk.ForceField.from_openmm(system)
    with pytest.raises(TypeError, match=r"openmm\.System"):
        tk.ForceField.from_openmm("system.xml")


def test_from_openmm_ignores_bonds_and_angles():
    system, _ = _tiny_system()
    bonds = openmm.HarmonicBondForce()
    bonds.addBond(0, 1, 0.1, 1000.0)
    system.addForce(bonds)
    ff = tk.ForceField.from_openmm(system)
    xyz = np.array([[0.0, 0, 0], [0.35, 0, 0], [0, 0.4, 0]])
    r01, r02, r12 = 0.35, 0.4, np.hypot(0.35, 0.4)
    lj = sum(4 * 0.5 * ((0.3 / r) ** 12 - (0.3 / r) ** 6) for r in (r01, r02, r12))
    el = sum(tk.forcefield.ONE_4PI_EPS0 * 0.01 / r for r in (r01, r02, r12))
    assert ff.energy(xyz)[0] == pytest.approx(lj + el, rel=1e-12)


def test_missing_openmm_gives_install_hint(monkeypatch):
    from torsionkit.forcefield import openmm as _openmm

    monkeypatch.setitem(sys.modules, "openmm", None)
    with pytest.raises(ImportError, match=r"pip install torsionkit\[openmm\]"):
        _openmm.require_openmm()


# ------------------------------------------------------------------ steric


def test_uff_table_matches_rdkit():
    """Rappé et al.'s x_i and D_i, as RDKit's UFF implementation has them."""
    chem = pytest.importorskip("rdkit.Chem")
    from rdkit.Chem import rdForceFieldHelpers

    smiles = "CC(=O)NC(CS)C(F)(Cl)Br.CI.CP.C[Si](C)(C)C.CB(C)C.C[Se]C"
    mol = chem.AddHs(chem.MolFromSmiles(smiles))
    seen = set()
    for atom in mol.GetAtoms():
        sym = atom.GetSymbol()
        if sym in seen:
            continue
        seen.add(sym)
        x, d = rdForceFieldHelpers.GetUFFVdWParams(mol, atom.GetIdx(), atom.GetIdx())
        assert UFF_NONBOND[sym] == pytest.approx((x, d), abs=1e-9), sym
    assert seen >= {"C", "H", "N", "O", "S", "F", "Cl", "Br", "I", "P", "Si", "B", "Se"}


@pytest.mark.parametrize(
    "name", ["peptide.pdb", "protein.pdb", "nmr_ensemble.pdb", "ligands/imatinib.pdb"]
)
def test_steric_is_finite_on_real_structures(name):
    traj = md.load(DATA / name)
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.steric(mol, cutoff=1.0 if traj.n_atoms > 2000 else None)
    energies = ff.energy(traj)
    assert energies.shape == (traj.n_frames,)
    assert np.all(np.isfinite(energies))
    # Real structures have no clashes: well below a single overlap (see below).
    assert np.all(energies < 1e5)


def test_steric_pushes_overlapping_atoms_apart():
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.steric(mol)
    xyz = traj.xyz[0].astype(np.float64)
    e0 = ff.energy(xyz)[0]
    # Put the last atom 0.08 nm from the first (they are far apart in the chain).
    clash = xyz.copy()
    clash[-1] = clash[0] + np.array([0.08, 0.0, 0.0])
    assert ff.energy(clash)[0] - e0 > 1e3


def test_steric_exclusions_and_scaling():
    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    ff = tk.ForceField.steric(mol, scale14_lj=0.5)
    n_pure = int(np.sum(ff.exception_epsilon == 0.0))
    pairs14 = ff.exceptions[ff.exception_epsilon > 0.0]
    assert n_pure > 0 and pairs14.shape[0] > 0
    a, b = pairs14[0]
    assert ff.exception_epsilon[ff.exception_epsilon > 0.0][0] == pytest.approx(
        0.5 * np.sqrt(ff.epsilon[a] * ff.epsilon[b])
    )
    assert np.all(ff.charge == 0.0)
    h = next(atom.index for atom in traj.topology.atoms if atom.element.symbol == "H")
    assert ff.sigma[h] == pytest.approx(0.1 * 2.886 / 2 ** (1 / 6))
    assert ff.epsilon[h] == pytest.approx(0.044 * 4.184)


def test_steric_errors():
    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    with pytest.raises(TypeError, match=r"torsionkit\.Molecule"):
        tk.ForceField.steric(traj)
    with pytest.raises(ValueError, match=r"charges must have shape"):
        tk.ForceField.steric(mol, charges=np.zeros(3))
    with pytest.raises(ValueError, match="cutoff must be a positive"):
        tk.ForceField.steric(mol, cutoff=-1.0)


def test_constructor_and_energy_errors():
    with pytest.raises(ValueError, match=r"exceptions\[1\] = \[0, 5\].*out of range"):
        tk.ForceField(np.ones(3), np.ones(3), np.zeros(3), [[0, 1], [0, 5]])
    with pytest.raises(ValueError, match=r"pair \[0, 1\] more than once"):
        tk.ForceField(np.ones(3), np.ones(3), np.zeros(3), [[0, 1], [1, 0]])
    with pytest.raises(ValueError, match="epsilon must have shape"):
        tk.ForceField(np.ones(3), np.ones(2), np.zeros(3))
    with pytest.raises(ValueError, match="switch_distance needs a cutoff"):
        tk.ForceField(np.ones(3), np.ones(3), np.zeros(3), switch_distance=0.5)
    ff = tk.ForceField(np.ones(3), np.ones(3), np.zeros(3))
    with pytest.raises(ValueError, match="has 4 atoms, the force field 3"):
        ff.energy(np.zeros((4, 3)))
    with pytest.raises(ValueError, match="must be finite"):
        ff.energy(np.full((3, 3), np.nan))


def test_a_residue_without_template_is_named_as_the_file_numbers_it():
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mdtraj: dummy CRYST1 records
        solvated = md.load(str(DATA / "solvated.pdb"))
    water = next(r for r in solvated.topology.residues if r.name == "HOH")
    with pytest.raises(
        ValueError,
        match=rf"no template for residue HOH{water.resSeq} \(chain "
        rf".*OpenMM's residue {water.index}\): .*no water model.*strip-solvent",
    ):
        tk.ForceField.from_openmm_xml(solvated.topology, "amber14-all.xml")
