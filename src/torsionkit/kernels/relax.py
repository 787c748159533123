"""Relaxation in torsion space with some torsions held: the inner loop of relaxed scans.

Each frame is relaxed on its own: simulated annealing (Metropolis moves of one
torsion at a time, temperature and step size shrinking geometrically), then a
greedy pattern search (turn each torsion by +-step while that lowers the
energy, halving the step when nothing does). The lowest conformation seen is
kept, so a frame never comes back higher than it went in.

Energies come from :mod:`torsionkit.kernels.energy.total`; a move is scored by
``delta_energy_into`` (one work space per frame), which only touches the terms
that couple the moving side with the rest. Randomness is a splitmix64 stream
per frame, seeded by the caller, so the result does not depend on how prange
shares out the frames.
Angles are radians, energies kJ/mol. Nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from torsionkit.kernels.dihedral import torsion_moves
from torsionkit.kernels.energy.total import delta_energy_into, delta_workspace, total_energy
from torsionkit.kernels.rotation import axis_rt

__all__ = [
    "relax_frame",
    "relax_frames",
    "splitmix64",
    "uniform",
]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)

#: A greedy step is taken only if it lowers the energy by more than this (kJ/mol).
_GREEDY_GAIN = 1e-9


@njit(cache=True)
def splitmix64(state):
    """Next 64-bit output of the splitmix64 generator; `state` is uint64 (1,), advanced."""
    state[0] += _GOLDEN
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def uniform(state):
    """A float64 uniform on [0, 1) with 53 random bits."""
    return np.float64(splitmix64(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


@njit(cache=True)
def _trial(params, frame, quartets, moving, offsets, mask, scratch, work, t, theta):
    """Energy change if torsion t turns by theta; the moved coordinates go to scratch."""
    j = quartets[t, 1]
    k = quartets[t, 2]
    point = np.empty(3, dtype=np.float64)
    axis = np.empty(3, dtype=np.float64)
    for d in range(3):
        point[d] = frame[j, d]
        axis[d] = frame[k, d] - frame[j, d]
    rot, trans = axis_rt(point, axis, theta)
    atoms = moving[offsets[t] : offsets[t + 1]]
    n = atoms.shape[0]
    for m in range(n):
        a = atoms[m]
        x, y, z = frame[a, 0], frame[a, 1], frame[a, 2]
        for d in range(3):
            scratch[m, d] = rot[d, 0] * x + rot[d, 1] * y + rot[d, 2] * z + trans[d]
        mask[a] = 1
    change = delta_energy_into(params, frame, atoms, mask, scratch[:n], work)
    for m in range(n):
        mask[atoms[m]] = 0
    return change


@njit(cache=True)
def _accept(frame, moving, offsets, scratch, t):
    atoms = moving[offsets[t] : offsets[t + 1]]
    for m in range(atoms.shape[0]):
        for d in range(3):
            frame[atoms[m], d] = scratch[m, d]


@njit(cache=True)
def relax_frame(
    params,
    frame,
    quartets,
    moving,
    offsets,
    n_sweeps,
    kt_hot,
    kt_cold,
    step_hot,
    step_cold,
    greedy_step,
    greedy_min_step,
    state,
):
    """Anneal then descend one frame (N, 3) float64 in place; returns its energy.

    `quartets`, `moving`, `offsets` describe the torsions that may turn (see
    :mod:`torsionkit.kernels.dihedral`). `n_sweeps` sweeps of T random single
    torsion moves each, uniform in [-step, step], at kT (kJ/mol) from `kt_hot`
    down to `kt_cold` and step (radians) from `step_hot` down to `step_cold`;
    then the greedy search from `greedy_step` down to `greedy_min_step`.
    The frame ends as the lowest conformation met (the input if none is lower).
    """
    n_torsions = quartets.shape[0]
    energy = total_energy(params, frame)
    if n_torsions == 0:
        return energy
    longest = 0
    for t in range(n_torsions):
        longest = max(longest, offsets[t + 1] - offsets[t])
    scratch = np.empty((max(longest, 1), 3), dtype=np.float64)
    mask = np.zeros(frame.shape[0], dtype=np.uint8)
    work = delta_workspace(params, frame.shape[0])
    best = frame.copy()
    best_energy = energy
    for sweep in range(n_sweeps):
        frac = sweep / max(n_sweeps - 1, 1)
        kt = kt_hot * (kt_cold / kt_hot) ** frac
        step = step_hot * (step_cold / step_hot) ** frac
        for _ in range(n_torsions):
            t = min(int(uniform(state) * n_torsions), n_torsions - 1)
            theta = (2.0 * uniform(state) - 1.0) * step
            change = _trial(params, frame, quartets, moving, offsets, mask, scratch, work, t, theta)
            if change <= 0.0 or uniform(state) < math.exp(-change / kt):
                _accept(frame, moving, offsets, scratch, t)
                energy += change
                if energy < best_energy:
                    best_energy = energy
                    best[:] = frame
    frame[:] = best
    energy = best_energy
    step = greedy_step
    rounds = 0
    while step >= greedy_min_step and rounds < 10_000:
        rounds += 1
        moved = False
        for t in range(n_torsions):
            for sign in (1.0, -1.0):
                change = _trial(
                    params, frame, quartets, moving, offsets, mask, scratch, work, t, sign * step
                )
                if change < -_GREEDY_GAIN:
                    _accept(frame, moving, offsets, scratch, t)
                    energy += change
                    moved = True
                    break
        if not moved:
            step *= 0.5
    return energy


@njit(cache=True, parallel=True)
def relax_frames(
    params,
    xyz,
    quartets,
    moving,
    offsets,
    held_quartets,
    held_moving,
    held_offsets,
    held_signs,
    held_values,
    n_sweeps,
    kt_hot,
    kt_cold,
    step_hot,
    step_cold,
    greedy_step,
    greedy_min_step,
    seeds,
):
    """Relax every frame of xyz (F, N, 3) float64 in place with the held torsions set.

    Frame f first gets its held torsions set to `held_values[f]` (radians,
    (F, H)); it is then relaxed by :func:`relax_frame` with the generator seeded
    by `seeds[f]` (uint64), and its held torsions set again (removing rounding
    drift). Returns the energies (F,) kJ/mol of the frames as they end.
    """
    n_frames = xyz.shape[0]
    energies = np.empty(n_frames, dtype=np.float64)
    for f in prange(n_frames):
        frame = xyz[f]
        torsion_moves(
            frame, held_quartets, held_moving, held_offsets, held_signs, held_values[f], False
        )
        state = np.empty(1, dtype=np.uint64)
        state[0] = seeds[f]
        relax_frame(
            params,
            frame,
            quartets,
            moving,
            offsets,
            n_sweeps,
            kt_hot,
            kt_cold,
            step_hot,
            step_cold,
            greedy_step,
            greedy_min_step,
            state,
        )
        torsion_moves(
            frame, held_quartets, held_moving, held_offsets, held_signs, held_values[f], False
        )
        energies[f] = total_energy(params, frame)
    return energies
