"""torsionkit.set_dihedral against RDKit's SetDihedralRad, side by side.

On the bundled AdK protein (3341 atoms with hydrogens), a mid-chain backbone
phi whose moving side has more than 1000 atoms:

1. one frame, one call: torsionkit (Molecule built once, ``inplace=True``,
   the copying call, and the handle of ``tk.prepare_torsion``) against
   ``rdMolTransforms.SetDihedralRad`` on the same structure read with
   ``Chem.MolFromPDBFile(removeHs=False)``;
2. the same torsion set in all 100 frames of protein.xtc: one torsionkit
   call against RDKit over 100 conformers.

Numba compile time is kept out (every path is warmed up first). Both results
are checked to agree before timing. Run from the repository root:

    python benchmarks/bench_torsions.py
"""

from __future__ import annotations

import warnings

import mdtraj as md
import numpy as np
from rdkit import Chem
from rdkit.Chem import rdMolTransforms
from rdkit.Geometry import Point3D

import torsionkit as tk

from _timing import DATA, best_time


def main() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        pdb = md.load(str(DATA / "protein.pdb"))
        traj = md.load(str(DATA / "protein.xtc"), top=str(DATA / "protein.pdb"))
    mol = tk.Molecule.from_trajectory(pdb)
    phi = mol.named_torsions("phi")
    t = len(phi) // 2
    quartet = phi.quartets[t]
    i, j, k, l = (int(a) for a in quartet)  # noqa: E741
    n_moving = phi.moving_atoms(t).size

    rd = Chem.MolFromPDBFile(str(DATA / "protein.pdb"), removeHs=False)
    if rd is None:  # RDKit could not sanitise it: keep the bonds and find the rings only
        rd = Chem.MolFromPDBFile(str(DATA / "protein.pdb"), removeHs=False, sanitize=False)
        rd.UpdatePropertyCache(strict=False)
        Chem.FastFindRings(rd)
    assert rd.GetNumAtoms() == pdb.n_atoms
    conf = rd.GetConformer()

    # Agreement: the same target from the same start gives the same coordinates.
    target = 60.0
    ours = tk.set_dihedral(pdb, quartet, target, molecule=mol)
    rdMolTransforms.SetDihedralDeg(conf, i, j, k, l, target)
    theirs = np.array(conf.GetPositions()) / 10.0
    diff = np.abs(ours.xyz[0] - theirs).max()
    assert diff < 1e-4, f"torsionkit and RDKit disagree by {diff} nm"

    work = pdb[:]
    angles = np.deg2rad([50.0, 70.0])
    state = {"n": 0}

    def tk_inplace():
        state["n"] ^= 1
        tk.set_dihedral(work, quartet, 50.0 + 20.0 * state["n"], inplace=True, molecule=mol)

    def tk_copy():
        tk.set_dihedral(pdb, quartet, 70.0, molecule=mol)

    prepared = getattr(tk, "prepare_torsion", None)  # absent before it was added
    handle = prepared(work, quartet, molecule=mol) if prepared else None
    if handle:
        check = pdb[:]
        handle.set(check, target)
        assert np.array_equal(check.xyz, ours.xyz), "the handle and set_dihedral disagree"

    def tk_handle():
        state["n"] ^= 1
        handle.set(work, 50.0 + 20.0 * state["n"])

    def rdkit_one():
        state["n"] ^= 1
        rdMolTransforms.SetDihedralRad(conf, i, j, k, l, float(angles[state["n"]]))

    for fn in (tk_inplace, tk_copy, rdkit_one):
        fn()
    # Many short runs, best kept: on a shared machine a run that another
    # process interrupts is discarded rather than averaged in.
    t_in = best_time(tk_inplace, 60, calls=200)
    t_copy = best_time(tk_copy, 60, calls=200)
    t_handle = best_time(tk_handle, 60, calls=200) if handle else float("nan")
    t_rd = best_time(rdkit_one, 60, calls=50)

    # 100 frames: one call against 100 conformers.
    rd_many = Chem.Mol(rd)
    rd_many.RemoveAllConformers()
    for frame in traj.xyz * 10.0:
        c = Chem.Conformer(rd.GetNumAtoms())
        for a, (x, y, z) in enumerate(frame.tolist()):
            c.SetAtomPosition(a, Point3D(x, y, z))
        rd_many.AddConformer(c, assignId=True)
    confs = list(rd_many.GetConformers())
    frames = traj[:]

    # Agreement on all 100 frames, from the same start, before the timed runs
    # (which repeat the move a thousand times and drift by float32 rounding).
    tk.set_dihedral(frames, quartet, 55.0, inplace=True, molecule=mol)
    for c in confs:
        rdMolTransforms.SetDihedralDeg(c, i, j, k, l, 55.0)
    assert np.allclose(tk.compute_dihedrals(frames, quartet), 55.0, atol=1e-3)
    rd_xyz = np.array([c.GetPositions() for c in confs]) / 10.0
    diff = np.abs(frames.xyz - rd_xyz).max()
    assert diff < 1e-4, f"torsionkit and RDKit disagree by {diff} nm"

    def tk_frames():
        state["n"] ^= 1
        tk.set_dihedral(frames, quartet, 50.0 + 20.0 * state["n"], inplace=True, molecule=mol)

    def rdkit_frames():
        state["n"] ^= 1
        value = float(angles[state["n"]])
        for c in confs:
            rdMolTransforms.SetDihedralRad(c, i, j, k, l, value)

    tk_frames()
    rdkit_frames()
    t_frames = best_time(tk_frames, 60, calls=5)
    t_rd_frames = best_time(rdkit_frames, 10, calls=1)
    print(
        f"AdK {pdb.n_atoms} atoms, {phi.labels[t]} {quartet.tolist()}, "
        f"{n_moving} moving atoms; best of repeated runs"
    )
    print(f"{'case':<44} {'torsionkit':>12} {'RDKit':>12} {'speed-up':>9}")
    rows = [
        ("1 frame, inplace=True (per call)", t_in, t_rd),
        ("1 frame, prepare_torsion handle .set", t_handle, t_rd),
        ("1 frame, new Trajectory (per call)", t_copy, t_rd),
        ("100 frames, one call vs 100 conformers", t_frames, t_rd_frames),
    ]
    for name, ours_s, theirs_s in rows:
        print(
            f"{name:<44} {ours_s * 1e6:>9.1f} us {theirs_s * 1e6:>9.1f} us "
            f"{theirs_s / ours_s:>8.0f}x"
        )


if __name__ == "__main__":
    main()
