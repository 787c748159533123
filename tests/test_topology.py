"""Bond graph, rings, rotatable and named torsions on the bundled structures."""

from __future__ import annotations

import csv
import warnings

import mdtraj as md
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import torsionkit as tk
from conftest import DATA
from torsionkit.topology import UnbondedAtomWarning

from reference import close_pairs, moving_side, reachable, ring_bonds

with open(DATA / "ligands" / "ligands.csv") as _handle:
    LIGANDS = list(csv.DictReader(_handle))
LIGAND_NAMES = [row["name"] for row in LIGANDS]


def load(name: str, **kwargs) -> md.Trajectory:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # mdtraj: dummy CRYST1 records
        return md.load(str(DATA / name), **kwargs)


@pytest.fixture(scope="module")
def protein():
    return load("protein.pdb")


@pytest.fixture(scope="module")
def protein_mol(protein):
    return tk.Molecule.from_trajectory(protein)


def rdkit_mol(name):
    Chem = pytest.importorskip("rdkit.Chem")
    return Chem.MolFromMolFile(str(DATA / "ligands" / f"{name}.sdf"), removeHs=False)


def from_smiles(smiles: str, seed: int = 7):
    """An RDKit molecule with H and one MMFF conformer, and the same as an mdtraj topology."""
    pytest.importorskip("rdkit")
    from rdkit import Chem
    from rdkit.Chem import AllChem

    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    params = AllChem.ETKDGv3()
    params.randomSeed = seed
    assert AllChem.EmbedMolecule(mol, params) == 0
    AllChem.MMFFOptimizeMolecule(mol)
    top = md.Topology()
    residue = top.add_residue("LIG", top.add_chain())
    for atom in mol.GetAtoms():
        symbol = atom.GetSymbol()
        top.add_atom(f"{symbol}{atom.GetIdx()}", md.element.get_by_symbol(symbol), residue)
    return mol, top, mol.GetConformer().GetPositions() / 10.0


def rdkit_rotatable(mol):
    from rdkit.Chem import Lipinski

    # RotatableBondSmarts is RDKit's non-strict pattern: single, non-ring,
    # neither atom terminal (D1) nor in a triple bond.
    return sorted(tuple(sorted(m)) for m in mol.GetSubstructMatches(Lipinski.RotatableBondSmarts))


def torsion_bonds(ts):
    return sorted((int(q[1]), int(q[2])) for q in ts.quartets)


# ------------------------------------------------------------------ bond graph


def test_protein_bonds_are_mdtraj_bonds(protein, protein_mol):
    expected = sorted(
        (min(b[0].index, b[1].index), max(b[0].index, b[1].index)) for b in protein.topology.bonds
    )
    assert protein_mol.bonds.dtype == np.int64
    assert [tuple(b) for b in protein_mol.bonds.tolist()] == expected
    assert protein_mol.n_atoms == 3341
    assert protein_mol.xyz.dtype == np.float64 and protein_mol.xyz.shape == (3341, 3)


def test_protein_inferred_bonds_match_templates():
    traj = load("peptide.pdb")
    templates = tk.Molecule.from_trajectory(traj, infer_bonds="none")
    inferred = tk.Molecule.from_trajectory(traj, infer_bonds="all")
    assert np.array_equal(templates.bonds, inferred.bonds)


@pytest.mark.parametrize("name", LIGAND_NAMES)
def test_ligand_bonds_inferred_from_hetatm_without_conect(name):
    traj = load(f"ligands/{name}.pdb")
    assert traj.topology.n_bonds == 0  # the file really has no CONECT records
    mol = tk.Molecule.from_trajectory(traj)
    sdf = rdkit_mol(name)
    expected = sorted(
        tuple(sorted((b.GetBeginAtomIdx(), b.GetEndAtomIdx()))) for b in sdf.GetBonds()
    )
    assert [tuple(b) for b in mol.bonds.tolist()] == expected
    assert len(tk.Molecule.from_trajectory(traj, infer_bonds="none").bonds) == 0


@pytest.mark.parametrize("name", ["nmr_ensemble.pdb", "peptide.pdb", "ligands/imatinib.pdb"])
def test_rings_match_brute_force(name):
    mol = tk.Molecule.from_trajectory(load(name))
    expected = ring_bonds(mol.n_atoms, mol.bonds)
    assert [tuple(b) for b in mol.rings.tolist()] == expected
    for a, b in mol.bonds.tolist():
        assert mol.in_ring(a, b) == ((a, b) in expected)


def test_protein_rings_are_side_chain_rings(protein_mol):
    ring_residues = {
        str(protein_mol.topology.atom(a).residue.name) for a in protein_mol.rings[:, 0]
    }
    assert ring_residues <= {"PHE", "TYR", "TRP", "HIS", "PRO"}
    n_phe = sum(r.name == "PHE" for r in protein_mol.topology.residues)
    assert n_phe > 0
    # every PHE contributes its six aromatic ring bonds
    phe_ring = [
        (a, b)
        for a, b in protein_mol.rings.tolist()
        if protein_mol.topology.atom(a).residue.name == "PHE"
    ]
    assert len(phe_ring) == 6 * n_phe


def test_neighbors_and_describe(protein_mol):
    ca = next(a.index for a in protein_mol.topology.atoms if a.name == "CA")
    names = {protein_mol.topology.atom(n).name for n in protein_mol.neighbors(ca)}
    assert names == {"N", "C", "CB", "HA"}
    assert protein_mol.neighbors(ca).dtype == np.int64
    assert protein_mol.describe_atom(ca) == f"{ca} (CA, MET1)"


def test_monatomic_ions_are_not_bonded():
    # Water of the solvated box plus a sodium ion placed next to an oxygen.
    traj = load("solvated.pdb")
    top = traj.topology.copy()
    ion = top.add_atom("NA", md.element.sodium, top.add_residue("NA", top.add_chain()))
    o = next(a.index for a in top.atoms if a.residue.name == "HOH" and a.name == "O")
    xyz = np.concatenate([traj.xyz[0], traj.xyz[0][o : o + 1] + np.array([0.24, 0.0, 0.0])])
    mol = tk.Molecule.from_topology(top, xyz)
    assert mol.neighbors(ion.index).size == 0


def test_hydrogens_left_without_a_bond_are_bonded_to_their_nearest_atom():
    # Protein residues whose hydrogens the templates did not bond (names
    # mdtraj does not know): each is bondless beside bonded heavy atoms.
    traj = load("dipeptide.pdb")
    reference = tk.Molecule.from_trajectory(traj, infer_bonds="none")
    heavy = [b for b in reference.bonds.tolist()
             if "H" not in (traj.topology.atom(b[0]).element.symbol,
                            traj.topology.atom(b[1]).element.symbol)]  # fmt: skip
    top = _with_bonds(traj.topology, heavy)
    assert 0 < top.n_bonds < len(reference.bonds)
    assert all(r.is_protein for r in top.residues if r.name == "ALA")
    np.testing.assert_array_equal(tk.Molecule.from_topology(top, traj.xyz[0]).bonds,
                                  reference.bonds)  # fmt: skip


def test_a_ligand_bonded_in_part_gets_its_other_bonds_from_distances():
    # As RDKit's PDB writer (flavor 2) gives it: CONECT records for a few
    # bonds only, so atoms on both sides of a missing bond already have bonds.
    traj = load("ligands/ibuprofen.pdb")
    reference = tk.Molecule.from_trajectory(traj, infer_bonds="all")
    top = _with_bonds(traj.topology, reference.bonds[::8])
    assert 0 < top.n_bonds < len(reference.bonds)
    np.testing.assert_array_equal(tk.Molecule.from_topology(top, traj.xyz[0]).bonds,
                                  reference.bonds)  # fmt: skip


def test_a_metal_beside_a_complete_bond_list_stays_unbonded():
    # A zinc in the ligand's residue, in bonding range of a carboxylate O: the
    # list is complete, so nothing is inferred (as before the partial rule).
    traj = load("ligands/ibuprofen.pdb")
    reference = tk.Molecule.from_trajectory(traj, infer_bonds="all")
    oxygen = next(a.index for a in traj.topology.atoms if a.element.symbol == "O")
    top = _with_bonds(traj.topology, reference.bonds, zinc=True)
    xyz = np.vstack([traj.xyz[0], traj.xyz[0][oxygen] + np.array([0.21, 0.0, 0.0])])
    with pytest.warns(UnbondedAtomWarning, match=f"atom {traj.n_atoms} \\(ZN"):
        mol = tk.Molecule.from_topology(top, xyz)
    np.testing.assert_array_equal(mol.bonds, reference.bonds)
    assert mol.neighbors(traj.n_atoms).size == 0


def _with_bonds(topology, bonds, zinc=False):
    """A copy of `topology` with exactly `bonds` (pairs of atom indices), and with `zinc` a
    zinc atom added to the last residue."""
    top = md.Topology()
    for chain in topology.chains:
        new_chain = top.add_chain()
        for residue in chain.residues:
            new_residue = top.add_residue(residue.name, new_chain, residue.resSeq)
            for atom in residue.atoms:
                top.add_atom(atom.name, atom.element, new_residue)
    if zinc:
        top.add_atom("ZN", md.element.zinc, new_residue)
    for a, b in np.asarray(bonds, dtype=np.int64).reshape(-1, 2).tolist():
        top.add_bond(top.atom(a), top.atom(b))
    return top


def test_broken_across_box_is_an_error():
    traj = load("peptide.pdb")
    moved = traj.xyz[0].copy()
    moved[70:] += [3.0, 0.0, 0.0]  # half the peptide shifted by a "box vector"
    with pytest.raises(ValueError, match=r"broken across the periodic box.*whole"):
        tk.Molecule.from_topology(traj.topology, moved)


def _boxed(traj, length=3.0):
    out = traj[:]
    out.unitcell_vectors = (np.eye(3, dtype=np.float32) * length)[None]
    return out


def test_inferred_ligand_broken_across_box_is_an_error():
    # HETATM without CONECT: bonds are inferred, so a split ligand has no long
    # bond to see; the periodic image has to tell.
    lig = _boxed(load("ligands/ibuprofen.pdb"))
    whole = tk.Molecule.from_trajectory(lig)
    split = lig[:]
    side = [4, *whole._side(3, 4)]  # C5 and the ring beyond it, across the bond C4-C5
    split.xyz[0, side] += [3.0, 0.0, 0.0]
    with pytest.raises(
        ValueError,
        match=r"atoms 3 \(C4, LIG1\) and 4 \(C5, LIG1\) are bonded "
        r"only through a periodic image.*make molecules whole",
    ):
        tk.Molecule.from_trajectory(split)
    # Without the box the split cannot be told from a missing bond.
    assert (
        len(tk.Molecule.from_topology(split.topology, split.xyz[0]).bonds) == len(whole.bonds) - 1
    )


def test_box_check_does_not_flag_whole_boxes():
    solvated = load("solvated.pdb")  # truncated octahedron, waters whole
    assert solvated.unitcell_vectors is not None
    mol = tk.Molecule.from_trajectory(solvated, infer_bonds="all")
    assert len(mol.bonds) == len(tk.Molecule.from_trajectory(solvated).bonds)


def test_construction_errors(protein):
    with pytest.raises(ValueError, match="infer_bonds"):
        tk.Molecule.from_trajectory(protein, infer_bonds="some")
    with pytest.raises(TypeError, match=r"mdtraj\.Trajectory"):
        tk.Molecule.from_trajectory(protein.xyz)
    with pytest.raises(ValueError, match="atoms"):
        tk.Molecule.from_topology(protein.topology, protein.xyz[0, :10])


# ---------------------------------------------------------- rotatable torsions


@pytest.mark.parametrize("row", LIGANDS, ids=LIGAND_NAMES)
def test_rotatable_bonds_match_rdkit_nonstrict(row):
    mol = tk.Molecule.from_trajectory(load(f"ligands/{row['name']}.pdb"))
    ts = mol.rotatable_torsions()
    assert len(ts) == int(row["n_rotatable_nonstrict"])
    assert torsion_bonds(ts) == rdkit_rotatable(rdkit_mol(row["name"]))


@pytest.mark.parametrize(
    "smiles",
    [
        "CCC#N",  # bonds next to a triple bond (linear atoms) are not rotatable
        "N#CC#CC",
        "C=CC=C",  # conjugated single bond between two double bonds
        "C/C=C/C(=O)OCC",
        "CC=NC",
        "c1ccccc1-c1ccccc1",
        "C=C=CC",
        "CS(=O)(=O)NC",
        "C[N+](C)(C)CC([O-])=O",
        "CC(C)(C)c1ccc(cc1)[N+](=O)[O-]",
        "CCOP(=O)(OC)OC",
    ],
)
def test_rotatable_bonds_match_rdkit_on_more_chemistry(smiles):
    rdmol, top, xyz = from_smiles(smiles)
    mol = tk.Molecule.from_topology(top, xyz)
    assert len(mol.bonds) == rdmol.GetNumBonds()
    assert torsion_bonds(mol.rotatable_torsions()) == rdkit_rotatable(rdmol)


def test_rotatable_options_on_dipeptide():
    mol = tk.Molecule.from_trajectory(load("dipeptide.pdb"))
    top = mol.topology

    def names(ts):
        return sorted(f"{top.atom(q[1])}-{top.atom(q[2])}" for q in ts.quartets)

    every = mol.rotatable_torsions()
    heavy = mol.rotatable_torsions(exclude_hydrogen_rotors=True)
    no_amide = mol.rotatable_torsions(exclude_hydrogen_rotors=True, exclude_amides=True)
    # ACE-ALA-NME: methyl rotors of ACE, ALA CB and NME; two amide bonds; phi, psi.
    assert len(every) == 7
    assert names(heavy) == sorted(
        ["ACE1-C-ALA2-N", "ALA2-N-ALA2-CA", "ALA2-CA-ALA2-C", "ALA2-C-NME3-N"]
    )
    assert names(no_amide) == sorted(["ALA2-N-ALA2-CA", "ALA2-CA-ALA2-C"])


def test_quartet_ends_prefer_heavy_atoms():
    mol = tk.Molecule.from_trajectory(load("dipeptide.pdb"))
    for i, j, k, l in mol.rotatable_torsions().quartets.tolist():  # noqa: E741
        for end, axis, other in ((i, j, k), (l, k, j)):
            heavy = [
                n
                for n in mol.neighbors(axis).tolist()
                if n != other and mol.topology.atom(n).element.symbol != "H"
            ]
            if heavy:
                assert end in heavy


def test_moving_sides_match_bfs():
    mol = tk.Molecule.from_trajectory(load("nmr_ensemble.pdb"))
    for move in ("last", "smaller"):
        ts = mol.rotatable_torsions(move=move)
        assert ts.offsets[0] == 0 and ts.offsets[-1] == ts.moving.size
        for t, (i, j, k, l) in enumerate(ts.quartets.tolist()):  # noqa: E741
            side = ts.moving_atoms(t).tolist()
            assert j not in side and k not in side
            l_side = moving_side(mol.n_atoms, mol.bonds, j, k)
            i_side = moving_side(mol.n_atoms, mol.bonds, k, j)
            if ts.signs[t] > 0:
                assert side == l_side and l in side
            else:
                assert side == i_side and i in side
            if move == "smaller":
                assert len(side) == min(len(l_side), len(i_side))
            else:
                assert ts.signs[t] == 1.0


def test_protein_backbone_side_is_the_rest_of_the_chain(protein_mol):
    phi = protein_mol.named_torsions("phi")
    t = len(phi) // 2
    i, j, k, _ = phi.quartets[t].tolist()
    expected = moving_side(protein_mol.n_atoms, protein_mol.bonds, j, k)
    assert phi.moving_atoms(t).tolist() == expected
    assert len(expected) >= 1000
    assert i not in reachable(protein_mol.n_atoms, protein_mol.bonds, k, (j, k))


# ------------------------------------------------------------- named torsions


@pytest.mark.parametrize("name", tk.topology.NAMED_TORSIONS)
def test_named_torsions_are_mdtraj_quartets(protein, protein_mol, name):
    expected, _ = getattr(md, f"compute_{name}")(protein)
    ts = protein_mol.named_torsions(name)
    kept = [q for q in expected.tolist() if not protein_mol.in_ring(q[1], q[2])]
    assert ts.quartets.tolist() == kept
    for q, label in zip(ts.quartets.tolist(), ts.labels, strict=True):
        assert label == f"{name}:{protein.topology.atom(q[2]).residue}"


def test_named_torsions_skip_proline_ring(protein_mol):
    n_pro = sum(r.name == "PRO" for r in protein_mol.topology.residues)
    assert len(protein_mol.named_torsions("phi")) == 213 - n_pro
    with pytest.raises(ValueError, match="ring"):
        protein_mol.named_torsions("phi", skip_invalid=False)
    with pytest.raises(ValueError, match="name must be one of"):
        protein_mol.named_torsions("chi6")


def test_named_labels_dipeptide():
    mol = tk.Molecule.from_trajectory(load("dipeptide.pdb"))
    assert mol.named_torsions("phi").labels == ["phi:ALA2"]
    assert mol.named_torsions("psi").labels == ["psi:ALA2"]


# ------------------------------------------------------------------ TorsionSet


def test_torsionset_indexing_and_concatenate():
    mol = tk.Molecule.from_trajectory(load("peptide.pdb"))
    ts = mol.rotatable_torsions(move="smaller")
    sub = ts[[3, 1, 4]]
    assert len(sub) == 3
    assert sub.quartets.tolist() == ts.quartets[[3, 1, 4]].tolist()
    assert sub.labels == [ts.labels[3], ts.labels[1], ts.labels[4]]
    for n, t in enumerate([3, 1, 4]):
        assert sub.moving_atoms(n).tolist() == ts.moving_atoms(t).tolist()
        assert sub.signs[n] == ts.signs[t]
    assert len(ts[2]) == 1 and len(ts[::2]) == (len(ts) + 1) // 2
    mask = ts.signs < 0
    assert len(ts[mask]) == int(mask.sum())
    both = tk.TorsionSet.concatenate([ts[:2], ts[2:]])
    for field in ("quartets", "moving", "offsets", "signs"):
        assert np.array_equal(getattr(both, field), getattr(ts, field))
    assert both.labels == ts.labels


# ----------------------------------------------------------------- validation


@pytest.fixture(scope="module")
def dipeptide_mol():
    return tk.Molecule.from_trajectory(load("dipeptide.pdb"))


def test_ring_bond_error_names_ring():
    mol = tk.Molecule.from_trajectory(load("ligands/caffeine.pdb"))
    with pytest.raises(ValueError, match=r"5-membered ring \(1 \(N1, LIG1\)"):
        mol.torsions([0, 1, 2, 3])


@pytest.mark.parametrize(
    ("quartet", "match"),
    [
        ([4, 6, 9, 14], r"6 \(N, ALA2\) and 9 \(HA, ALA2\) \(j-k\) are not bonded"),
        ([0, 6, 8, 14], r"0 \(CH3, ACE1\) and 6 \(N, ALA2\) \(i-j\) are not bonded"),
        ([4, 6, 8, 16], r"\(k-l\) are not bonded"),
        ([4, 6, 8, 4], r"repeats atom 4 \(C, ACE1\)"),
        ([4, 6, 8, 99], "out of range for 22 atoms"),
    ],
)
def test_quartet_errors(dipeptide_mol, quartet, match):
    with pytest.raises(ValueError, match=match):
        dipeptide_mol.torsions(quartet)


def test_quartet_type_and_move_errors(dipeptide_mol):
    with pytest.raises(TypeError, match="integer"):
        dipeptide_mol.torsions([4.0, 6.0, 8.0, 14.0])
    with pytest.raises(ValueError, match="move"):
        dipeptide_mol.torsions([4, 6, 8, 14], move="first")
    with pytest.raises(ValueError, match="shape"):
        dipeptide_mol.torsions([4, 6, 8])


def test_collinear_quartet_is_an_error():
    _, top, xyz = from_smiles("CCC#N")
    mol = tk.Molecule.from_topology(top, xyz)
    # C1-C2-C3#N: the dihedral C1-C2-C3-N is undefined (C2-C3-N is linear)
    with pytest.raises(ValueError, match="collinear"):
        mol.torsions([0, 1, 2, 3])


def test_an_atom_far_from_the_rest_of_its_residue_is_reported():
    lig = md.load(str(DATA / "ligands" / "ibuprofen.pdb"))
    lig.xyz[0, 5] += 1e7  # 1e8 Angstrom away
    with pytest.warns(UnbondedAtomWarning, match=r"atom 5 \(C6, LIG1\) has no bond"):
        tk.Molecule.from_trajectory(lig)


def _check_close_pairs(a, cutoff, b=None):
    from torsionkit.topology.covalent import close_pairs as pairs

    want = close_pairs(a, cutoff, b)
    got = pairs(a, cutoff, b)
    assert all(g.dtype == w.dtype for g, w in zip(got, want, strict=True))
    found = list(zip(got[0].tolist(), got[1].tolist(), strict=True))
    assert found == sorted(set(found))  # sorted by (i, j), each pair once
    # a pair within rounding of the cutoff may fall either way
    clear = np.abs(want[2] - cutoff) > 1e-9 * cutoff
    assert set(found) <= set(zip(want[0].tolist(), want[1].tolist(), strict=True))
    assert set(found) >= set(zip(want[0][clear].tolist(), want[1][clear].tolist(), strict=True))
    other = a if b is None else b
    np.testing.assert_allclose(got[2], np.linalg.norm(a[got[0]] - other[got[1]], axis=1),
                               rtol=1e-12)  # fmt: skip
    return len(found)


@settings(max_examples=80, deadline=None)
@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 120),
    m=st.integers(0, 120),
    spread=st.floats(0.1, 1e8),
    cutoff=st.floats(1e-3, 3.0),
    grid=st.booleans(),
    two_sets=st.booleans(),
)
def test_close_pairs_match_the_distance_matrix(seed, n, m, spread, cutoff, grid, two_sets):
    # `spread` in cutoffs: from a clump where every pair is close to points far apart
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(n, 3)) * spread * cutoff
    b = rng.normal(size=(m, 3)) * spread * cutoff if two_sets else None
    if grid:  # points on a lattice: ties, coincident points, pairs at the cutoff's scale
        a = np.round(a / cutoff) * cutoff / 2
        b = None if b is None else np.round(b / cutoff) * cutoff / 2
    _check_close_pairs(a, cutoff, b)


@pytest.mark.parametrize("two_sets", [False, True])
def test_close_pairs_of_more_points_than_one_block(two_sets):
    # more points than close_pairs takes at once, at the density of atoms (~100 per nm^3)
    from torsionkit.topology import covalent

    rng = np.random.default_rng(7)
    a = rng.uniform(0.0, 3.6, size=(covalent._PAIR_ROWS + 700, 3))
    b = rng.uniform(0.0, 3.6, size=(500, 3)) if two_sets else None
    assert _check_close_pairs(a, 0.2, b) > 1000


def test_lone_hydrogen_bonds_only_in_covalent_range():
    from torsionkit.topology.covalent import lone_hydrogen_bonds

    # C0 bonded to C1; H2 0.109 nm from C0 (bonds), H3 0.3 nm from all (stays
    # lone), H4 0.02 nm from C1 (an overlap, not a bond), O5 isolated.
    xyz = np.array([[0, 0, 0], [0.153, 0, 0], [-0.109, 0, 0], [0, 0.3, 0.3],
                    [0.153, 0.02, 0], [0.0, -0.096, 0]], dtype=np.float64)  # fmt: skip
    elements = ["C", "C", "H", "H", "H", "O"]
    isolated = np.array([False] * 5 + [True])
    bonds = lone_hydrogen_bonds(xyz, elements, np.array([[0, 1]]), isolated)
    np.testing.assert_array_equal(bonds, [[0, 2]])
    assert lone_hydrogen_bonds(xyz, elements, np.array([[0, 1], [0, 2]]), isolated).size == 0


def test_named_labels_name_the_chain_when_chains_repeat_labels():
    from torsionkit.topology.named import named_labels

    pep = md.load(DATA / "peptide.pdb")
    phi = md.compute_phi(pep)[0]
    assert named_labels(pep.topology, "phi", phi) == [
        f"phi:{pep.topology.atom(int(q[2])).residue}" for q in phi
    ]
    # A second copy numbered one on: some labels recur across the chains
    # (ALA3 in both), so every label names its chain, none is left bare.
    two = pep.stack(pep)
    for residue in list(two.topology.residues)[pep.n_residues :]:
        residue.resSeq += 1
    quartets = md.compute_phi(two)[0]
    labels = named_labels(two.topology, "phi", quartets)
    assert len(set(labels)) == len(labels) == 2 * len(phi)
    assert all(label.split(":")[1] in ("A", "B") for label in labels)
    # Chains past Z (stacked copies have no chain IDs of their own) are AA, AB, ...
    dip = md.load(DATA / "dipeptide.pdb")
    many = dip
    for _ in range(27):
        many = many.stack(dip)
    labels = named_labels(many.topology, "phi", md.compute_phi(many)[0])
    assert len(set(labels)) == len(labels) == 28
    assert labels[25:] == ["phi:Z:ALA2", "phi:AA:ALA2", "phi:AB:ALA2"]
