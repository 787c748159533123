"""Sample conformers of the bundled dipeptide by torsion-space Monte Carlo.

Writes samples.dcd and samples.csv to the current directory and prints the
acceptance and the most visited (phi, psi) region.
"""

from pathlib import Path

import mdtraj as md
import numpy as np

import torsionkit as tk

DATA = Path(__file__).resolve().parents[1] / "data"

traj = md.load(str(DATA / "dipeptide.pdb"))
mol = tk.Molecule.from_trajectory(traj)
mc = tk.MonteCarlo(mol, forcefield=tk.ForceField.steric(mol), temperature=300.0, seed=0)
result = mc.run(traj, n_steps=50_000, stride=100, output="samples.dcd", log="samples.csv",
                equilibrate=5_000, progress=False)  # fmt: skip
print(f"{len(result.steps)} frames, acceptance {result.acceptance:.2f}, step {result.step:.0f} deg")
for label, rate in zip(result.torsion_labels, result.acceptance_per_torsion, strict=True):
    print(f"  {label:>20s}  accepted {rate:.2f}")

samples = result.load(traj.topology)
phi = np.rad2deg(md.compute_phi(samples)[1][:, 0])
psi = np.rad2deg(md.compute_psi(samples)[1][:, 0])
h, pe, se = np.histogram2d(phi, psi, bins=6, range=[[-180, 180], [-180, 180]])
i, j = np.unravel_index(np.argmax(h), h.shape)
print(f"most visited: phi in [{pe[i]:.0f}, {pe[i + 1]:.0f}), psi in [{se[j]:.0f}, {se[j + 1]:.0f})")
