"""Make the drug-like ligands in data/ligands/ with RDKit.

For each (name, SMILES) below: add explicit hydrogens, embed one 3D conformer
with ETKDGv3 (fixed randomSeed), optimise it with MMFF94, and write

* ligands/<name>.sdf  -- V2000 molfile with explicit H and bond orders
* ligands/<name>.pdb  -- HETATM records, residue LIG 1 chain A, unique atom
  names (element + running number per element: C1, C2, N1, H1, ...),
  element columns filled, and NO CONECT records (so readers that rely on
  CONECT, like mdtraj, see no bonds; torsionkit has to infer them)
* ligands/ligands.csv -- name, SMILES, atom counts, rotatable-bond counts
  (RDKit NonStrict and Strict, with explicit H and on the H-free molecule)

Usage: python data/make_ligands.py      (needs RDKit; deterministic)
"""

import csv
import os

from rdkit import Chem, rdBase
from rdkit.Chem import AllChem, rdMolDescriptors

HERE = os.path.dirname(os.path.abspath(__file__))
OUT = os.path.join(HERE, "ligands")
SEED = 20240611

# name -> SMILES (neutral forms; stereo from PubChem where the drug is one stereoisomer)
LIGANDS = [
    ("aspirin", "CC(=O)OC1=CC=CC=C1C(=O)O"),
    ("caffeine", "CN1C=NC2=C1C(=O)N(C(=O)N2C)C"),
    ("ibuprofen", "CC(C)CC1=CC=C(C=C1)C(C)C(=O)O"),
    ("diazepam", "CN1C(=O)CN=C(C2=C1C=CC(=C2)Cl)C3=CC=CC=C3"),
    ("salbutamol", "CC(C)(C)NCC(C1=CC(=C(C=C1)O)CO)O"),
    ("imatinib", "CC1=C(C=C(C=C1)NC(=O)C2=CC=C(C=C2)CN3CCN(CC3)C)NC4=NC=CC(=N4)C5=CN=CC=C5"),
    (
        "atorvastatin",
        "CC(C)C1=C(C(=C(N1CC[C@H](C[C@H](CC(=O)O)O)O)C2=CC=C(C=C2)F)C3=CC=CC=C3)C(=O)NC4=CC=CC=C4",
    ),
]


def build(name, smiles):
    mol = Chem.AddHs(Chem.MolFromSmiles(smiles))
    params = AllChem.ETKDGv3()
    params.randomSeed = SEED
    params.numThreads = 1
    if AllChem.EmbedMolecule(mol, params) != 0:
        raise RuntimeError("embedding failed for " + name)
    not_converged = AllChem.MMFFOptimizeMolecule(mol, maxIters=5000)
    if not_converged:
        raise RuntimeError("MMFF did not converge for " + name)
    mol.SetProp("_Name", name)
    mol.SetProp("SMILES", smiles)
    counts = {}
    for atom in mol.GetAtoms():
        el = atom.GetSymbol().upper()
        counts[el] = counts.get(el, 0) + 1
        atom_name = f"{el}{counts[el]}"
        assert len(atom_name) <= 4
        # PDB atom-name alignment: 1-letter elements start in column 14
        padded = (
            (" " + atom_name).ljust(4)
            if len(el) == 1 and len(atom_name) < 4
            else atom_name.ljust(4)
        )
        info = Chem.AtomPDBResidueInfo(
            padded,
            serialNumber=atom.GetIdx() + 1,
            residueName="LIG",
            residueNumber=1,
            chainId="A",
            isHeteroAtom=True,
        )
        info.SetOccupancy(1.0)
        info.SetTempFactor(0.0)
        atom.SetMonomerInfo(info)
    return mol


def main():
    os.makedirs(OUT, exist_ok=True)
    rows = []
    for name, smiles in LIGANDS:
        mol = build(name, smiles)
        with Chem.SDWriter(os.path.join(OUT, name + ".sdf")) as w:
            w.write(mol)
        # flavor 2|8 is meant to drop CONECT records, but RDKit still writes
        # the ones that encode bond orders, so filter them out explicitly.
        block = Chem.MolToPDBBlock(mol, flavor=2 | 8)
        lines = [line for line in block.splitlines() if not line.startswith("CONECT")]
        with open(os.path.join(OUT, name + ".pdb"), "w") as f:
            f.write("\n".join(lines) + "\n")
        heavy = mol.GetNumHeavyAtoms()
        noh = Chem.RemoveHs(mol)
        rows.append(
            {
                "name": name,
                "smiles": smiles,
                "canonical_smiles": Chem.MolToSmiles(Chem.RemoveHs(mol)),
                "formula": rdMolDescriptors.CalcMolFormula(mol),
                "n_atoms": mol.GetNumAtoms(),
                "n_heavy_atoms": heavy,
                "n_hydrogens": mol.GetNumAtoms() - heavy,
                "n_bonds": mol.GetNumBonds(),
                "n_rings": rdMolDescriptors.CalcNumRings(mol),
                "n_rotatable_nonstrict": rdMolDescriptors.CalcNumRotatableBonds(mol, strict=False),
                "n_rotatable_strict": rdMolDescriptors.CalcNumRotatableBonds(mol, strict=True),
                # the same two counts on the hydrogen-free molecule (they differ!)
                "n_rotatable_nonstrict_noH": rdMolDescriptors.CalcNumRotatableBonds(
                    noh, strict=False
                ),
                "n_rotatable_strict_noH": rdMolDescriptors.CalcNumRotatableBonds(noh, strict=True),
            }
        )
    with open(os.path.join(OUT, "ligands.csv"), "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(rows[0]), lineterminator="\n")
        w.writeheader()
        w.writerows(rows)
    print("RDKit", rdBase.rdkitVersion)
    for r in rows:
        print(r["name"], r["n_atoms"], r["n_rotatable_nonstrict"], r["n_rotatable_strict"])


if __name__ == "__main__":
    main()
