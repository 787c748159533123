"""Rigid and relaxed phi/psi scans of a capped alanine dipeptide (ACE-ALA-NME).

Writes scan.dcd, scan.csv and, with matplotlib installed, scan.png in the
current directory. Run: python examples/scan_dipeptide.py
"""

from pathlib import Path

import mdtraj as md

import torsionkit as tk

DATA = Path(__file__).resolve().parents[1] / "data"

traj = md.load(DATA / "dipeptide.pdb")
mol = tk.Molecule.from_trajectory(traj)
phi = mol.named_torsions("phi")
psi = mol.named_torsions("psi")
ff = tk.ForceField.steric(mol)

rigid = tk.scan(traj, [phi, psi], spacing=30, forcefield=ff, molecule=mol)
relaxed = tk.scan(traj, [phi, psi], spacing=30, forcefield=ff, molecule=mol, relax=True, seed=0)
print(rigid)
print(relaxed)
print(
    f"relaxation lowered {int((relaxed.energies < rigid.energies).sum())} of "
    f"{relaxed.n_points} grid points; wavefront iterations: {relaxed.info['n_iterations']}"
)

relaxed.save("scan.dcd")
relaxed.to_csv("scan.csv")
try:
    relaxed.plot("scan.png")
except ImportError as exc:  # matplotlib is the optional `plot` extra
    print(exc)
