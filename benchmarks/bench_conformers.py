"""Conformer ensembles: ``tk.conformers`` against RDKit's ETKDG + MMFF, time and quality.

Run by hand, on a quiet machine::

    python benchmarks/bench_conformers.py [--sdf data/cdk2.sdf] [--molecules 10]

For each of the most flexible molecules of the SDF (by RDKit's rotatable bond
count; default data/cdk2.sdf when present, else data/ligands/*.sdf), one thread
on both sides:

- RDKit: ``EmbedMultipleConfs`` (ETKDGv3, randomSeed=42: in RDKit 2026 seed 0
  returns identical conformers) of 30 conformers pruned at 0.5 Angstrom, then
  ``MMFFOptimizeMoleculeConfs``;
- torsionkit: ``tk.conformers(frame, n=30, rmsd=0.05)`` (0.05 nm = 0.5
  Angstrom) from the SDF's structure, with MMFF94 when torsionkit has
  ``ForceField.mmff94``, else with the built-in steric model (said in the output).

Quality, side by side: how many of RDKit's conformers have a torsionkit
conformer within 1.0 Angstrom (heavy atoms, after superposition, least over
the molecule's symmetries; "cover"), the same the other way round ("back":
how many of torsionkit's have an RDKit one within 1.0 Angstrom, RDKit's
coverage of torsionkit's set), and the lowest MMFF94 energy each set reaches
after an RDKit MMFF minimisation of its conformers (so both are minimised by
the same code). torsionkit's time includes its ETKDG ring starts ("rs": how
many; ``ring_starts="auto"`` embeds them for molecules with a flexible
ring). Times are best of ``--repeats`` (torsionkit's first call, which
compiles or loads the kernels, is timed apart and printed). The time ratio
is RDKit's over torsionkit's, wall clock; the CPU-time ratio is printed too
(steadier on a loaded machine).
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from pathlib import Path

import mdtraj as md
import numba
import numpy as np

import torsionkit as tk
from torsionkit.conformers.rmsd import symmetric_rmsd
from torsionkit.conformers.symmetry import automorphisms
from torsionkit.constants import KCAL_TO_KJ

from _timing import DATA, best_time

N_CONFORMERS = 30
PRUNE_NM = 0.05
COVER_ANGSTROM = 1.0


def read_molecules(sdf_paths):
    from rdkit import Chem

    mols = []
    for path in sdf_paths:
        for n, mol in enumerate(Chem.SDMolSupplier(str(path), removeHs=False)):
            if mol is None:
                continue
            if not mol.HasProp("_Name") or not mol.GetProp("_Name").strip():
                mol.SetProp("_Name", f"{Path(path).stem}#{n + 1}")
            if any(a.GetAtomicNum() == 1 for a in mol.GetAtoms()):
                mols.append(mol)
            else:
                mols.append(Chem.AddHs(mol, addCoords=True))
    return mols


def to_torsionkit(rdmol):
    """(frame, molecule, forcefield, label) of an RDKit Mol, by torsionkit's RDKit I/O if any."""
    from rdkit import Chem

    if hasattr(tk, "from_rdkit"):
        traj, mol = tk.from_rdkit(Chem.Mol(rdmol, False, rdmol.GetConformer().GetId()))
        frame = traj[0]
    else:  # before torsionkit reads RDKit molecules: a PDB with CONECT records, same order
        fd, name = tempfile.mkstemp(suffix=".pdb")
        os.close(fd)
        try:
            Path(name).write_text(Chem.MolToPDBBlock(rdmol, flavor=0))
            frame = md.load_pdb(name)
        finally:
            os.unlink(name)
        mol = tk.Molecule.from_trajectory(frame)
    if hasattr(tk.ForceField, "mmff94"):
        return frame, mol, tk.ForceField.mmff94(rdmol), "MMFF94"
    return frame, mol, tk.ForceField.steric(mol), "steric (torsionkit has no MMFF94 yet)"


def rdkit_run(rdmol):
    from rdkit import Chem
    from rdkit.Chem import AllChem

    mol = Chem.Mol(rdmol)
    params = AllChem.ETKDGv3()
    params.randomSeed = 42
    params.pruneRmsThresh = PRUNE_NM * 10.0
    params.numThreads = 1
    AllChem.EmbedMultipleConfs(mol, N_CONFORMERS, params)
    results = AllChem.MMFFOptimizeMoleculeConfs(mol, numThreads=1, maxIters=2000)
    return mol, [e for _, e in results]


def mmff_minimum(rdmol, xyz_nm) -> float:
    """Lowest MMFF94 energy (kJ/mol) after an RDKit MMFF minimisation of each frame."""
    from rdkit import Chem
    from rdkit.Chem import AllChem
    from rdkit.Geometry import Point3D

    mol = Chem.Mol(rdmol)
    mol.RemoveAllConformers()
    for frame in np.asarray(xyz_nm, dtype=np.float64) * 10.0:
        conf = Chem.Conformer(mol.GetNumAtoms())
        for i, (x, y, z) in enumerate(frame.tolist()):
            conf.SetAtomPosition(i, Point3D(x, y, z))
        mol.AddConformer(conf, assignId=True)
    results = AllChem.MMFFOptimizeMoleculeConfs(mol, numThreads=1, maxIters=2000)
    return min(e for _, e in results) * KCAL_TO_KJ


def coverage(molecule, rdkit_xyz_nm, tk_xyz_nm) -> int:
    """RDKit conformers with a torsionkit conformer within COVER_ANGSTROM (symmetric RMSD)."""
    sym = automorphisms(molecule)
    ours = tk_xyz_nm[:, sym.atoms]
    covered = 0
    for frame in rdkit_xyz_nm[:, sym.atoms]:
        if symmetric_rmsd(frame, ours, sym.permutations).min() <= COVER_ANGSTROM / 10.0:
            covered += 1
    return covered


def main() -> None:
    from rdkit.Chem import rdMolDescriptors

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    default = DATA / "cdk2.sdf"
    parser.add_argument("--sdf", nargs="+", type=Path, default=None)
    parser.add_argument("--molecules", type=int, default=10, help="the N most flexible")
    parser.add_argument("--repeats", type=int, default=1)
    args = parser.parse_args()
    ligands = sorted((DATA / "ligands").glob("*.sdf"))
    paths = args.sdf or ([default] if default.exists() else ligands)
    numba.set_num_threads(1)
    mols = read_molecules(paths)
    mols.sort(key=lambda m: -rdMolDescriptors.CalcNumRotatableBonds(m))
    mols = mols[: args.molecules]
    print(f"{len(mols)} most flexible molecules of {', '.join(str(p) for p in paths)}; one thread")
    print(f"{N_CONFORMERS} conformers pruned at {PRUNE_NM} nm; coverage at {COVER_ANGSTROM} A")
    header = (
        f"{'molecule':<16} {'rot':>3} {'atoms':>5} {'RDKit s':>8} {'tk s':>7} {'ratio':>6} "
        f"{'nRD':>4} {'ntk':>4} {'rs':>2} {'cover':>6} {'back':>6} {'Emin RD':>9} {'Emin tk':>9}"
    )
    print(header)
    totals, cpus, first = [0.0, 0.0], [0.0, 0.0], None
    ratios, label = [], ""
    for rdmol in mols:
        name = rdmol.GetProp("_Name")[:16]
        frame, molecule, forcefield, label = to_torsionkit(rdmol)

        def ours(frame=frame, molecule=molecule, forcefield=forcefield):
            return tk.conformers(
                frame, n=N_CONFORMERS, molecule=molecule, forcefield=forcefield,
                rmsd=PRUNE_NM, seed=0,
            )  # fmt: skip

        if first is None:
            start = time.perf_counter()
            ours()
            first = time.perf_counter() - start
        t_tk = best_time(ours, args.repeats, warmup=False)
        cpu = time.process_time()
        res = ours()
        cpus[1] += time.process_time() - cpu
        best_rd = math.inf
        for _ in range(args.repeats):
            start, cpu = time.perf_counter(), time.process_time()
            rd_mol, _ = rdkit_run(rdmol)
            best_rd = min(best_rd, time.perf_counter() - start)
        cpus[0] += time.process_time() - cpu
        rd_xyz = np.array([c.GetPositions() for c in rd_mol.GetConformers()]) / 10.0
        covered = coverage(molecule, rd_xyz, res.trajectory.xyz.astype(np.float64))
        back = coverage(molecule, res.trajectory.xyz.astype(np.float64), rd_xyz)
        e_rd = mmff_minimum(rdmol, rd_xyz)
        e_tk = mmff_minimum(rdmol, res.trajectory.xyz)
        totals[0] += best_rd
        totals[1] += t_tk
        ratios.append(best_rd / t_tk)
        print(
            f"{name:<16} {rdMolDescriptors.CalcNumRotatableBonds(rdmol):>3} "
            f"{rdmol.GetNumAtoms():>5} {best_rd:>8.3f} {t_tk:>7.3f} {best_rd / t_tk:>6.1f} "
            f"{len(rd_xyz):>4} {len(res):>4} {res.info.get('n_ring_starts', 0):>2} "
            f"{covered:>3}/{len(rd_xyz):<2} {back:>3}/{len(res):<2} "
            f"{e_rd:>9.1f} {e_tk:>9.1f}",
            flush=True,
        )
    print(f"torsionkit energy model: {label}")
    print("Emin: lowest MMFF94 energy, kJ/mol, after RDKit's MMFF minimisation of each set")
    geo = math.exp(sum(math.log(r) for r in ratios) / len(ratios))
    print(
        f"total RDKit {totals[0]:.2f} s, torsionkit {totals[1]:.2f} s: "
        f"{totals[0] / totals[1]:.1f}x less time (geometric mean of ratios {geo:.1f}x; goal 10x)"
    )
    print(
        f"CPU time: RDKit {cpus[0]:.2f} s, torsionkit {cpus[1]:.2f} s: {cpus[0] / cpus[1]:.1f}x; "
        f"torsionkit's first call (kernels compiled or loaded, not in the totals) {first:.2f} s"
    )


if __name__ == "__main__":
    main()
