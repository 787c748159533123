"""Conformer ensembles with RDKit: SDF in and out, chemistry-aware symmetry, ETKDG starts."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

Chem = pytest.importorskip("rdkit.Chem")
from rdkit.Chem import AllChem  # noqa: E402

import torsionkit as tk  # noqa: E402
from conftest import DATA  # noqa: E402
from torsionkit.cli import main  # noqa: E402
from torsionkit.conformers.symmetry import automorphisms  # noqa: E402
from torsionkit.io.molfiles import ENERGY_PROPERTY, read_molecules  # noqa: E402

LIGANDS = DATA / "ligands"


def _read(name):
    return next(read_molecules(LIGANDS / f"{name}.sdf"))


def _embedded(smiles, n=1, seed=42):
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    params = AllChem.ETKDGv3()
    params.randomSeed = seed
    AllChem.EmbedMultipleConfs(mol, n, params)
    return mol


@pytest.fixture(scope="module")
def ibuprofen():
    traj, mol = tk.from_rdkit(_read("ibuprofen"))
    return traj, mol, tk.conformers(traj[0], n=8, molecule=mol, rmsd=0.03, seed=1)


def test_to_sdf_round_trip_keeps_chemistry_energies_and_order(tmp_path, ibuprofen):
    _, _, res = ibuprofen
    path = tmp_path / "confs.sdf"
    assert res.to_sdf(path) == len(res)
    back = list(Chem.SDMolSupplier(str(path), removeHs=False))
    assert len(back) == len(res)
    source = Chem.MolToSmiles(_read("ibuprofen"))
    energies = [float(m.GetProp(ENERGY_PROPERTY)) for m in back]
    np.testing.assert_allclose(energies, res.energies, atol=1e-6)
    assert [int(m.GetProp("rank")) for m in back] == list(range(len(res)))
    for mol, frame in zip(back, res.trajectory.xyz, strict=True):
        assert Chem.MolToSmiles(mol) == source
        np.testing.assert_allclose(mol.GetConformer().GetPositions(), frame * 10.0, atol=1e-3)


def test_to_rdkit_has_one_conformer_per_frame_with_its_energy(ibuprofen):
    _, _, res = ibuprofen
    rdmol = res.to_rdkit()
    assert rdmol.GetNumConformers() == len(res)
    got = [c.GetDoubleProp("energy") for c in rdmol.GetConformers()]
    np.testing.assert_array_equal(got, res.energies)
    np.testing.assert_allclose(rdmol.GetConformer(0).GetPositions(), res.trajectory.xyz[0] * 10.0,
                               atol=1e-4)  # fmt: skip


@pytest.mark.parametrize("name", ["ibuprofen", "salbutamol", "imatinib", "atorvastatin"])
def test_automorphisms_from_rdkit_bond_orders_match_rdkit(name):
    rdmol = _read(name)
    _, mol = tk.from_rdkit(rdmol)
    heavy = Chem.RemoveHs(rdmol)
    matches = heavy.GetSubstructMatches(heavy, uniquify=False, maxMatches=100_000)
    assert len(automorphisms(mol)) == len(matches)


@pytest.mark.parametrize(
    ("smiles", "count"),
    [("CC(=O)[O-]", 2), ("CC(=O)O", 1), ("c1ccccc1[N+](=O)[O-]", 4), ("CC(C)(C)O", 6)],
)
def test_conjugated_terminal_groups_are_symmetric(smiles, count):
    # RDKit's own self-matches keep the Kekulé charges apart (1 for acetate);
    # the two oxygens of a carboxylate or nitro group are one kind here.
    _, mol = tk.from_rdkit(_embedded(smiles))
    assert len(automorphisms(mol)) == count


def test_etkdg_conformers_as_starts():
    rdmol = _embedded("CC(C)Cc1ccc(cc1)C(C)C(=O)O", n=3)
    traj, mol = tk.from_rdkit(rdmol)
    res = tk.conformers(traj[0], n=6, molecule=mol, starts=traj[1:], seed=0, n_candidates=30)
    assert res.info["n_starts"] == 3
    assert 1 <= len(res) <= 6 and np.all(np.diff(res.energies) >= 0)
    ff = tk.ForceField.steric(mol)
    np.testing.assert_allclose(ff.energy(res.trajectory), res.energies, rtol=1e-6, atol=1e-6)


def test_cli_sdf_records_in_one_sdf_out_same_seed_same_bytes(tmp_path, capsys):
    two = tmp_path / "two.sdf"
    two.write_text((LIGANDS / "ibuprofen.sdf").read_text() + (LIGANDS / "aspirin.sdf").read_text())
    a, b = tmp_path / "a.sdf", tmp_path / "b.sdf"
    base = ["conformers", str(two), "-n", "4", "--seed", "3", "--no-progress"]
    assert main([*base, "-o", str(a)]) == 0
    assert main([*base, "-o", str(b)]) == 0
    assert a.read_bytes() == b.read_bytes()
    back = list(Chem.SDMolSupplier(str(a), removeHs=False))
    smiles = {Chem.MolToSmiles(m) for m in back}
    assert smiles == {Chem.MolToSmiles(_read("ibuprofen")), Chem.MolToSmiles(_read("aspirin"))}
    assert "molecule 2:" in capsys.readouterr().out


def test_cli_bad_sdf_record_exit_2_with_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.sdf"
    bad.write_text("broken\n  nothing here\n\n  2  1  0  0\n$$$$\n")
    out = tmp_path / "out.sdf"
    assert main(["conformers", str(bad), "-o", str(out)]) == 2
    err = capsys.readouterr().err
    assert "record 1" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def _isomeric(rdmol, conf_id):
    mol = Chem.Mol(rdmol, confId=conf_id)
    Chem.AssignStereochemistryFrom3D(mol)
    return Chem.MolToSmiles(Chem.RemoveHs(mol))


def test_ring_starts_embed_etkdg_conformers_with_the_input_stereo():
    # trans-1,4-disubstituted cyclohexane: ETKDG must keep trans.
    rdmol = _embedded("N[C@H]1CC[C@H](OCc2ccccc2)CC1")
    traj, mol = tk.from_rdkit(rdmol)
    source = _isomeric(rdmol, -1)
    res = tk.conformers(traj[0], n=10, molecule=mol, seed=2)
    assert res.info["n_ring_starts"] == 2 and res.info["n_starts"] == 3
    assert (
        tk.conformers(traj[0], n=10, molecule=mol, seed=2, ring_starts=0).info["n_ring_starts"] == 0
    )
    three = tk.conformers(traj[0], n=10, molecule=mol, seed=2, ring_starts=3)
    assert three.info["n_ring_starts"] == 3
    back = three.to_rdkit()
    assert {_isomeric(back, c.GetId()) for c in back.GetConformers()} == {source}
    # The starts are the same molecule atom for atom: every bond within 0.015 nm of
    # the input's length (ETKDG's own lengths).
    from torsionkit.conformers.rings import ring_starts

    starts = ring_starts(traj[0], mol, 3, np.random.SeedSequence(1))
    assert starts.shape == (3, traj.n_atoms, 3)
    i, j = mol.bonds.T
    lengths = np.linalg.norm(starts[:, i] - starts[:, j], axis=2)
    reference = np.linalg.norm(traj.xyz[0, i] - traj.xyz[0, j], axis=1)
    assert np.max(np.abs(lengths - reference)) < 0.015
    again = tk.conformers(traj[0], n=10, molecule=mol, seed=2)
    assert again.trajectory.xyz.tobytes() == res.trajectory.xyz.tobytes()


def test_ring_starts_auto_skips_molecules_without_flexible_rings():
    traj, mol = tk.from_rdkit(_read("ibuprofen"))  # a benzene ring only
    assert tk.conformers(traj[0], n=4, molecule=mol, seed=0).info["n_ring_starts"] == 0
    cyclopropane = tk.from_rdkit(_embedded("CC1CC1c1ccccc1"))
    res = tk.conformers(cyclopropane[0][0], n=4, molecule=cyclopropane[1], seed=0)
    assert res.info["n_ring_starts"] == 0
    # A molecule without RDKit chemistry (read from PDB): auto embeds nothing.
    frame = tk.from_rdkit(_embedded("NC1CCC(O)CC1"))[0][0]
    assert tk.conformers(frame, n=4, seed=0).info["n_ring_starts"] == 0


def test_ring_starts_find_the_ring_conformations_torsions_cannot():
    # CDK2 ligand ZINC03591113: a trans-4-aminocyclohexyl and a cyclopentyl ring. From the
    # SDF's ring conformations alone the lowest MMFF energy stays far above ETKDG's.
    supplier = Chem.SDMolSupplier(str(DATA / "cdk2.sdf"), removeHs=False)
    rdmol = next(m for m in supplier if m.GetProp("_Name") == "ZINC03591113")
    traj, mol = tk.from_rdkit(rdmol)
    ff = tk.ForceField.mmff94(rdmol)

    def lowest(res):
        mol3d = res.to_rdkit()
        return min(e for _, e in AllChem.MMFFOptimizeMoleculeConfs(mol3d, maxIters=2000))

    rings = tk.conformers(traj[0], n=30, molecule=mol, forcefield=ff, seed=0)
    fixed = tk.conformers(traj[0], n=30, molecule=mol, forcefield=ff, seed=0, ring_starts=0)
    assert rings.info["n_ring_starts"] == 2
    assert lowest(rings) < lowest(fixed) - 5.0  # kcal/mol


def test_a_salt_is_searched_with_a_warning_that_names_its_fragments():
    salt = _embedded("CCC[NH3+].[Cl-]")
    traj, molecule = tk.from_rdkit(salt)
    assert molecule.n_fragments == 2
    with pytest.warns(UserWarning, match=r"is 2 fragments .*FragmentParent"):
        tk.conformers(traj, n=2, molecule=molecule, forcefield=tk.ForceField.steric(molecule))
    parent = _embedded("CCC[NH3+]")
    traj, molecule = tk.from_rdkit(parent)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        tk.conformers(traj, n=2, molecule=molecule, forcefield=tk.ForceField.steric(molecule))
