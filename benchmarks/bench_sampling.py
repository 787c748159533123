"""Monte Carlo steps per second: torsionkit against the Python loops a user would write.

Run by hand, on a quiet machine::

    python benchmarks/bench_sampling.py

1. A drug-like ligand with hydrogens (salbutamol: 38 atoms, 11 rotatable
   bonds by RDKit's non-strict count), the RDKit loop: pick a rotatable
   torsion, ``SetDihedralDeg`` to the current value plus a uniform angle,
   MMFF94 ``CalcEnergy``, Metropolis (undo on rejection). torsionkit: the
   same moves on the same molecule with its built-in steric model
   (``ForceField.steric``; torsionkit has no MMFF94, so the energy models
   differ, while the work per step, every pair across the moving boundary,
   is of the same order).
2. The capped peptide (data/peptide.pdb, 140 atoms) under amber14 (no cutoff):
   the OpenMM loop: numpy torsion move, ``context.setPositions`` +
   ``getState(getEnergy=True)``, Metropolis, on the Reference and CPU
   platforms; torsionkit: ``MonteCarlo`` with ``ForceField.from_openmm`` of
   the same System, whose energies match OpenMM's.

Compile time is kept out (each sampler runs once first). Rates are best of
three; ratios have one decimal, so a goal is not met by rounding.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import mdtraj as md
import numpy as np

import torsionkit as tk

from _timing import DATA, best_time

KT = tk.sampling.BOLTZMANN * 300.0


def best_rate(fn, n_steps: int, repeats: int = 3) -> float:
    """Steps per second of ``fn(n_steps)``, after a short warm-up ``fn(100)``."""
    fn(min(n_steps, 100))
    return 1.0 / best_time(lambda: fn(n_steps), repeats, warmup=False) * n_steps


def rdkit_loop(path: Path):
    from rdkit import Chem
    from rdkit.Chem import rdForceFieldHelpers as ffh
    from rdkit.Chem import rdMolTransforms
    from rdkit.Chem.Lipinski import RotatableBondSmarts

    mol = Chem.MolFromMolFile(str(path), removeHs=False)
    props = ffh.MMFFGetMoleculeProperties(mol)
    field = ffh.MMFFGetMoleculeForceField(mol, props)
    conf = mol.GetConformer()
    quartets = []
    for j, k in mol.GetSubstructMatches(RotatableBondSmarts):
        i = next(a.GetIdx() for a in mol.GetAtomWithIdx(j).GetNeighbors() if a.GetIdx() != k)
        l = next(a.GetIdx() for a in mol.GetAtomWithIdx(k).GetNeighbors() if a.GetIdx() != j)  # noqa: E741
        quartets.append((i, j, k, l))

    def run(n):
        rng = np.random.default_rng(0)
        energy = field.CalcEnergy()
        for _ in range(n):
            q = quartets[rng.integers(len(quartets))]
            old = rdMolTransforms.GetDihedralDeg(conf, *q)
            rdMolTransforms.SetDihedralDeg(conf, *q, old + rng.uniform(-30.0, 30.0))
            new = field.CalcEnergy(list(conf.GetPositions().ravel()))
            if new <= energy or rng.random() < np.exp(-(new - energy) / (KT / 4.184)):
                energy = new
            else:
                rdMolTransforms.SetDihedralDeg(conf, *q, old)

    return run, mol.GetNumAtoms(), len(quartets)


def openmm_loop(platform_name: str, traj, system, mol):
    import openmm
    from openmm import unit

    integrator = openmm.VerletIntegrator(0.001)
    platform = openmm.Platform.getPlatformByName(platform_name)
    context = openmm.Context(system, integrator, platform)
    ts = mol.rotatable_torsions(exclude_amides=True, move="smaller")

    def run(n):
        rng = np.random.default_rng(0)
        xyz = traj.xyz[0].astype(np.float64)
        context.setPositions(xyz * unit.nanometer)
        energy = context.getState(getEnergy=True).getPotentialEnergy()._value
        for _ in range(n):
            t = int(rng.integers(len(ts)))
            trial = xyz.copy()
            j, k = ts.quartets[t, 1], ts.quartets[t, 2]
            axis = trial[k] - trial[j]
            theta = ts.signs[t] * rng.uniform(-np.pi / 6, np.pi / 6)
            atoms = ts.moving_atoms(t)
            trial[atoms] = tk.rotate_about_axis(trial[atoms], trial[j], axis, np.rad2deg(theta))
            context.setPositions(trial * unit.nanometer)
            new = context.getState(getEnergy=True).getPotentialEnergy()._value
            if new <= energy or rng.random() < np.exp(-(new - energy) / KT):
                xyz, energy = trial, new

    return run, len(ts)


def torsionkit_run(mol, ff, traj):
    mc = tk.MonteCarlo(mol, ff, temperature=300.0, step=30.0, seed=0)

    def run(n):
        mc.run(traj, n, stride=max(n, 1), progress=False)

    return run


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ligand", default="salbutamol")
    parser.add_argument("--steps", type=int, default=20_000, help="torsionkit steps")
    parser.add_argument("--peer-steps", type=int, default=2_000, help="peer loop steps")
    args = parser.parse_args()

    rows = []
    sdf = DATA / "ligands" / f"{args.ligand}.sdf"
    rd_run, n_atoms, n_rot = rdkit_loop(sdf)
    lig = md.load(str(DATA / "ligands" / f"{args.ligand}.pdb"))
    lig_mol = tk.Molecule.from_trajectory(lig)
    peer = best_rate(rd_run, args.peer_steps)
    ours = best_rate(torsionkit_run(lig_mol, tk.ForceField.steric(lig_mol), lig), args.steps)
    rows.append((f"{args.ligand} ({n_atoms} atoms, {n_rot} rot.)", "RDKit MMFF94 loop", peer, ours))

    from openmm import app

    pep = md.load(str(DATA / "peptide.pdb"))
    pdb = app.PDBFile(str(DATA / "peptide.pdb"))
    system = app.ForceField("amber14-all.xml").createSystem(
        pdb.topology, nonbondedMethod=app.NoCutoff
    )
    mol = tk.Molecule.from_trajectory(pep)
    ff = tk.ForceField.from_openmm(system)
    ours = best_rate(torsionkit_run(mol, ff, pep), args.steps)
    for platform in ("Reference", "CPU"):
        run, n_t = openmm_loop(platform, pep, system, mol)
        peer = best_rate(run, args.peer_steps)
        rows.append((f"peptide ({pep.n_atoms} atoms, {n_t} rot.)", f"OpenMM {platform} loop",
                     peer, ours))  # fmt: skip

    print(f"{'input':>30} {'peer':>22} {'peer steps/s':>13} {'tk steps/s':>11} {'ratio':>7}")
    for label, peer_name, peer, ours in rows:
        print(f"{label:>30} {peer_name:>22} {peer:13.0f} {ours:11.0f} {ours / peer:6.1f}x")


if __name__ == "__main__":
    main()
