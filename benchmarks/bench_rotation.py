"""rotate_about_axis, the public call, against numpy; dihedrals against mdtraj.

Run by hand, on a quiet machine (with the numpy peer on its default BLAS
kernels, so unset OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE if set)::

    env -u OPENBLAS_CORETYPE -u OPENBLAS_L2_SIZE python benchmarks/bench_rotation.py

The rotation table times ``tk.rotate_about_axis(x, p, d, 40.0)`` three ways
(a new array, ``out=`` a reused one, ``inplace=True``) against numpy's
``x @ R.T + t`` with R, t from ``tk.rotation_matrix``, and the bare kernel and
a plain copy for scale; one thread (numba's and BLAS's) unless ``--threads``
says otherwise. The dihedral table runs on one thread and on all of numba's
threads (mdtraj's kernel is single-threaded). Compile time is kept out: every
call is made once before timing. Each entry is the best of several repeats,
so a busy neighbour slows the numbers less than it would a mean.
"""

from __future__ import annotations

import argparse

import mdtraj as md
import numba
import numpy as np
from threadpoolctl import threadpool_limits

import torsionkit as tk

from _timing import DATA, best_time

POINT = np.array([0.3, -0.2, 0.1])
DIRECTION = np.array([1.0, 2.0, -0.5])
ANGLE = 40.0


def _supported(fn) -> bool:
    """Whether this torsionkit takes the keyword `fn` uses (older ones had no out=)."""
    try:
        fn()
    except TypeError:
        return False
    return True


def _row(n: int, x: np.ndarray, rot, trans, repeats: int) -> str:
    out = np.empty_like(x)
    work = x.copy()
    reps = max(5, min(repeats, int(3e7 // n)))
    calls = max(1, int(1e5 // n))

    def numpy_peer():
        return x @ rot.T + trans

    def new():
        return tk.rotate_about_axis(x, POINT, DIRECTION, ANGLE)

    def into():
        return tk.rotate_about_axis(x, POINT, DIRECTION, ANGLE, out=out)

    def inplace():
        return tk.rotate_about_axis(work, POINT, DIRECTION, ANGLE, inplace=True)

    tol = 1e-12 if x.dtype == np.float64 else 1e-5
    assert np.allclose(new(), numpy_peer(), atol=tol * max(1.0, np.abs(x).max())), "numpy differs"
    times = [
        best_time(fn, reps, calls=calls) if _supported(fn) else float("nan")
        for fn in (numpy_peer, new, into, inplace, _kernel(x, out), lambda: np.copyto(out, x))
    ]
    t_numpy, t_new, t_out, t_inplace = times[:4]
    cells = " ".join(f"{t * 1e3:>9.4f}" for t in times)
    return (
        f"{n:>8.0e} {cells} {t_numpy / t_new:>6.1f}x {t_numpy / t_out:>7.1f}x "
        f"{t_numpy / t_inplace:>7.1f}x"
    )


def rotation_table(sizes, repeats: int, dtype) -> None:
    rng = np.random.default_rng(0)
    m = tk.rotation_matrix(POINT, DIRECTION, ANGLE)
    rot, trans = m[:3, :3].astype(dtype), m[:3, 3].astype(dtype)
    print(f"rotate_about_axis of n atoms ({np.dtype(dtype)}), ms per call; one thread")
    print(
        f"{'atoms':>8} {'numpy':>9} {'tk new':>9} {'tk out=':>9} {'inplace':>9} "
        f"{'kernel':>9} {'copy':>9} {'new/np':>7} {'out=/np':>8} {'inpl/np':>8}"
    )
    for n in sizes:
        print(_row(n, rng.normal(size=(n, 3)).astype(dtype), rot, trans, repeats))


def _kernel(x, out):
    """The bare rotation kernel of this torsionkit, R and t built once."""
    from torsionkit.kernels import rotation as kr

    if not hasattr(kr, "rotate_flat"):  # before the flat kernels
        rot, trans = kr.axis_rt(POINT, DIRECTION, np.deg2rad(ANGLE))
        return lambda: kr.apply_rt(x, rot, trans, out)
    rt = kr.axis_rts(POINT, DIRECTION / np.linalg.norm(DIRECTION), np.deg2rad([ANGLE]))[0]
    flat, flat_out = x.reshape(-1), out.reshape(-1)
    return lambda: kr.rotate_flat(flat, rt, flat_out)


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
    parser.add_argument("--sizes", type=float, nargs="+", default=[1e3, 1e5, 1e6])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--dtype", choices=["float64", "float32"], default="float64")
    parser.add_argument("--no-dihedrals", action="store_true", help="the rotation table only")
    args = parser.parse_args()
    numba.set_num_threads(args.threads)
    with threadpool_limits(limits=args.threads):
        rotation_table([int(s) for s in args.sizes], args.repeats, np.dtype(args.dtype).type)
    if not args.no_dihedrals:
        dihedral_table(args.repeats)


if __name__ == "__main__":
    main()
