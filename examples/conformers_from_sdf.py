"""Low-energy conformers of a ligand from an SDF file (or a SMILES), written to SDF.

Reads data/ligands/imatinib.sdf, adds two ETKDG conformers as further starts
(the search turns torsions only, so ring conformations come from the starts),
searches, and writes imatinib_conformers.sdf to the current directory with
each conformer's energy (kJ/mol). The same from a SMILES: embed one ETKDG
conformer with hydrogens and pass it the same way. Needs RDKit.
The command line does the same: ``torsionkit conformers in.sdf -o out.sdf -n 20``.
"""

from pathlib import Path

from rdkit import Chem
from rdkit.Chem import AllChem

import torsionkit as tk
from torsionkit.io.molfiles import read_molecules

DATA = Path(__file__).resolve().parents[1] / "data"

rdmol = next(read_molecules(DATA / "ligands" / "imatinib.sdf"))
# Or from a SMILES: rdmol = Chem.AddHs(Chem.MolFromSmiles("CC(C)Cc1ccc(cc1)C(C)C(=O)O"))
# and AllChem.EmbedMolecule(rdmol, randomSeed=42).
traj, mol = tk.from_rdkit(rdmol)

etkdg = Chem.Mol(rdmol)
params = AllChem.ETKDGv3()
params.randomSeed = 42  # RDKit 2026 returns identical conformers for seed 0
AllChem.EmbedMultipleConfs(etkdg, 2, params)
starts, _ = tk.from_rdkit(etkdg)

forcefield = tk.ForceField.mmff94(rdmol) if hasattr(tk.ForceField, "mmff94") else None
res = tk.conformers(
    traj[0], n=20, molecule=mol, forcefield=forcefield, rmsd=0.05, starts=starts, seed=0
)  # rmsd in nm: 0.05 nm = 0.5 Angstrom
res.to_sdf("imatinib_conformers.sdf")
print(f"{len(res)} conformers from {res.info['n_candidates']} candidates, "
      f"{res.info['n_torsions']} torsions, {res.info['n_automorphisms']} symmetries")  # fmt: skip
for rank, energy in enumerate(res.relative_energies[:5]):
    print(f"  conformer {rank}: +{energy:6.2f} kJ/mol")
print("wrote imatinib_conformers.sdf")
