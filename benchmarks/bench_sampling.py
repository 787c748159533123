"""Monte Carlo steps per second: torsionkit against the Python loops a user would write.

Run by hand, on a quiet machine::

    python benchmarks/bench_sampling.py      # [--ligand atorvastatin] [--steps 20000]

One thread on every side (numba's and RDKit's).

1. The largest bundled ligand (atorvastatin, 76 atoms with hydrogens, read
   from its SDF with ``removeHs=False``) under MMFF94 on both sides. The RDKit
   loop: pick one of torsionkit's rotatable torsions, ``SetDihedralDeg`` to
   the current value plus a uniform angle in [-30, 30] degrees, MMFF94
   ``CalcEnergy``, Metropolis (undo on rejection). torsionkit:
   ``tk.MonteCarlo(molecule, tk.ForceField.mmff94(rdmol)).run(...)``, the same
   moves. Before timing, the two energies are checked to be the same: over
   random torsion moves, torsionkit's energy differences equal RDKit's
   ``CalcEnergy`` differences to 1e-6 relative (RDKit's bond, angle,
   stretch-bend and out-of-plane terms are constant under rigid torsion turns,
   and torsionkit leaves them out). Besides the wall-clock rates, each loop's
   CPU time per step (this thread's) and their ratio are printed: on a shared
   machine they depend much less on the neighbours than the wall clock.
2. The capped peptide (data/peptide.pdb, 140 atoms) under amber14 (no cutoff):
   the OpenMM loop: numpy torsion move, ``context.setPositions`` +
   ``getState(getEnergy=True)``, Metropolis, on the Reference and CPU
   platforms; torsionkit: ``MonteCarlo`` with ``ForceField.from_openmm`` of
   the same System, whose energies match OpenMM's.

3. Independent chains (``MonteCarlo.run(..., n_chains=k)``, one compiled
   parallel loop over the chains) on the dipeptide and salbutamol, steric
   model: aggregate steps/s of k chains (k x steps / wall time) against one
   chain, printed as a ratio (goal >= 1.8x for k = 2 on 2 cores). Only this
   part: ``python benchmarks/bench_sampling.py --only-chains``.

Compile time is kept out (each sampler runs once first). Rates are best of
three; ratios have one decimal, so a goal is not met by rounding.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import mdtraj as md
import numba
import numpy as np

import torsionkit as tk
from torsionkit.constants import KCAL_TO_KJ

from _timing import DATA, best_time

KT = tk.sampling.BOLTZMANN * 300.0


def best_rate(fn, n_steps: int, repeats: int = 3) -> float:
    """Steps per second of ``fn(n_steps)``, after a short warm-up ``fn(100)``."""
    fn(min(n_steps, 100))
    return 1.0 / best_time(lambda: fn(n_steps), repeats, warmup=False) * n_steps


def cpu_per_step(fn, n_steps: int, repeats: int = 3) -> float:
    """Best CPU time of this thread per step of ``fn(n_steps)``, in microseconds.

    On a shared machine the wall-clock rates of both sides depend on how the
    scheduler shared the cores during each run; the thread's CPU time much less.
    """
    best = float("inf")
    for _ in range(repeats):
        start = time.thread_time()
        fn(n_steps)
        best = min(best, time.thread_time() - start)
    return best / n_steps * 1e6


def read_ligand(path: Path):
    """RDKit Mol (hydrogens kept), torsionkit trajectory and Molecule of one SDF."""
    from rdkit import Chem

    rdmol = Chem.MolFromMolFile(str(path), removeHs=False)
    traj, mol = tk.from_rdkit(rdmol)
    return rdmol, traj, mol


def rdkit_field(rdmol):
    from rdkit import Chem
    from rdkit.Chem import rdForceFieldHelpers as ffh

    rdmol = Chem.Mol(rdmol)
    props = ffh.MMFFGetMoleculeProperties(rdmol)
    return rdmol, ffh.MMFFGetMoleculeForceField(rdmol, props)


def check_same_energy(rdmol, ff, ts, n_moves: int = 200, seed: int = 1) -> float:
    """Largest relative gap between torsionkit's and RDKit's energy changes over random moves.

    Each move turns one of `ts`'s torsions in RDKit's conformer (``SetDihedralDeg``);
    the same coordinates go to both energy functions. Raises AssertionError
    above 1e-6 relative (to the spread of RDKit's energies, at least 1 kcal/mol).
    """
    from rdkit.Chem import rdMolTransforms

    rdmol, field = rdkit_field(rdmol)
    conf = rdmol.GetConformer()
    rng = np.random.default_rng(seed)
    frames, rd = [], []
    for _ in range(n_moves):
        q = [int(a) for a in ts.quartets[rng.integers(len(ts))]]
        old = rdMolTransforms.GetDihedralDeg(conf, *q)
        rdMolTransforms.SetDihedralDeg(conf, *q, old + rng.uniform(-180.0, 180.0))
        xyz = conf.GetPositions()
        frames.append(xyz / 10.0)
        rd.append(field.CalcEnergy(list(xyz.ravel())))
    rd = np.array(rd)
    ours = ff.energy(np.array(frames)) / KCAL_TO_KJ
    d_rd, d_tk = rd - rd[0], ours - ours[0]
    scale = max(float(np.ptp(rd)), 1.0)
    gap = float(np.max(np.abs(d_rd - d_tk))) / scale
    assert gap <= 1e-6, f"torsionkit and RDKit MMFF94 energy changes differ by {gap:.2e} relative"
    return gap


def rdkit_loop(rdmol, ts):
    """RDKit's MMFF torsion Monte Carlo over the quartets of `ts`, as a user writes it."""
    from rdkit.Chem import rdMolTransforms

    rdmol, field = rdkit_field(rdmol)
    conf = rdmol.GetConformer()
    quartets = [tuple(int(a) for a in q) for q in ts.quartets]

    def run(n):
        rng = np.random.default_rng(0)
        energy = field.CalcEnergy()
        for _ in range(n):
            q = quartets[rng.integers(len(quartets))]
            old = rdMolTransforms.GetDihedralDeg(conf, *q)
            rdMolTransforms.SetDihedralDeg(conf, *q, old + rng.uniform(-30.0, 30.0))
            # With no argument, CalcEnergy reads the field's own copy of the
            # positions, which SetDihedralDeg does not update: pass them.
            new = field.CalcEnergy(list(conf.GetPositions().ravel()))
            if new <= energy or rng.random() < np.exp(-(new - energy) / (KT / KCAL_TO_KJ)):
                energy = new
            else:
                rdMolTransforms.SetDihedralDeg(conf, *q, old)

    return run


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


def chains_run(mol, ff, traj, k: int):
    mc = tk.MonteCarlo(mol, ff, temperature=300.0, step=30.0, seed=0)

    def run(n):
        mc.run(traj, n, stride=max(n, 1), progress=False, n_chains=k)

    return run


def chains_rows(n_steps: int, k: int, repeats: int) -> None:
    """One chain against k chains at once: aggregate steps/s and their ratio.

    The two are timed in turn, `repeats` times: on this machine the same run's
    rate wanders by up to +-25% from one second to the next (the same seed,
    nothing else running), so runs timed far apart compare the noise, not the
    code. The ratio of the best rates is the headline; the median of the
    paired ratios (each k-chain run against the one-chain run just before it)
    is printed beside it.
    """
    # cpu/wall of the k-chain call says how many cores it got: on a shared
    # machine (another job on a core) it is ~1, and no ratio above 1 is possible.
    print(f"{'input':>30} {'1 chain steps/s':>16} {f'{k} chains steps/s':>18} {'ratio':>7} "
          f"{'median':>7} {'cpu/wall':>9}")  # fmt: skip
    for name in ("dipeptide.pdb", "ligands/salbutamol.pdb"):
        traj = md.load(str(DATA / name))
        mol = tk.Molecule.from_trajectory(traj)
        ff = tk.ForceField.steric(mol)
        one_run, many_run = torsionkit_run(mol, ff, traj), chains_run(mol, ff, traj, k)
        one_run(100), many_run(100)
        ones, manys, cores = [], [], []
        for _ in range(repeats):
            start = time.perf_counter()
            one_run(n_steps)
            ones.append(n_steps / (time.perf_counter() - start))
            wall, cpu = time.perf_counter(), time.process_time()
            many_run(n_steps)
            wall = time.perf_counter() - wall
            manys.append(k * n_steps / wall)
            cores.append((time.process_time() - cpu) / wall)
        one, many = max(ones), max(manys)
        median = float(np.median(np.array(manys) / np.array(ones)))
        label = f"{Path(name).stem} ({traj.n_atoms} atoms)"
        print(
            f"{label:>30} {one:16.0f} {many:18.0f} {many / one:6.2f}x {median:6.2f}x "
            f"{max(cores):9.2f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ligand", default="atorvastatin", help="a data/ligands SDF stem")
    parser.add_argument("--steps", type=int, default=20_000, help="torsionkit steps")
    parser.add_argument("--peer-steps", type=int, default=2_000, help="peer loop steps")
    parser.add_argument("--chains", type=int, default=2, metavar="K", help="chains (0: skip)")
    parser.add_argument("--chain-steps", type=int, default=200_000, help="steps per chain")
    parser.add_argument(
        "--chain-repeats", type=int, default=7, help="timings of each side, in turn"
    )
    parser.add_argument("--only-chains", action="store_true", help="only the chains part")
    args = parser.parse_args()
    if args.chains > 1:
        chains_rows(args.chain_steps, args.chains, args.chain_repeats)
    if args.only_chains:
        return

    numba.set_num_threads(1)
    rows = []
    rdmol, lig, lig_mol = read_ligand(DATA / "ligands" / f"{args.ligand}.sdf")
    ts = lig_mol.rotatable_torsions(exclude_amides=True, move="smaller")
    ff = tk.ForceField.mmff94(rdmol)
    gap = check_same_energy(rdmol, ff, ts)
    print(f"{args.ligand}: MMFF94 energy changes, torsionkit vs RDKit CalcEnergy over 200 random "
          f"moves: max gap {gap:.1e} relative (asserted <= 1e-6)")  # fmt: skip
    peer_loop, our_run = rdkit_loop(rdmol, ts), torsionkit_run(lig_mol, ff, lig)
    peer = best_rate(peer_loop, args.peer_steps)
    ours = best_rate(our_run, args.steps)
    label = f"{args.ligand} ({lig.n_atoms} atoms, {len(ts)} rot.)"
    rows.append((label, "RDKit MMFF94 loop", peer, ours))
    peer_cpu = cpu_per_step(peer_loop, args.peer_steps)
    our_cpu = cpu_per_step(our_run, args.steps)
    print(f"{args.ligand}: CPU time per step (one thread), RDKit MMFF94 loop {peer_cpu:.1f} us, "
          f"torsionkit {our_cpu:.2f} us: {peer_cpu / our_cpu:.1f}x")  # fmt: skip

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
