"""Energies, energy changes and Monte Carlo chains of the compiled kernels, as exact hex floats.

Run by tests/test_determinism.py in separate processes that share one
NUMBA_CACHE_DIR::

    python tests/determinism_probe.py plain        # kernels compiled or loaded from the cache
    python tests/determinism_probe.py fresh-first  # first compile, uncached, functions that
                                                   # call the shared pair-sum callees

A compiled callee (e.g. ``nonbonded.delta_pairs_all``) exists in several
copies: its own, and one linked into each kernel that calls it, which
numba's cache stores with that kernel. In the second mode the cached kernels
are loaded after a fresh copy of the callee exists in the process. Every
mode must print the same bits. Prints one JSON object on stdout.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import mdtraj as md
import numpy as np
from numba import njit

import torsionkit as tk
from torsionkit.kernels import montecarlo as kmc
from torsionkit.kernels.energy import cells as kcells
from torsionkit.kernels.energy import nonbonded as knb
from torsionkit.kernels.energy import total as kenergy

__all__ = ["main"]

DATA = Path(__file__).resolve().parents[1] / "data"


@njit
def _fresh_delta(hs, se, q, offsets, partners, frame, moving, mask, new, work):
    return knb.delta_pairs_all(hs, se, q, offsets, partners, frame, moving, mask, new, work, True)


@njit
def _fresh_pairs(params, frame, out):
    if params.cutoff > 0.0:
        kcells.pairs_cells(params, frame, out)
    else:
        knb.pairs_all(params, frame, out)


@njit
def _fresh_cutoff_delta(params, frame, moving, mask, new):
    return kcells.delta_pairs_cutoff(params, frame, moving, mask, new)


def _rotated(frame, quartet, moving, degrees):
    """frame with `moving` turned by `degrees` about quartet[1] -> quartet[2] (Rodrigues)."""
    origin = frame[quartet[1]]
    k = frame[quartet[2]] - origin
    k = k / np.linalg.norm(k)
    th = np.radians(degrees)
    v = frame[moving] - origin
    turned = v * np.cos(th) + np.cross(k, v) * np.sin(th) + np.outer(v @ k, k) * (1.0 - np.cos(th))
    out = frame.copy()
    out[moving] = turned + origin
    return out


def _systems():
    for name, cutoffs in (("dipeptide", (None,)), ("peptide", (None, 1.0))):
        traj = md.load(DATA / f"{name}.pdb")
        mol = tk.Molecule.from_trajectory(traj)
        if name == "dipeptide":
            yield f"{name}/steric", mol, traj, tk.ForceField.steric(mol)
        for cutoff in cutoffs:
            ff = tk.ForceField.from_openmm_xml(traj.topology, "amber14-all.xml", cutoff=cutoff)
            yield f"{name}/amber14/cutoff={cutoff}", mol, traj, ff


def _warm_fresh_callees():
    """Compile, uncached in this process, functions calling the shared callees."""
    for _key, mol, traj, ff in _systems():
        params = ff.kernel_params()
        frame = traj.xyz[0].astype(np.float64)
        ts = mol.rotatable_torsions(move="smaller")
        moving = np.ascontiguousarray(ts.moving_atoms(0), dtype=np.int64)
        mask = np.zeros(frame.shape[0], dtype=np.uint8)
        mask[moving] = 1
        new = np.ascontiguousarray(frame[moving] + 0.01)
        if params.cutoff > 0.0:
            _fresh_cutoff_delta(params, frame, moving, mask, new)
        else:
            work = kenergy.delta_workspace(params, frame.shape[0])
            for r in range(moving.shape[0]):
                work[7, moving[r]] = r
            p = params
            _fresh_delta(p.half_sigma, p.sqrt_eps, p.charge, p.exc_offsets, p.exc_partner,
                         frame, moving, mask, new, work)  # fmt: skip
        _fresh_pairs(params, frame, np.zeros(kenergy.N_COMPONENTS))


def _probe(mol, traj, ff):
    """Total energies, one delta per torsion, and a fixed-seed Metropolis chain."""
    params = ff.kernel_params()
    frame = traj.xyz[0].astype(np.float64)
    ts = mol.rotatable_torsions(move="smaller")
    rng = np.random.default_rng(7)
    values = [kenergy.total_energy(params, frame)]
    for t in range(len(ts)):
        moving = np.ascontiguousarray(ts.moving_atoms(t), dtype=np.int64)
        mask = np.zeros(frame.shape[0], dtype=np.uint8)
        mask[moving] = 1
        after = _rotated(frame, ts.quartets[t], moving, rng.uniform(-180.0, 180.0))
        values.append(kenergy.delta_energy(params, frame, moving, mask, after[moving]))
        values.append(kenergy.total_energy(params, after))
    # Every torsion alone, plus one two-torsion move (the try_move path).
    n_t = len(ts)
    comp_torsion = np.concatenate([np.arange(n_t), [0, 1]]).astype(np.int64)
    comp_coef = np.concatenate([np.ones(n_t), [1.0, -1.0]])
    comp_offsets = np.concatenate([np.arange(n_t + 1), [n_t + 2]]).astype(np.int64)
    n_moves = n_t + 1
    move_cdf = np.arange(1, n_moves + 1) / n_moves
    move_steps = np.full(n_moves, np.radians(90.0))
    n_steps, stride = 300, 10
    randoms = np.random.default_rng(11).random((n_steps, 3))
    state = frame.copy()
    out_xyz = np.empty((n_steps // stride, frame.shape[0], 3))
    out_energy = np.empty(n_steps // stride)
    attempts = np.zeros(n_moves, dtype=np.int64)
    accepts = np.zeros(n_moves, dtype=np.int64)
    beta = 1.0 / (0.0083144626 * 300.0)
    kmc.run_chunk(params, state, beta, ts.quartets, ts.moving, ts.offsets, ts.signs,
                  comp_torsion, comp_coef, comp_offsets, move_cdf, move_steps, randoms,
                  stride, 0, out_xyz, out_energy, attempts, accepts)  # fmt: skip
    values.extend(out_energy.tolist())
    values.extend(state.ravel()[:: max(1, state.size // 30)].tolist())
    return {"values": [float(v).hex() for v in values], "accepted": int(accepts.sum())}


def main(mode: str) -> dict:
    if mode == "fresh-first":
        _warm_fresh_callees()
    elif mode != "plain":
        raise ValueError(f"mode must be 'plain' or 'fresh-first', got {mode!r}")
    return {key: _probe(mol, traj, ff) for key, mol, traj, ff in _systems()}


if __name__ == "__main__":
    print(json.dumps(main(sys.argv[1])))
