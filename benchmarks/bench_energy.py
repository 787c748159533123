"""Energy of a torsion move and full energies: torsionkit against OpenMM; cell-list scaling.

Run by hand, on a quiet machine::

    python benchmarks/bench_energy.py

Table 1: on the capped peptide (amber14, no cutoff) and on the AdK protein
(amber14, CutoffNonPeriodic 1.0 nm, reaction field), the change of energy of
one torsion move — ``kernels.energy.delta_energy_into`` — and one step of
``MonteCarlo.run`` (one-torsion moves, 30 degrees, 300 K: the turn, the change
of energy as the loop computes it, with its pair cache and the bonded terms
crossing each torsion when there is no cutoff, and the Metropolis test)
against what an OpenMM user does for the same conformer, ``setPositions`` +
``getState(getEnergy=True)``, on the Reference and CPU platforms; and the
full energy, torsionkit's ``total_energy`` against the same OpenMM call. The
deltas and OpenMM see the same conformers.

Table 2: the AdK protein (or the peptide, for 1e3) replicated on a grid, UFF
steric model with a 1.0 nm cutoff: full energy with the cell list, and the
change of energy of one fixed torsion move of the first copy (the same moving
atoms at every size).

Compile time is kept out: each kernel runs once before timing. Each entry is
the best of several repeats.
"""

from __future__ import annotations

import argparse

import mdtraj as md
import numpy as np
import openmm
from numba import njit
from openmm import app, unit

import torsionkit as tk
from torsionkit.kernels import dihedral as kdihedral
from torsionkit.kernels.energy import total as kenergy

from _timing import DATA, best_time


@njit(cache=True)
def many_deltas(params, frame, moving, offsets, new_xyz, mask):
    """Each proposal's change of energy from compiled code; one work space serves every call."""
    work = kenergy.delta_workspace(params, frame.shape[0])
    total = 0.0
    for p in range(offsets.shape[0] - 1):
        atoms = moving[offsets[p] : offsets[p + 1]]
        new = new_xyz[offsets[p] : offsets[p + 1]]
        for a in atoms:
            mask[a] = 1
        total += kenergy.delta_energy_into(params, frame, atoms, mask, new, work)
        for a in atoms:
            mask[a] = 0
    return total


@njit(cache=True)
def many_totals(params, frames):
    total = 0.0
    for f in range(frames.shape[0]):
        total += kenergy.total_energy(params, frames[f])
    return total


def proposals(traj, n, seed):
    """n single-torsion proposals from the first frame: (moving, new positions, conformer, t)."""
    mol = tk.Molecule.from_trajectory(traj)
    ts = mol.rotatable_torsions(move="smaller")
    rng = np.random.default_rng(seed)
    frame = traj.xyz[0].astype(np.float64)
    out = []
    for _ in range(n):
        t = int(rng.integers(len(ts)))
        moving = ts.moving_atoms(t)
        after = frame.copy()
        kdihedral.torsion_moves(
            after, ts.quartets[t : t + 1], moving, np.array([0, moving.size]),
            ts.signs[t : t + 1], np.array([rng.uniform(-np.pi, np.pi)]), True,
        )  # fmt: skip
        out.append((moving, after[moving].copy(), after, t))
    return frame, out


def openmm_table(repeats: int) -> None:
    print("One torsion move's change of energy, and the full energy (ms per conformer)")
    header = (
        f"{'system':>22} {'atoms':>6} {'moving':>7} {'tk delta':>9} {'MC step':>9} "
        f"{'tk full':>9} {'OMM Ref':>9} {'OMM CPU':>9} {'Ref/delta':>10} {'CPU/delta':>10} "
        f"{'CPU/step':>9} {'CPU/full':>9}"
    )
    print(header)
    cases = [
        ("peptide, no cutoff", "peptide.pdb", None),
        ("AdK, cutoff 1.0 nm", "protein.pdb", 1.0),
    ]
    for label, name, cutoff in cases:
        traj = md.load(DATA / name)
        pdb = app.PDBFile(str(DATA / name))
        kwargs = {"nonbondedMethod": app.NoCutoff}
        if cutoff is not None:
            kwargs = {
                "nonbondedMethod": app.CutoffNonPeriodic,
                "nonbondedCutoff": cutoff * unit.nanometer,
            }
        system = app.ForceField("amber14-all.xml").createSystem(pdb.topology, **kwargs)
        ff = tk.ForceField.from_openmm(system)
        params = ff.kernel_params()
        frame, props = proposals(traj, 20, seed=0)
        mask = np.zeros(traj.n_atoms, dtype=np.uint8)

        moving_flat = np.concatenate([p[0] for p in props])
        offsets = np.concatenate([[0], np.cumsum([p[0].size for p in props])]).astype(np.int64)
        new_flat = np.concatenate([p[1] for p in props])
        frames = np.array([p[2] for p in props])

        def tk_delta(args=(params, frame, moving_flat, offsets, new_flat, mask)):
            many_deltas(*args)

        mol = tk.Molecule.from_trajectory(traj)
        mc = tk.MonteCarlo(mol, ff, temperature=300.0, step=30.0, seed=0)
        n_steps = 5000 if cutoff is None else 200

        def tk_step(mc=mc, traj=traj, n=n_steps):
            mc.run(traj, n, stride=n, progress=False)

        def tk_full(params=params, frames=frames):
            many_totals(params, frames)

        t_delta = best_time(tk_delta, repeats) / len(props)
        t_step = best_time(tk_step, repeats) / n_steps
        t_full = best_time(tk_full, repeats) / len(props)
        omm = {}
        for platform in ("Reference", "CPU"):
            ctx = openmm.Context(
                system, openmm.VerletIntegrator(1.0), openmm.Platform.getPlatformByName(platform)
            )

            def omm_energy(ctx=ctx, props=props):
                for _, _, after, _ in props:
                    ctx.setPositions(after)
                    ctx.getState(getEnergy=True).getPotentialEnergy()

            omm[platform] = best_time(omm_energy, max(1, repeats // 2)) / len(props)
            del ctx
        moving_mean = np.mean([p[0].size for p in props])
        print(
            f"{label:>22} {traj.n_atoms:>6} {moving_mean:>7.0f} {1e3 * t_delta:>9.4f} "
            f"{1e3 * t_step:>9.4f} {1e3 * t_full:>9.3f} {1e3 * omm['Reference']:>9.3f} "
            f"{1e3 * omm['CPU']:>9.3f} {omm['Reference'] / t_delta:>9.0f}x "
            f"{omm['CPU'] / t_delta:>9.0f}x {omm['CPU'] / t_step:>8.0f}x "
            f"{omm['CPU'] / t_full:>8.1f}x"
        )


def replicate(traj, copies):
    """`copies` translated copies of traj's first frame on a cubic grid, with bonds."""
    side = int(np.ceil(copies ** (1 / 3)))
    xyz0 = traj.xyz[0].astype(np.float64)
    span = np.ptp(xyz0, axis=0).max() + 1.5
    shifts = np.array(
        [(i, j, k) for i in range(side) for j in range(side) for k in range(side)][:copies]
    )
    xyz = np.concatenate([xyz0 + span * s for s in shifts])
    mol = tk.Molecule.from_trajectory(traj)
    n = traj.n_atoms
    bonds = np.concatenate([mol.bonds + c * n for c in range(copies)])

    class Replicated:  # what ForceField.steric reads
        pass

    top = traj.topology
    rep = Replicated()
    rep.topology = _repeat_topology(top, copies)
    rep.bonds = bonds
    rep.n_atoms = n * copies
    return rep, xyz, mol


def _repeat_topology(top, copies):
    out = md.Topology()
    for _ in range(copies):
        out = out.join(top)
    return out


def scaling_table(repeats: int) -> None:
    print()
    print("Cell list (UFF steric, cutoff 1.0 nm): full energy and one move's change (ms)")
    print(f"{'atoms':>8} {'moving':>7} {'full':>10} {'full/atom (ns)':>15} {'delta':>9}")
    peptide = md.load(DATA / "peptide.pdb")
    protein = md.load(DATA / "protein.pdb")
    for traj, copies in ((peptide, 8), (protein, 3), (protein, 30)):
        rep, xyz, mol = replicate(traj, copies)
        ff = tk.ForceField.steric(rep, cutoff=1.0)
        params = ff.kernel_params()
        ts = mol.rotatable_torsions(move="smaller")
        t = int(np.argmax([ts.moving_atoms(k).size for k in range(len(ts))]) // 2)
        moving = ts.moving_atoms(t)
        after = xyz.copy()
        kdihedral.torsion_moves(
            after, ts.quartets[t : t + 1], moving, np.array([0, moving.size]),
            ts.signs[t : t + 1], np.array([1.0]), True,
        )  # fmt: skip
        mask = np.zeros(rep.n_atoms, dtype=np.uint8)
        mask[moving] = 1
        new = after[moving].copy()
        reps = max(3, repeats // (1 + copies // 5))
        t_full = best_time(lambda xyz=xyz, p=params: kenergy.total_energy(p, xyz), reps)
        t_delta = best_time(
            lambda xyz=xyz, p=params, m=moving, k=mask, w=new: kenergy.delta_energy(
                p, xyz, m, k, w
            ),
            repeats * 5,
        )
        print(
            f"{rep.n_atoms:>8} {moving.size:>7} {1e3 * t_full:>10.2f} "
            f"{1e9 * t_full / rep.n_atoms:>15.0f} {1e3 * t_delta:>9.4f}"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    openmm_table(args.repeats)
    scaling_table(args.repeats)


if __name__ == "__main__":
    main()
