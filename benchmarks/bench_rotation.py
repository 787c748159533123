"""Throughput of the rotation kernel against numpy and a plain copy; dihedrals against mdtraj.

Run by hand, on a quiet machine::

    python benchmarks/bench_rotation.py

The rotation table runs on one thread (numba's and BLAS's) unless
``--threads`` says otherwise; the dihedral table runs on one thread and on all
of numba's threads (mdtraj's kernel is single-threaded). Compile time is kept
out: every kernel is called once before timing.
Each entry is the best of several repeats, so a busy neighbour slows the
numbers less than it would a mean.
"""

from __future__ import annotations

import argparse

import mdtraj as md
import numba
import numpy as np
from threadpoolctl import threadpool_limits

import torsionkit as tk
from torsionkit.kernels import rotation as kr

from _timing import DATA, best_time


def rotation_table(sizes, repeats: int) -> None:
    rng = np.random.default_rng(0)
    point = np.array([0.3, -0.2, 0.1])
    direction = np.array([1.0, 2.0, -0.5])
    rot, trans = kr.axis_rt(point, direction, np.deg2rad(37.0))
    print("Rotation of n atoms (float64), points per second; one thread")
    header = (
        f"{'atoms':>10} {'torsionkit':>12} {'numpy':>12} {'copy':>12} "
        f"{'tk/numpy':>9} {'tk/copy':>8} {'tk public':>12}"
    )
    print(header)
    for n in sizes:
        xyz = rng.normal(size=(n, 3))
        out = np.empty_like(xyz)
        reps = max(3, min(repeats, int(3e7 // n)))
        t_kernel = best_time(lambda xyz=xyz, out=out: kr.apply_rt(xyz, rot, trans, out), reps)
        t_numpy = best_time(lambda xyz=xyz: (xyz - point) @ rot.T + point, reps)
        t_copy = best_time(lambda xyz=xyz, out=out: np.copyto(out, xyz), reps)
        t_public = best_time(
            lambda xyz=xyz: tk.rotate_about_axis(xyz, point, direction, 37.0), reps
        )
        print(
            f"{n:>10.0e} {n / t_kernel:>12.3e} {n / t_numpy:>12.3e} {n / t_copy:>12.3e} "
            f"{t_numpy / t_kernel:>8.1f}x {t_copy / t_kernel:>7.0%} {n / t_public:>12.3e}"
        )
    check = (xyz - point) @ rot.T + point
    kr.apply_rt(xyz, rot, trans, out)
    assert np.allclose(out, check, atol=1e-12), "kernel and numpy disagree"


def dihedral_table(repeats: int) -> None:
    traj = md.load(DATA / "protein.xtc", top=DATA / "protein.pdb")
    quartets = np.concatenate(
        [md.compute_phi(traj)[0], md.compute_psi(traj)[0], md.compute_chi1(traj)[0]]
    )
    theirs = best_time(lambda: md.compute_dihedrals(traj, quartets), repeats)
    n = traj.n_frames * len(quartets)
    print(f"\nDihedrals: {traj.n_frames} frames x {len(quartets)} quartets ({traj.n_atoms} atoms)")
    print(f"{'':>26} {'dihedrals/s':>12} {'tk/mdtraj':>10}")
    print(f"{'mdtraj':>26} {n / theirs:>12.3e}")
    for threads in sorted({1, numba.config.NUMBA_NUM_THREADS}):
        numba.set_num_threads(threads)
        ours = best_time(lambda: tk.compute_dihedrals(traj, quartets), repeats)
        label = f"torsionkit, {threads} thread{'s' if threads > 1 else ''}"
        print(f"{label:>26} {n / ours:>12.3e} {theirs / ours:>9.1f}x")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e3, 1e5, 1e6, 1e7])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    args = parser.parse_args()
    numba.set_num_threads(args.threads)
    with threadpool_limits(limits=args.threads):
        rotation_table([int(s) for s in args.sizes], args.repeats)
    dihedral_table(args.repeats)


if __name__ == "__main__":
    main()
