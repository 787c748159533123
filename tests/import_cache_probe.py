"""A small job in a fresh process: import torsionkit, set a dihedral, run a short Monte Carlo chain.

Run by tests/test_import_cache.py, several at once, each on a copy of the
package::

    python tests/import_cache_probe.py small  # set a dihedral, measure it
    python tests/import_cache_probe.py pairs  # also pair sums of a peptide
    python tests/import_cache_probe.py mc     # also steric energies, a 400-step Monte Carlo chain

Prints one JSON object on stdout: the results as exact hex floats, and the
kernels this process compiled itself (numba's cache misses) rather than
loaded, as ``module.function`` names.
"""

from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

__all__ = ["main"]

DATA = Path(__file__).resolve().parents[1] / "data"


def _compiled_kernels(package) -> list[str]:
    """Names of the kernels of `package` that this process compiled rather than loaded."""
    from numba.core.registry import CPUDispatcher

    names = []
    for name, module in sorted(sys.modules.items()):
        if not name.startswith(package + ".kernels.") or module is None:
            continue
        for attr, value in sorted(vars(module).items()):
            mine = isinstance(value, CPUDispatcher) and value.__module__ == name
            if mine and sum(value.stats.cache_misses.values()) > 0:
                names.append(f"{name}.{attr}")
    return names


def _pair_sums(tk, md, np):
    """The no-cutoff pair sums of a 128-atom peptide in conformations turned about each torsion.

    The sums whose loops the LLVM option vectorises; their compiled code (a
    hash of its assembly, when compiled in this process) comes along.
    """
    import hashlib

    from torsionkit.kernels.energy import nonbonded

    traj = md.load(DATA / "peptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    params = tk.ForceField.steric(mol).kernel_params()
    values = []
    for n, quartet in enumerate(mol.rotatable_torsions().quartets):
        frame = tk.set_dihedral(traj, quartet, -150.0 + 37.0 * n).xyz[0].astype(np.float64)
        out = np.zeros(8)
        nonbonded.pairs_all(params, frame, out)
        values.append(out)
    code = nonbonded.pairs_all.inspect_asm() if nonbonded.pairs_all.stats.cache_misses else {}
    digest = hashlib.sha1("".join(code.values()).encode()).hexdigest() if code else None
    return values, digest


def main(mode: str) -> int:
    start = time.perf_counter()
    import mdtraj as md
    import numpy as np

    import torsionkit as tk
    import torsionkit.kernels as kernels

    traj = md.load(DATA / "dipeptide.pdb")
    mol = tk.Molecule.from_trajectory(traj)
    quartets = mol.rotatable_torsions().quartets
    turned = tk.set_dihedral(traj, quartets[0], 60.0)
    values = [turned.xyz.ravel(), tk.compute_dihedrals(turned, quartets).ravel()]
    accepted = code = None
    if mode == "pairs":
        sums, code = _pair_sums(tk, md, np)
        values += sums
    if mode == "mc":
        ff = tk.ForceField.steric(mol)
        mc = tk.MonteCarlo(mol, forcefield=ff, temperature=300.0, seed=7)
        out = mc.run(turned[0], n_steps=400, stride=40, progress=False)
        values += [ff.energy(turned), out.energies, out.trajectory.xyz.ravel()]
        accepted = float(out.acceptance)
    values = np.concatenate([np.asarray(v, dtype=np.float64) for v in values])
    print(
        json.dumps(
            {
                "pid": os.getpid(),
                "file": tk.__file__,
                "values": [float(v).hex() for v in values],
                "accepted": accepted,
                "pair_sums_code": code,
                "compiled": _compiled_kernels("torsionkit"),
                "ordered_reductions": getattr(kernels, "ORDERED_REDUCTIONS", None),
                "cache_folder": str(getattr(kernels, "FOLDER", None)),
                "seconds": time.perf_counter() - start,
                "cpu_seconds": time.process_time(),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1] if len(sys.argv) > 1 else "mc"))
