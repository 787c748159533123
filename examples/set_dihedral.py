"""Set torsions on real structures: a ligand without CONECT records and a protein trajectory.

Writes ``ligand_rotated.pdb`` and ``protein_phi60.xtc`` into the current directory.
Run from anywhere: ``python examples/set_dihedral.py``.
"""

from pathlib import Path

import mdtraj as md
import numpy as np

import torsionkit as tk

DATA = Path(__file__).resolve().parents[1] / "data"

# A drug read from HETATM records: torsionkit infers its bonds from covalent radii.
ligand = md.load(DATA / "ligands" / "imatinib.pdb")
mol = tk.Molecule.from_trajectory(ligand)
rotors = mol.rotatable_torsions(exclude_hydrogen_rotors=True)
print(f"imatinib: {len(mol.bonds)} bonds, {len(mol.rings)} on rings, {len(rotors)} heavy rotors")
for t in range(len(rotors)):
    value = tk.compute_dihedrals(ligand, rotors.quartets[t])[0, 0]
    print(f"  {t:2d} {rotors.labels[t]:<14} {rotors.quartets[t].tolist()}  {value:8.2f} deg")

# Turn every heavy rotor by 30 degrees at once; the first atoms never move.
turned = tk.rotate_dihedrals(ligand, rotors, 30.0, molecule=mol)
turned.save("ligand_rotated.pdb")

# A mid-chain phi of a 3341-atom protein, set to 60 degrees in all 100 frames.
traj = md.load(DATA / "protein.xtc", top=DATA / "protein.pdb")
protein = tk.Molecule.from_trajectory(traj)
phi = protein.named_torsions("phi")
t = len(phi) // 2
before = traj.xyz.copy()
out = tk.set_dihedral(traj, phi.quartets[t], 60.0, molecule=protein)
after = tk.compute_dihedrals(out, phi.quartets[t])[:, 0]
fixed = np.setdiff1d(np.arange(traj.n_atoms), phi.moving_atoms(t))
print(
    f"{phi.labels[t]}: {phi.moving_atoms(t).size} atoms move; after setting, "
    f"{after.min():.4f}..{after.max():.4f} deg over {out.n_frames} frames; "
    f"fixed atoms unchanged: {np.array_equal(out.xyz[:, fixed], before[:, fixed])}"
)
out.save("protein_phi60.xtc")
