"""Every job reads molecules (.sdf, .mol, .mol2) through RDKit and writes .sdf, with MMFF94."""

from __future__ import annotations

import numpy as np
import pytest

import torsionkit as tk
from torsionkit.cli import main

from conftest import DATA  # isort: skip

Chem = pytest.importorskip("rdkit.Chem")

IBUPROFEN = str(DATA / "ligands" / "ibuprofen.sdf")


def _records(path):
    return [m for m in Chem.SDMolSupplier(str(path), removeHs=False)]


def test_torsions_of_an_sdf_use_its_bonds(capsys):
    assert main(["torsions", IBUPROFEN]) == 0
    out = capsys.readouterr().out
    _, mol = tk.from_rdkit(Chem.MolFromMolFile(IBUPROFEN, removeHs=False))
    assert f"{len(mol.rotatable_torsions())} torsions" in out


def test_sample_writes_an_sdf_with_mmff94_energies_by_default(tmp_path, capsys):
    out = tmp_path / "samples.sdf"
    argv = ["sample", IBUPROFEN, "-o", str(out), "--steps", "2000", "--stride", "200"]
    assert main([*argv, "--seed", "4", "--no-progress"]) == 0
    records = _records(out)
    assert len(records) == 10 and all(m is not None for m in records)
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    assert Chem.MolToSmiles(records[0]) == Chem.MolToSmiles(source)
    ff = tk.ForceField.mmff94(source)
    xyz = np.array([m.GetConformer().GetPositions() for m in records]) / 10.0
    stored = np.array([float(m.GetProp("torsionkit_energy_kj_mol")) for m in records])
    # the SD file keeps 1e-4 Angstrom: energies of its coordinates agree to ~0.01 kJ/mol
    np.testing.assert_allclose(stored, ff.energy(xyz), atol=0.05)
    _, mol = tk.from_rdkit(source)
    assert np.abs(stored - tk.ForceField.steric(mol).energy(xyz)).min() > 1.0


def test_set_writes_the_turned_molecule_as_sdf(tmp_path):
    out = tmp_path / "set.sdf"
    source = Chem.MolFromMolFile(IBUPROFEN, removeHs=False)
    _, mol = tk.from_rdkit(source)
    quartet = mol.rotatable_torsions(exclude_hydrogen_rotors=True).quartets[0]
    text = " ".join(str(int(a)) for a in quartet)
    assert main(["set", IBUPROFEN, "--torsion", text, "--angle", "60", "-o", str(out)]) == 0
    (turned,) = _records(out)
    xyz = turned.GetConformer().GetPositions()[None] / 10.0
    assert tk.compute_dihedrals(xyz, [quartet])[0, 0] == pytest.approx(60.0, abs=1e-3)


def test_a_multi_record_sdf_is_refused_by_single_molecule_jobs(tmp_path, capsys):
    code = main(["sample", str(DATA / "cdk2.sdf"), "-o", str(tmp_path / "x.dcd")])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1
    assert "holds several molecules" in err
    assert not list(tmp_path.iterdir())
