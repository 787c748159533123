"""Dihedral scans of the capped alanine dipeptide: torsionkit against RDKit.

Run by hand, on a quiet machine::

    python benchmarks/bench_scan.py                 # [--repeats 5] [--only-rigid|--only-peptide]

1. A rigid 24 x 24 phi/psi scan (15 degrees, 576 grid points) with
   :func:`torsionkit.scan`, the whole public call (grid, torsion moves,
   energies, the output Trajectory), against the loop an RDKit user writes:
   ``SetDihedralDeg`` for phi and psi, then MMFF94 ``CalcEnergy``, per point.
   torsionkit runs with its built-in steric model and with amber14 imported
   from OpenMM (LJ + Coulomb + torsions over all pairs, the work of MMFF's
   nonbonded and torsion terms).
   And torsionkit with MMFF94 itself (``ForceField.mmff94`` of the same RDKit
   molecule), whose energies the test suite holds to RDKit's.
2. The relaxed scan (all other rotatable torsions optimised, wavefront
   propagation), reported as the cost per grid point and per relaxation, next
   to RDKit's constrained MMFF minimisation of one grid point (Cartesian, a
   different job shown for scale).
3. Issue 15's case: a relaxed 12-point (30 degree) scan of phi of GLY7 in the
   140-atom peptide (data/peptide.pdb), 42 other torsions relaxed, steric and
   amber14, with the wall and CPU time of the call, and the loop a user
   would otherwise write: per grid point, set phi, restrain it
   (CustomTorsionForce, 10^4 kJ/mol/rad^2) and minimise with OpenMM's
   LocalEnergyMinimizer (amber14, no cutoff, Reference platform). That is a
   Cartesian minimisation (bonds and angles move too) from one start per
   point, a different job: its energies are not comparable, only its cost.

The RDKit molecule is built from the same atoms, in the same order, with the
same coordinates and the bond graph torsionkit uses (C=O set double).
Compile time is kept out (every path runs once before timing); each entry is
the best of several repeats.
"""

from __future__ import annotations

import argparse
import time

import mdtraj as md
import numba
import numpy as np
from rdkit import Chem
from rdkit.Chem import rdForceFieldHelpers, rdMolTransforms

import torsionkit as tk

from _timing import DATA, best_time


def rdkit_molecule(traj: md.Trajectory, mol: tk.Molecule) -> Chem.Mol:
    rw = Chem.RWMol()
    for atom in traj.topology.atoms:
        rw.AddAtom(Chem.Atom(atom.element.symbol))
    for a, b in mol.bonds:
        rw.AddBond(int(a), int(b), Chem.BondType.SINGLE)
    for atom in traj.topology.atoms:
        if atom.element.symbol == "O":
            carbon = int(mol.neighbors(atom.index)[0])
            rw.GetBondBetweenAtoms(atom.index, carbon).SetBondType(Chem.BondType.DOUBLE)
    m = rw.GetMol()
    Chem.SanitizeMol(m)
    conf = Chem.Conformer(m.GetNumAtoms())
    for i, xyz in enumerate(traj.xyz[0] * 10.0):  # nm -> Angstrom
        conf.SetAtomPosition(i, xyz.astype(float).tolist())
    m.AddConformer(conf, assignId=True)
    return m


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--only-peptide", action="store_true", help="run only the peptide's relaxed scan (3.)"
    )
    parser.add_argument("--only-rigid", action="store_true", help="run only the rigid scans (1.)")
    args = parser.parse_args()
    if args.only_peptide:
        peptide_relaxed(min(args.repeats, 2))
        return

    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    phi, psi = mol.named_torsions("phi"), mol.named_torsions("psi")
    steric = tk.ForceField.steric(mol)
    amber = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    axes = np.arange(-165.0, 181.0, 15.0)

    rd = rdkit_molecule(traj, mol)
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(rd)
    mmff = rdForceFieldHelpers.MMFFGetMoleculeForceField(rd, props)
    conf = rd.GetConformer()
    qphi = [int(a) for a in phi.quartets[0]]
    qpsi = [int(a) for a in psi.quartets[0]]

    def rdkit_rigid():
        energies = np.empty(axes.size * axes.size)
        n = 0
        for a in axes:
            for b in axes:
                rdMolTransforms.SetDihedralDeg(conf, *qphi, float(a))
                rdMolTransforms.SetDihedralDeg(conf, *qpsi, float(b))
                energies[n] = mmff.CalcEnergy(conf.GetPositions().ravel().tolist())
                n += 1
        return energies

    def tk_rigid(ff):
        return lambda: tk.scan(traj, [phi, psi], spacing=15, forcefield=ff, molecule=mol)

    print(f"dipeptide ACE-ALA-NME, {traj.n_atoms} atoms; numba threads: {numba.get_num_threads()}")
    print()
    print("Rigid 24 x 24 phi/psi scan (576 points), best of", args.repeats)
    t_rd = best_time(rdkit_rigid, args.repeats)
    rows = [("RDKit SetDihedralDeg + MMFF94 CalcEnergy", t_rd)]
    rows.append(("torsionkit.scan, steric", best_time(tk_rigid(steric), args.repeats)))
    rows.append(("torsionkit.scan, amber14", best_time(tk_rigid(amber), args.repeats)))
    mmff94 = tk.ForceField.mmff94(rd)
    rows.append(("torsionkit.scan, MMFF94", best_time(tk_rigid(mmff94), args.repeats)))
    print(f"{'method':<44} {'total (ms)':>11} {'per point (us)':>15} {'vs RDKit':>9}")
    for name, t in rows:
        print(f"{name:<44} {t * 1e3:>11.2f} {t / 576 * 1e6:>15.1f} {t_rd / t:>8.1f}x")
    if args.only_rigid:
        return

    print()
    print("Relaxed 24 x 24 phi/psi scan (methyl rotors optimised, wavefront), best of 3")
    print(
        f"{'method':<44} {'total (s)':>10} {'per point (ms)':>15} "
        f"{'relaxations':>12} {'per relax. (us)':>16}"
    )
    for name, ff in (("steric", steric), ("amber14", amber)):
        results = []

        def relaxed(ff=ff, results=results):
            results.append(
                tk.scan(traj, [phi, psi], spacing=15, forcefield=ff, molecule=mol, relax=True)
            )

        t = best_time(relaxed, 3)
        n_relax = results[-1].info["n_relaxations"]
        print(
            f"{'torsionkit.scan relax=True, ' + name:<44} {t:>10.3f} {t / 576 * 1e3:>15.3f} "
            f"{n_relax:>12d} {t / n_relax * 1e6:>16.1f}"
        )

    def rdkit_relaxed_point():
        rdMolTransforms.SetDihedralDeg(conf, *qphi, -75.0)
        rdMolTransforms.SetDihedralDeg(conf, *qpsi, 60.0)
        field = rdForceFieldHelpers.MMFFGetMoleculeForceField(rd, props)
        field.MMFFAddTorsionConstraint(*qphi, False, -75.0, -75.0, 1e4)
        field.MMFFAddTorsionConstraint(*qpsi, False, 60.0, 60.0, 1e4)
        field.Minimize(maxIts=500)

    t = best_time(rdkit_relaxed_point, args.repeats)
    print(f"{'RDKit MMFF constrained Minimize, 1 point':<44} {'':>10} {t * 1e3:>15.3f}")
    print()
    peptide_relaxed(args.repeats)


def openmm_restrained_loop(traj, quartet, angles_deg):
    """Per angle: set the torsion, restrain it, minimise (OpenMM, amber14): the user's loop."""
    import openmm
    from openmm import app, unit

    field = app.ForceField("amber14-all.xml")
    system = field.createSystem(traj.topology.to_openmm(), nonbondedMethod=app.NoCutoff)
    restraint = openmm.CustomTorsionForce(
        "0.5*k*min(dtheta, 2*pi-dtheta)^2; dtheta = abs(theta-theta0); pi = 3.141592653589793"
    )
    restraint.addGlobalParameter("k", 1e4)
    restraint.addGlobalParameter("theta0", 0.0)
    restraint.addTorsion(*[int(a) for a in quartet], [])
    system.addForce(restraint)
    integrator = openmm.VerletIntegrator(0.001)
    platform = openmm.Platform.getPlatformByName("Reference")
    context = openmm.Context(system, integrator, platform)

    def run():
        energies = []
        for angle in angles_deg:
            frame = tk.set_dihedral(traj, quartet, float(angle))
            context.setPositions(frame.xyz[0].astype(float) * unit.nanometer)
            context.setParameter("theta0", np.deg2rad(angle))
            openmm.LocalEnergyMinimizer.minimize(context)
            state = context.getState(getEnergy=True)
            energies.append(state.getPotentialEnergy().value_in_unit(unit.kilojoule_per_mole))
        return energies

    return run


def peptide_relaxed(repeats: int) -> None:
    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    phi = mol.named_torsions("phi")[5]
    quartet = [int(a) for a in phi.quartets[0]]
    steric = tk.ForceField.steric(mol)
    amber = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml")
    print(
        f"Relaxed 12-point phi scan ({phi.labels[0]}, 30 degrees) of the {traj.n_atoms}-atom "
        f"peptide, best of {repeats}; numba threads: {numba.get_num_threads()}"
    )
    print(
        f"{'method':<44} {'wall (s)':>9} {'cpu (s)':>8} {'relaxations':>12} "
        f"{'evaluations':>12} {'mean E (kJ/mol)':>16}"
    )
    walls = {}
    for name, ff in (("steric", steric), ("amber14", amber)):
        # compile and warm up on a 2-point scan
        tk.scan(traj, phi, spacing=180, forcefield=ff, molecule=mol, relax=True, n_sweeps=1)
        best = (float("inf"), 0.0, None)
        for _ in range(repeats):
            wall, cpu = time.perf_counter(), time.process_time()
            res = tk.scan(traj, phi, spacing=30, forcefield=ff, molecule=mol, relax=True)
            wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
            if wall < best[0]:
                best = (wall, cpu, res)
        wall, cpu, res = best
        walls[name] = wall
        print(
            f"{'torsionkit.scan relax=True, ' + name:<44} {wall:>9.2f} {cpu:>8.2f} "
            f"{res.info['n_relaxations']:>12d} {res.info.get('n_evaluations', 0):>12d} "
            f"{res.energies.mean():>16.2f}"
        )
    angles = np.arange(-150.0, 181.0, 30.0)
    loop = openmm_restrained_loop(traj, quartet, angles)
    loop()
    wall, cpu = float("inf"), 0.0
    for _ in range(repeats):
        w, c = time.perf_counter(), time.process_time()
        energies = loop()
        w, c = time.perf_counter() - w, time.process_time() - c
        if w < wall:
            wall, cpu = w, c
    print(
        f"{'OpenMM restrained minimisation x 12, amber14':<44} {wall:>9.2f} {cpu:>8.2f} "
        f"{12:>12d} {'':>12} {np.mean(energies):>16.2f}"
    )
    print(f"OpenMM loop / torsionkit amber14 (wall): {wall / walls['amber14']:.1f}x")


if __name__ == "__main__":
    main()
