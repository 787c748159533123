"""RDKit in and out: from_rdkit / to_rdkit, and SDF, MOL and MOL2 records."""

from __future__ import annotations

import pickle
import subprocess
import sys

import mdtraj as md
import numpy as np
import pytest

Chem = pytest.importorskip("rdkit.Chem")
from rdkit.Chem import AllChem, rdMolDescriptors  # noqa: E402

import torsionkit as tk  # noqa: E402
from torsionkit.errors import (  # noqa: E402
    FileFormatError,
    InputError,
    InputFileNotFoundError,
    InputTypeError,
    MissingExtraError,
)
from torsionkit.io.molfiles import (  # noqa: E402
    ENERGY_PROPERTY,
    iter_records,
    read_molecules,
    require_rdkit,
    write_sdf,
)

# float32 nm, back in Angstrom: half a float32 ulp of a 10 nm coordinate is ~5e-7 nm
XYZ_ATOL = 1e-5  # Angstrom


def _smiles(mol):
    return Chem.MolToSmiles(mol, isomericSmiles=True)


def _embedded(smiles, n=1, seed=11):
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    AllChem.EmbedMultipleConfs(mol, n, randomSeed=seed)
    assert mol.GetNumConformers() == n
    return mol


@pytest.fixture(scope="module")
def cdk2(data_dir):
    return list(read_molecules(data_dir / "cdk2.sdf"))


# ------------------------------------------------------------------ from_rdkit / to_rdkit
def test_round_trip_keeps_smiles_coordinates_charges_aromaticity(cdk2, data_dir):
    mols = cdk2 + list(read_molecules(data_dir / "ligands" / "atorvastatin.sdf"))
    for mol in mols:
        traj, molecule = tk.from_rdkit(mol)
        back = tk.to_rdkit(traj, molecule)
        assert _smiles(back) == _smiles(mol)
        assert back.GetNumConformers() == mol.GetNumConformers() == traj.n_frames
        np.testing.assert_allclose(
            back.GetConformer().GetPositions(), mol.GetConformer().GetPositions(), atol=XYZ_ATOL
        )
        assert [a.GetFormalCharge() for a in back.GetAtoms()] == [
            a.GetFormalCharge() for a in mol.GetAtoms()
        ]
        assert [a.GetIsAromatic() for a in back.GetAtoms()] == [
            a.GetIsAromatic() for a in mol.GetAtoms()
        ]
        assert [b.GetBondType() for b in back.GetBonds()] == [
            b.GetBondType() for b in mol.GetBonds()
        ]
        assert back.GetProp("_Name") == mol.GetProp("_Name")


def test_trajectory_and_molecule_from_rdkit():
    mol = Chem.AddHs(Chem.MolFromSmiles("OC(=O)c1ccccc1C#N"))
    AllChem.EmbedMultipleConfs(mol, 3, randomSeed=5)
    traj, molecule = tk.from_rdkit(mol)
    assert isinstance(traj, md.Trajectory) and isinstance(molecule, tk.Molecule)
    assert traj.n_frames == 3 and traj.xyz.dtype == np.float32
    for f in range(3):
        np.testing.assert_allclose(
            traj.xyz[f] * 10, mol.GetConformer(f).GetPositions(), atol=XYZ_ATOL
        )
    names = [a.name for a in traj.topology.atoms]
    assert len(set(names)) == len(names)
    assert names[:4] == ["O1", "C1", "O2", "C2"] and "H1" in names
    assert [r.name for r in traj.topology.residues] == ["LIG"]
    rd_bonds = sorted(
        tuple(sorted((b.GetBeginAtomIdx(), b.GetEndAtomIdx()))) for b in mol.GetBonds()
    )
    assert molecule.bonds.tolist() == [list(b) for b in rd_bonds]
    orders = dict(
        zip(map(tuple, molecule.bonds.tolist()), molecule.chemistry.bond_orders, strict=True)
    )
    for bond in mol.GetBonds():
        key = tuple(sorted((bond.GetBeginAtomIdx(), bond.GetEndAtomIdx())))
        assert orders[key] == bond.GetBondTypeAsDouble()
    assert set(orders.values()) == {1.0, 1.5, 2.0, 3.0}


def test_formal_charges_and_aromaticity_kept():
    mol = _embedded("C[N+](C)(C)Cc1ccc(cc1)C(=O)[O-]")
    _, molecule = tk.from_rdkit(mol)
    np.testing.assert_array_equal(
        molecule.chemistry.formal_charges, [a.GetFormalCharge() for a in mol.GetAtoms()]
    )
    assert sorted(set(molecule.chemistry.formal_charges.tolist())) == [-1, 0, 1]
    np.testing.assert_array_equal(
        molecule.chemistry.aromatic, [a.GetIsAromatic() for a in mol.GetAtoms()]
    )
    assert molecule.chemistry.aromatic.sum() == 6


def test_rotatable_torsions_match_rdkit_with_rdkit_bonds(cdk2, data_dir):
    mols = cdk2 + [
        m for f in sorted((data_dir / "ligands").glob("*.sdf")) for m in read_molecules(f)
    ]
    for mol in mols:
        _, molecule = tk.from_rdkit(mol)
        assert len(molecule.rotatable_torsions()) == rdMolDescriptors.CalcNumRotatableBonds(
            mol, strict=False
        ), mol.GetProp("_Name")


def test_pdb_residue_names_are_kept(data_dir):
    mol = Chem.MolFromPDBFile(str(data_dir / "dipeptide.pdb"), removeHs=False)
    if mol is None:
        pytest.skip("RDKit cannot read the dipeptide")
    traj, _ = tk.from_rdkit(mol)
    ref = md.load(str(data_dir / "dipeptide.pdb"))
    assert [r.name for r in traj.topology.residues] == [r.name for r in ref.topology.residues]
    assert [a.name for a in traj.topology.atoms] == [a.name for a in ref.topology.atoms]


def test_molecule_pickles_without_losing_chemistry():
    mol = _embedded("CC(=O)Nc1ccc(O)cc1")
    traj, molecule = tk.from_rdkit(mol)
    again = pickle.loads(pickle.dumps(molecule))
    assert isinstance(again.chemistry.template, bytes)
    assert _smiles(tk.to_rdkit(traj, again)) == _smiles(mol)


def test_to_rdkit_of_a_moved_trajectory_has_the_new_coordinates():
    mol = _embedded("CCCCO")
    traj, molecule = tk.from_rdkit(mol)
    quartet = molecule.rotatable_torsions().quartets[1]
    turned = tk.set_dihedral(traj, quartet, 60.0)
    back = tk.to_rdkit(turned, molecule)
    from rdkit.Chem import rdMolTransforms

    angle = rdMolTransforms.GetDihedralDeg(back.GetConformer(), *map(int, quartet))
    assert angle == pytest.approx(60.0, abs=1e-3)


def test_to_rdkit_of_a_pdb_molecule_assigns_bond_orders(data_dir):
    traj = md.load(str(data_dir / "ligands" / "aspirin.pdb"))
    molecule = tk.Molecule.from_trajectory(traj)
    back = tk.to_rdkit(traj, molecule)
    assert Chem.MolToSmiles(Chem.RemoveHs(back)) == "CC(=O)Oc1ccccc1C(=O)O"


def test_from_rdkit_errors():
    with pytest.raises(InputError, match="EmbedMolecule"):
        tk.from_rdkit(Chem.AddHs(Chem.MolFromSmiles("CCO")))
    with pytest.raises(InputTypeError, match="RDKit Mol"):
        tk.from_rdkit("CCO")
    flat = Chem.MolFromSmiles("CCO")
    AllChem.Compute2DCoords(flat)
    with pytest.raises(InputError, match="2D"):
        tk.from_rdkit(flat)
    with pytest.raises(InputError, match="no atoms"):
        tk.from_rdkit(Chem.Mol())


def test_from_rdkit_refuses_atoms_at_one_position():
    # Hydrogens added after the embedding without addCoords: all at the origin.
    mol = Chem.MolFromSmiles("CCO")
    AllChem.EmbedMolecule(mol, randomSeed=1)
    with_h = Chem.AddHs(mol)
    hydrogens = [a.GetIdx() for a in with_h.GetAtoms() if a.GetAtomicNum() == 1]
    with pytest.raises(
        InputError,
        match=rf"atoms {hydrogens[0]} \(.*\) and {hydrogens[1]} "
        r"\(.*\) of conformer 0 are at the same position .*more such pairs"
        r".*addCoords=True",
    ):
        tk.from_rdkit(with_h)
    assert tk.from_rdkit(Chem.AddHs(mol, addCoords=True))[0].n_atoms == with_h.GetNumAtoms()
    # One hydrogen so added: at the origin, far from its atom (no box to blame).
    alkyne = Chem.MolFromSmiles("FC#C")
    AllChem.EmbedMolecule(alkyne, randomSeed=1)
    conf = alkyne.GetConformer()
    for i in range(alkyne.GetNumAtoms()):
        x, y, z = conf.GetAtomPosition(i)
        conf.SetAtomPosition(i, (x + 5.0, y, z))
    with pytest.raises(
        InputError,
        match=r"bond 2 \(C.*\) - 3 \(H.*\) of conformer 0 is .* nm "
        r"long.*coordinates are broken.*addCoords=True",
    ):
        tk.from_rdkit(Chem.AddHs(alkyne))


def test_from_rdkit_refuses_a_drawing_marked_3d_not_a_flat_molecule():
    drawing = Chem.AddHs(Chem.MolFromSmiles("CCCCO"))
    AllChem.Compute2DCoords(drawing)
    drawing.GetConformer().Set3D(True)  # a file header that says "3D"
    with pytest.raises(InputError, match="conformer 0 is 2D"):
        tk.from_rdkit(drawing)
    benzene = _embedded("c1ccccc1")
    conf = benzene.GetConformer()
    xyz = conf.GetPositions()
    centred = xyz - xyz.mean(axis=0)
    flat = centred @ np.linalg.svd(centred)[2].T  # the ring's plane as the xy plane
    assert np.abs(flat[:, 2]).max() < 0.05  # Angstrom: benzene is planar
    for i, (x, y, _) in enumerate(flat):
        conf.SetAtomPosition(i, (float(x), float(y), 0.0))
    traj, _ = tk.from_rdkit(benzene)
    assert traj.n_atoms == 12 and np.all(traj.xyz[0, :, 2] == 0.0)


def test_to_rdkit_errors():
    traj, molecule = tk.from_rdkit(_embedded("CCO"))
    other, _ = tk.from_rdkit(_embedded("CCCO"))
    with pytest.raises(InputError, match="atoms"):
        tk.to_rdkit(other, molecule)
    with pytest.raises(InputTypeError):
        tk.to_rdkit(traj.xyz, molecule)
    with pytest.raises(InputTypeError):
        tk.to_rdkit(traj, "CCO")


# ------------------------------------------------------------------------- reading
def test_read_multi_record_sdf(cdk2, data_dir):
    assert len(cdk2) == 47
    titles = [line.strip() for line in _record_first_lines(data_dir / "cdk2.sdf")]
    assert [m.GetProp("_Name") for m in cdk2] == titles
    assert all(m.GetNumAtoms() == m.GetNumHeavyAtoms() + _n_h(m) for m in cdk2)
    assert all(_n_h(m) > 0 for m in cdk2)  # hydrogens kept


def _n_h(mol):
    return sum(a.GetAtomicNum() == 1 for a in mol.GetAtoms())


def _record_first_lines(path):
    lines = path.read_text().splitlines()
    starts = [0] + [n + 1 for n, line in enumerate(lines) if line.strip() == "$$$$"]
    return [lines[s] for s in starts if s < len(lines)]


def _broken_sdf(tmp_path, cdk2):
    good1 = Chem.MolToMolBlock(cdk2[0])
    # a pentavalent carbon: readable, but not sane
    bad = Chem.RWMol(Chem.MolFromSmiles("CC"))
    for _ in range(4):
        h = bad.AddAtom(Chem.Atom(9))
        bad.AddBond(0, h, Chem.BondType.SINGLE)
    bad.SetProp("_Name", "pentavalent carbon")
    bad_block = Chem.MolToMolBlock(bad, kekulize=False)
    garbage = "garbled record\n  nothing here\n\n  x  y  0  0  0  0  0  0  0  0999 V2000\nM  END\n"
    good2 = Chem.MolToMolBlock(cdk2[1])
    path = tmp_path / "batch.sdf"
    path.write_text("$$$$\n".join([good1, bad_block, garbage, good2]) + "$$$$\n")
    return path


def test_broken_records_are_reported_by_number_and_title(tmp_path, cdk2):
    path = _broken_sdf(tmp_path, cdk2)
    with pytest.raises(FileFormatError) as info:
        list(read_molecules(path))
    message = str(info.value)
    assert str(path) in message and "record 2" in message
    assert "'pentavalent carbon'" in message and "valence" in message.lower()
    records = list(iter_records(path))
    assert [r.index for r in records] == [1, 2, 3, 4]
    assert [r.mol is None for r in records] == [False, True, True, False]
    assert records[2].title == "garbled record" and "record 3" in str(records[2].error)
    assert records[3].title == cdk2[1].GetProp("_Name")
    assert _smiles(records[3].mol) == _smiles(cdk2[1])
    # without sanitizing, the pentavalent carbon reads
    assert list(iter_records(path, sanitize=False))[1].mol is not None


def test_mol_file(tmp_path, cdk2):
    path = tmp_path / "one.mol"
    Chem.MolToMolFile(cdk2[2], str(path))
    (mol,) = list(read_molecules(path))
    assert _smiles(mol) == _smiles(cdk2[2])
    np.testing.assert_allclose(
        mol.GetConformer().GetPositions(), cdk2[2].GetConformer().GetPositions(), atol=1e-4
    )


MOL2 = """\
@<TRIPOS>MOLECULE
ethanol
 9 8 0 0 0
SMALL
NO_CHARGES

@<TRIPOS>ATOM
      1 C1     -0.0178    1.4647    0.0101 C.3   1 LIG  0.0
      2 C2      0.0021   -0.0041    0.0020 C.3   1 LIG  0.0
      3 O1      1.3477   -0.4780    0.0000 O.3   1 LIG  0.0
      4 H1      1.0005    1.8570    0.0000 H     1 LIG  0.0
      5 H2     -0.5328    1.8288   -0.8796 H     1 LIG  0.0
      6 H3     -0.5176    1.8173    0.9144 H     1 LIG  0.0
      7 H4     -0.5101   -0.3681    0.8946 H     1 LIG  0.0
      8 H5     -0.4993   -0.3650   -0.8933 H     1 LIG  0.0
      9 H6      1.3558   -1.4446    0.0000 H     1 LIG  0.0
@<TRIPOS>BOND
     1     1     2    1
     2     2     3    1
     3     1     4    1
     4     1     5    1
     5     1     6    1
     6     2     7    1
     7     2     8    1
     8     3     9    1
@<TRIPOS>MOLECULE
broken one
 3 2 0 0 0
SMALL
NO_CHARGES

@<TRIPOS>ATOM
      1 C1     -0.0178    1.4647    0.0101 C.3   1 LIG  0.0
@<TRIPOS>BOND
     1     1     7    1
@<TRIPOS>MOLECULE
formaldehyde
 4 3 0 0 0
SMALL
NO_CHARGES

@<TRIPOS>ATOM
      1 C1      0.0000    0.0000    0.0000 C.2   1 LIG  0.0
      2 O1      1.2050    0.0000    0.0000 O.2   1 LIG  0.0
      3 H1     -0.5500    0.9300    0.0000 H     1 LIG  0.0
      4 H2     -0.5500   -0.9300    0.0000 H     1 LIG  0.0
@<TRIPOS>BOND
     1     1     2    2
     2     1     3    1
     3     1     4    1
"""


def test_mol2_records(tmp_path):
    path = tmp_path / "few.mol2"
    path.write_text(MOL2)
    records = list(iter_records(path))
    assert [r.title for r in records] == ["ethanol", "broken one", "formaldehyde"]
    assert _smiles(Chem.RemoveHs(records[0].mol)) == "CCO"
    assert records[0].mol.GetNumAtoms() == 9
    assert records[1].mol is None and "record 2" in str(records[1].error)
    assert "'broken one'" in str(records[1].error)
    assert _smiles(Chem.RemoveHs(records[2].mol)) == "C=O"
    with pytest.raises(FileFormatError, match="record 2"):
        list(read_molecules(path))


def test_reader_errors(tmp_path):
    with pytest.raises(InputFileNotFoundError):
        list(read_molecules(tmp_path / "missing.sdf"))
    (tmp_path / "x.xyz").write_text("1\n\nC 0 0 0\n")
    with pytest.raises(InputError, match="unknown molecule file format"):
        list(read_molecules(tmp_path / "x.xyz"))
    (tmp_path / "empty.sdf").write_text("\n\n")
    with pytest.raises(FileFormatError, match="no molecule records"):
        list(read_molecules(tmp_path / "empty.sdf"))
    with pytest.raises(InputTypeError):
        list(read_molecules(3))


# ------------------------------------------------------------------------- writing
def test_write_sdf_with_energies_reads_back(tmp_path):
    mol = _embedded("CCCC(=O)OCC", n=4)
    traj, molecule = tk.from_rdkit(mol)
    energies = np.array([1.5, -2.25, 3.0, 0.125])
    path = tmp_path / "out.sdf"
    n = write_sdf(path, tk.to_rdkit(traj, molecule), energies, properties={"rank": [1, 2, 3, 4]})
    assert n == 4
    back = list(read_molecules(path))
    assert len(back) == 4
    assert [float(m.GetProp(ENERGY_PROPERTY)) for m in back] == energies.tolist()
    assert [m.GetProp("rank") for m in back] == ["1", "2", "3", "4"]
    for f, m in enumerate(back):
        assert _smiles(m) == _smiles(mol)
        np.testing.assert_allclose(
            m.GetConformer().GetPositions(), mol.GetConformer(f).GetPositions(), atol=1e-4
        )
    assert not mol.HasProp(ENERGY_PROPERTY)  # the caller's molecule is untouched
    assert not list(tmp_path.glob(".out.*"))  # no temporary left behind


def test_write_sdf_several_molecules(tmp_path, cdk2):
    path = tmp_path / "few.sdf"
    assert write_sdf(path, cdk2[:3]) == 3
    assert [_smiles(m) for m in read_molecules(path)] == [_smiles(m) for m in cdk2[:3]]


def test_write_sdf_bad_input_leaves_existing_file(tmp_path, cdk2):
    path = tmp_path / "keep.sdf"
    path.write_text("old\n")
    with pytest.raises(InputError, match="2 values for 1 records"):
        write_sdf(path, cdk2[0], [1.0, 2.0])
    with pytest.raises(InputError, match="finite"):
        write_sdf(path, cdk2[0], [np.nan])
    with pytest.raises(InputError, match="no conformer"):
        write_sdf(path, Chem.MolFromSmiles("CC"))
    with pytest.raises(InputTypeError):
        write_sdf(path, ["CC"])
    with pytest.raises(InputError, match=r"\.sdf"):
        write_sdf(tmp_path / "x.pdb", cdk2[0])
    with pytest.raises(InputFileNotFoundError):
        write_sdf(tmp_path / "nowhere" / "x.sdf", cdk2[0])
    assert path.read_text() == "old\n"


# ------------------------------------------------------------------- without RDKit
def test_missing_rdkit_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "rdkit", None)
    with pytest.raises(MissingExtraError, match=r"pip install 'torsionkit\[rdkit\]'"):
        require_rdkit("reading molecule files")


def test_core_imports_without_rdkit():
    code = (
        "import sys; sys.modules['rdkit'] = None\n"
        "import torsionkit as tk, torsionkit.io.molfiles, torsionkit.forcefield.mmff\n"
        "try:\n"
        "    tk.to_rdkit(None, None)\n"
        "except tk.errors.MissingExtraError as e:\n"
        "    print('missing:', e)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert "missing:" in out.stdout and "torsionkit[rdkit]" in out.stdout
