"""Dihedral scans of the capped alanine dipeptide: torsionkit against RDKit.

Run by hand, on a quiet machine::

    python benchmarks/bench_scan.py

1. A rigid 24 x 24 phi/psi scan (15 degrees, 576 grid points) with
   :func:`torsionkit.scan`, the whole public call (grid, torsion moves,
   energies, the output Trajectory), against the loop an RDKit user writes:
   ``SetDihedralDeg`` for phi and psi, then MMFF94 ``CalcEnergy``, per point.
   torsionkit runs with its built-in steric model and with amber14 imported
   from OpenMM (LJ + Coulomb + torsions over all pairs, the work of MMFF's
   nonbonded and torsion terms).
2. The relaxed scan (all other rotatable torsions optimised, wavefront
   propagation), reported as the cost per grid point and per relaxation, next
   to RDKit's constrained MMFF minimisation of one grid point (Cartesian, a
   different job shown for scale).

The RDKit molecule is built from the same atoms, in the same order, with the
same coordinates and the bond graph torsionkit uses (C=O set double).
Compile time is kept out (every path runs once before timing); each entry is
the best of several repeats.
"""

from __future__ import annotations

import argparse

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
    args = parser.parse_args()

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
    print(f"{'method':<44} {'total (ms)':>11} {'per point (us)':>15} {'vs RDKit':>9}")
    for name, t in rows:
        print(f"{name:<44} {t * 1e3:>11.2f} {t / 576 * 1e6:>15.1f} {t_rd / t:>8.1f}x")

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


if __name__ == "__main__":
    main()
