"""Rotate atoms about an axis and measure dihedrals: the core geometry API.

Run from anywhere: ``python examples/rotate_and_measure.py``.
"""

from pathlib import Path

import mdtraj as md
import numpy as np

import torsionkit as tk

DATA = Path(__file__).resolve().parents[1] / "data"

# Murray's matrix for a quarter turn about the z-axis through (1, 0, 0).
matrix = tk.rotation_matrix(point=[1.0, 0.0, 0.0], direction=[0.0, 0.0, 1.0], angle=90.0)
print("rotation matrix:\n", np.round(matrix, 6))
print("origin goes to", np.round(tk.rotate_point([0, 0, 0], [1, 0, 0], [0, 0, 1], 90.0), 6))

# Backbone dihedrals of a real protein trajectory, in degrees, against mdtraj's.
traj = md.load(DATA / "protein.xtc", top=DATA / "protein.pdb")
phi_atoms, phi_mdtraj = md.compute_phi(traj)
phi = tk.compute_dihedrals(traj, phi_atoms)
print(f"{traj.n_frames} frames, {phi.shape[1]} phi angles; first frame, first five:")
print(np.round(phi[0, :5], 2))
worst = np.max(np.abs((phi - np.rad2deg(phi_mdtraj) + 180) % 360 - 180))
print(f"largest difference from mdtraj: {worst:.2e} degrees")

# Turn the whole protein half a turn about its principal-looking axis through its centre.
centre = traj.xyz[0].mean(axis=0)
turned = tk.rotate_about_axis(traj[0], centre, [1.0, 1.0, 0.0], 180.0)
same = np.allclose(md.rmsd(turned, traj[0]), 0.0, atol=1e-5)
print("rigid rotation keeps the structure (RMSD after superposition ~ 0):", same)
