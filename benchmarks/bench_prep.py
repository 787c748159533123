"""Streaming prep: peak memory vs input length, and throughput vs plain mdtraj.

The long input is the bundled AdK trajectory (100 frames x 3341 atoms) written
REPEATS times into one temporary XTC. Each memory measurement runs in its own
subprocess and reports its peak resident set (ru_maxrss), so one run cannot
inflate another. Throughput runs torsionkit and the peer a user would write
instead (mdtraj: load everything, the same operations, save) in this process
on the same file, after a warm-up.

    python benchmarks/bench_prep.py [--repeats 40] [--chunk 100]
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

import mdtraj as md
import numpy as np

import torsionkit as tk

from _timing import DATA, best_time

TOP = DATA / "protein.pdb"
XTC = DATA / "protein.xtc"
SELECT = "protein and not element H"
FIT = "name CA"


def make_input(path: Path, repeats: int) -> int:
    """Write protein.xtc `repeats` times into `path`, one copy at a time."""
    traj = md.load(str(XTC), top=str(TOP))
    with md.formats.XTCTrajectoryFile(str(path), "w") as handle:
        for r in range(repeats):
            handle.write(traj.xyz, time=traj.time + r * traj.n_frames)
    return repeats * traj.n_frames


def run_torsionkit(src, out, chunk):
    return tk.prep(src, out, top=TOP, select=SELECT, superpose=FIT, chunk=chunk)


def run_mdtraj(src, out):
    traj = md.load(str(src), top=str(TOP))
    traj.superpose(traj, 0, atom_indices=traj.topology.select(FIT))
    traj.atom_slice(traj.topology.select(SELECT)).save(str(out))


def child(mode: str, src: str, out: str, chunk: int) -> None:
    warnings.simplefilter("ignore")
    if mode == "torsionkit":
        run_torsionkit(src, out, chunk)
    else:
        run_mdtraj(src, out)
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0  # KiB on Linux
    print(json.dumps({"peak_mb": peak_mb}))


def peak_rss(mode: str, src: Path, out: Path, chunk: int) -> float:
    done = subprocess.run(
        [sys.executable, __file__, "--child", mode, str(src), str(out), str(chunk)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])["peak_mb"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=40, help="copies of the 100-frame input")
    parser.add_argument("--chunk", type=int, default=100)
    parser.add_argument("--child", nargs=4, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        mode, src, out, chunk = args.child
        child(mode, src, out, int(chunk))
        return
    warnings.simplefilter("ignore")
    with tempfile.TemporaryDirectory(prefix="bench_prep_") as tmp:
        tmp = Path(tmp)
        short, long_ = tmp / "short.xtc", tmp / "long.xtc"
        n_short = make_input(short, 1)
        n_long = make_input(long_, args.repeats)
        n_chunks = -(-n_long // args.chunk)
        print(
            f"input: {n_short} frames (1 chunk) and {n_long} frames ({n_chunks} chunks of "
            f"{args.chunk}), 3341 atoms; work: select {SELECT!r}, superpose {FIT!r}, write XTC"
        )
        print()
        rss = {
            ("torsionkit", "short"): peak_rss("torsionkit", short, tmp / "o1.xtc", args.chunk),
            ("torsionkit", "long"): peak_rss("torsionkit", long_, tmp / "o2.xtc", args.chunk),
            ("mdtraj", "short"): peak_rss("mdtraj", short, tmp / "o3.xtc", args.chunk),
            ("mdtraj", "long"): peak_rss("mdtraj", long_, tmp / "o4.xtc", args.chunk),
        }
        print(f"| peak RSS (MB) | 1 chunk | {n_chunks} chunks | long / short |")
        print("|---|---:|---:|---:|")
        for tool in ("torsionkit", "mdtraj"):
            a, b = rss[(tool, "short")], rss[(tool, "long")]
            name = "torsionkit prep (streamed)" if tool == "torsionkit" else "mdtraj load+save"
            print(f"| {name} | {a:.0f} | {b:.0f} | {b / a:.2f}x |")
        print()

        # Throughput, same process, same input; warm up both paths first.
        run_torsionkit(short, tmp / "w1.xtc", args.chunk)
        run_mdtraj(short, tmp / "w2.xtc")
        t_tk = best_time(lambda: run_torsionkit(long_, tmp / "t1.xtc", args.chunk), 3, warmup=False)
        t_tk1000 = best_time(lambda: run_torsionkit(long_, tmp / "t3.xtc", 1000), 3, warmup=False)
        t_md = best_time(lambda: run_mdtraj(long_, tmp / "t2.xtc"), 3, warmup=False)
        with md.formats.XTCTrajectoryFile(str(tmp / "t1.xtc")) as f1:
            a = f1.read()[0]
        with md.formats.XTCTrajectoryFile(str(tmp / "t2.xtc")) as f2:
            b = f2.read()[0]
        assert a.shape == b.shape and np.allclose(a, b, atol=2e-3), "outputs differ"

        tab = tmp / "phipsi.csv"
        tk.dihedral_table(short, tab, top=TOP, named="phi,psi", chunk=args.chunk)  # warm-up

        def md_table():
            traj = md.load(str(long_), top=str(TOP))
            _, phi = md.compute_phi(traj)
            _, psi = md.compute_psi(traj)
            np.savetxt(tmp / "md.csv", np.rad2deg(np.hstack([phi, psi])), delimiter=",", fmt="%.4f")

        t_tab = best_time(
            lambda: tk.dihedral_table(long_, tab, top=TOP, named="phi,psi", chunk=args.chunk),
            3,
            warmup=False,
        )
        t_mdtab = best_time(md_table, 3, warmup=False)
        print("| throughput (frames/s) | torsionkit | mdtraj | ratio |")
        print("|---|---:|---:|---:|")
        print(
            f"| prep (chunk {args.chunk}): select + superpose + write XTC | {n_long / t_tk:.0f} | "
            f"{n_long / t_md:.0f} | {t_md / t_tk:.2f}x |"
        )
        print(
            f"| prep (chunk 1000): the same | {n_long / t_tk1000:.0f} | {n_long / t_md:.0f} | "
            f"{t_md / t_tk1000:.2f}x |"
        )
        print(
            f"| dihedrals phi,psi to CSV | {n_long / t_tab:.0f} | {n_long / t_mdtab:.0f} | "
            f"{t_mdtab / t_tab:.2f}x |"
        )
        ratio = rss[("torsionkit", "long")] / rss[("torsionkit", "short")]
        print()
        print(
            f"streamed peak memory, {n_chunks} chunks vs 1: {ratio:.2f}x "
            f"({'within' if ratio <= 2 else 'NOT within'} 2x)"
        )


if __name__ == "__main__":
    main()
