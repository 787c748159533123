"""Carrying a conformation to new held angles with the least movement: the wavefront's seeds.

A relaxed scan's wavefront seeds a grid point with a neighbour's minimum and
sets the held torsions to the point's angles. Set alone, a held torsion swings
its whole side: 30 degrees at the 140-atom peptide's phi moves its far atoms
several angstroms into the rest, and the descent spends most of its steps
undoing that (docs/algorithms.md, "Carried seeds"). :func:`transfer` turns
the held torsions in steps of at most `max_step` and after each turns the
relaxed torsions by the least-squares turns that put every atom back nearest
where it was (one damped Gauss-Newton step on the atoms' displacements): the
seed keeps the neighbour's contacts, as a crankshaft motion keeps a chain's
far ends.

The Jacobian column of relaxed torsion t holds, at each atom a of its side,
u_t x (r_a - r_j) (u_t the unit axis j -> k), as ``rotation.axis_rt_into``
turns; the normal equations are summed atom by atom over the torsions that
move that atom, and solved by Cholesky. Coordinates nm, angles radians;
nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.dihedral import copy_frame, dihedral_one, torsion_moves, turn_torsions

__all__ = ["TRANSFER_DAMPING", "transfer"]

#: Added to the normal matrix's diagonal (nm^2): keeps it positive definite
#: where a torsion moves nothing or only atoms on its axis.
TRANSFER_DAMPING = 1e-3


@njit(cache=True)
def _movers(moving, offsets, n_atoms):
    """CSR (starts (N + 1,), torsions) of the relaxed torsions that move each atom."""
    n_torsions = offsets.shape[0] - 1
    starts = np.zeros(n_atoms + 1, dtype=np.int64)
    for m in range(offsets[n_torsions]):
        starts[moving[m] + 1] += 1
    for a in range(n_atoms):
        starts[a + 1] += starts[a]
    fill = starts[:-1].copy()
    torsions = np.empty(offsets[n_torsions], dtype=np.int64)
    for t in range(n_torsions):
        for m in range(offsets[t], offsets[t + 1]):
            a = moving[m]
            torsions[fill[a]] = t
            fill[a] += 1
    return starts, torsions


@njit(cache=True)
def _cholesky_solve(a, b):
    """Solve a x = b in place (a (T, T) symmetric positive definite, overwritten; b -> x).

    Returns False (b unchanged meaning nothing) if a pivot is not positive.
    """
    n = a.shape[0]
    for j in range(n):
        s = a[j, j]
        for k in range(j):
            s -= a[j, k] * a[j, k]
        if not s > 0.0:
            return False
        a[j, j] = math.sqrt(s)
        for i in range(j + 1, n):
            s = a[i, j]
            for k in range(j):
                s -= a[i, k] * a[j, k]
            a[i, j] = s / a[j, j]
    for i in range(n):
        s = b[i]
        for k in range(i):
            s -= a[i, k] * b[k]
        b[i] = s / a[i, i]
    for i in range(n - 1, -1, -1):
        s = b[i]
        for k in range(i + 1, n):
            s -= a[k, i] * b[k]
        b[i] = s / a[i, i]
    return True


@njit(cache=True)
def transfer(frame, quartets, moving, offsets, held_quartets, held_moving, held_offsets,
             held_signs, held_values, max_step, damping):  # fmt: skip
    """Set the held torsions of frame (N, 3) float64 to `held_values`, compensated, in place.

    The held torsions turn by their shortest change to `held_values` (H,)
    radians, in equal steps of at most `max_step` radians; after each step the
    relaxed torsions (`quartets`, `moving`, `offsets`) turn by the damped
    least-squares turns (`damping`, nm^2, added to the normal matrix's
    diagonal) that bring the atoms nearest their places before the step. A held
    torsion with an undefined dihedral is left alone. A relaxed turn can move
    one end atom of a held quartet (a relaxed torsion next to a held one), so
    the caller sets the held torsions again afterwards, as `descend_frames`
    does.
    """
    n_held = held_quartets.shape[0]
    n_torsions = quartets.shape[0]
    n_atoms = frame.shape[0]
    change = np.zeros(n_held, dtype=np.float64)
    largest = 0.0
    for h in range(n_held):
        q = held_quartets[h]
        current = dihedral_one(frame, q[0], q[1], q[2], q[3])
        if math.isnan(current):
            continue
        d = (held_values[h] - current + math.pi) % (2.0 * math.pi) - math.pi
        change[h] = d
        largest = max(largest, abs(d))
    n_steps = math.ceil(largest / max_step)
    if n_steps == 0:
        return
    for h in range(n_held):
        change[h] /= n_steps
    starts, movers = _movers(moving, offsets, n_atoms)
    moved = np.empty_like(frame)
    axes = np.empty((n_torsions, 6), dtype=np.float64)  # unit axis, then atom j
    normal = np.empty((n_torsions, n_torsions), dtype=np.float64)
    turns = np.empty(n_torsions, dtype=np.float64)
    column = np.empty((n_torsions, 3), dtype=np.float64)
    for _ in range(n_steps):
        copy_frame(frame, moved)
        torsion_moves(moved, held_quartets, held_moving, held_offsets, held_signs, change, True)
        for t in range(n_torsions):
            j = quartets[t, 1]
            k = quartets[t, 2]
            ux = moved[k, 0] - moved[j, 0]
            uy = moved[k, 1] - moved[j, 1]
            uz = moved[k, 2] - moved[j, 2]
            norm = math.sqrt(ux * ux + uy * uy + uz * uz)
            axes[t, 0], axes[t, 1], axes[t, 2] = ux / norm, uy / norm, uz / norm
            axes[t, 3], axes[t, 4], axes[t, 5] = moved[j, 0], moved[j, 1], moved[j, 2]
        normal[:] = 0.0
        turns[:] = 0.0
        for a in range(n_atoms):
            first, last = starts[a], starts[a + 1]
            if first == last:
                continue
            ex = moved[a, 0] - frame[a, 0]
            ey = moved[a, 1] - frame[a, 1]
            ez = moved[a, 2] - frame[a, 2]
            for m in range(first, last):
                t = movers[m]
                rx = moved[a, 0] - axes[t, 3]
                ry = moved[a, 1] - axes[t, 4]
                rz = moved[a, 2] - axes[t, 5]
                ux, uy, uz = axes[t, 0], axes[t, 1], axes[t, 2]
                cx, cy, cz = uy * rz - uz * ry, uz * rx - ux * rz, ux * ry - uy * rx
                column[m - first, 0], column[m - first, 1], column[m - first, 2] = cx, cy, cz
                turns[t] -= cx * ex + cy * ey + cz * ez
            for m in range(first, last):
                t = movers[m]
                for n in range(first, m + 1):
                    s = movers[n]
                    v = (
                        column[m - first, 0] * column[n - first, 0]
                        + column[m - first, 1] * column[n - first, 1]
                        + column[m - first, 2] * column[n - first, 2]
                    )
                    normal[t, s] += v
                    if s != t:
                        normal[s, t] += v
        for t in range(n_torsions):
            normal[t, t] += damping
        if _cholesky_solve(normal, turns):
            turn_torsions(moved, quartets, moving, offsets, turns, frame)
        else:
            copy_frame(moved, frame)
