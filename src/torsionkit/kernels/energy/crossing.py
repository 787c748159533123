"""The bonded terms a torsion turn can change, listed once per torsion.

A turn of torsion t moves its side M_t rigidly, so of the exceptions and
torsion terms only those with atoms on both sides change. The generic
``bonded.delta_exceptions`` and ``bonded.delta_torsions`` find them by
visiting every term of every moving atom (on a 140-atom peptide ~185 visits
for ~19 crossing terms per move); the Monte Carlo loop, which turns the same
torsions over and over, lists the crossing terms of each torsion once per
chunk, and a step evaluates only those. Each term is evaluated as in
:mod:`torsionkit.kernels.energy.bonded`; only the order of the sum differs. Kernels
validate nothing.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from torsionkit.kernels.energy.bonded import (
    before_after,
    cos_sin_before_after,
    exception_energy,
    periodic,
)

__all__ = ["crossing_terms", "delta_crossing_exceptions", "delta_crossing_torsions"]


@njit(cache=True)
def crossing_terms(params, moving, offsets):
    """Terms crossing each torsion's moving side: (tor_ids, tor_off, exc_ids, exc_off), int64.

    The torsion terms of torsion t are ``tor_ids[tor_off[t]:tor_off[t + 1]]``,
    ascending (so the terms of one quartet stay consecutive); the exceptions
    (with a nonzero term) ``exc_ids[exc_off[t]:exc_off[t + 1]]``. Torsion t
    moves ``moving[offsets[t]:offsets[t + 1]]``.
    """
    n = params.half_sigma.shape[0]
    tor_atoms, tor_rows, tor_row_ids = params.tor_atoms, params.tor_offsets, params.tor_ids
    exc_qq, exc_eps, exc_rows, exc_partner, exc_row_ids = (
        params.exc_qq, params.exc_eps, params.exc_offsets, params.exc_partner, params.exc_id,
    )  # fmt: skip
    n_torsions = offsets.shape[0] - 1
    mask = np.zeros(n, dtype=np.uint8)
    seen = np.full(max(tor_atoms.shape[0], 1), -1, dtype=np.int64)
    tor_ids = []
    exc_ids = []
    tor_off = np.zeros(n_torsions + 1, dtype=np.int64)
    exc_off = np.zeros(n_torsions + 1, dtype=np.int64)
    for t in range(n_torsions):
        atoms = moving[offsets[t] : offsets[t + 1]]
        for a in atoms:
            mask[a] = 1
        found = []
        for a in atoms:
            for r in range(tor_rows[a], tor_rows[a + 1]):
                u = tor_row_ids[r]
                if seen[u] == t:
                    continue
                seen[u] = t
                n_moving = 0
                for c in range(4):
                    n_moving += mask[tor_atoms[u, c]]
                if n_moving < 4:
                    found.append(u)
            for r in range(exc_rows[a], exc_rows[a + 1]):
                e = exc_row_ids[r]
                if not mask[exc_partner[r]] and (exc_qq[e] != 0.0 or exc_eps[e] != 0.0):
                    exc_ids.append(e)
        found.sort()
        tor_ids.extend(found)
        tor_off[t + 1] = len(tor_ids)
        exc_off[t + 1] = len(exc_ids)
        for a in atoms:
            mask[a] = 0
    return (
        np.array(tor_ids, dtype=np.int64),
        tor_off,
        np.array(exc_ids, dtype=np.int64),
        exc_off,
    )


@njit(cache=True, inline="always")
def delta_crossing_torsions(tor_atoms, tor_n, tor_phase, tor_k, ids, frame, moving_mask,
                            new_xyz, slot):  # fmt: skip
    """Change of the listed torsion terms (ascending ids) for a rigid move of the masked atoms.

    Consecutive terms on one quartet share one dihedral before and one after.
    """
    delta = 0.0
    c0 = s0 = c1 = s1 = 0.0
    for r in range(ids.shape[0]):
        t = ids[r]
        i, j, k, l = tor_atoms[t, 0], tor_atoms[t, 1], tor_atoms[t, 2], tor_atoms[t, 3]  # noqa: E741
        same = False
        if r > 0:
            u = ids[r - 1]
            same = (
                i == tor_atoms[u, 0]
                and j == tor_atoms[u, 1]
                and k == tor_atoms[u, 2]
                and l == tor_atoms[u, 3]
            )
        if not same:
            c0, s0, c1, s1 = cos_sin_before_after(frame, moving_mask, slot, new_xyz, i, j, k, l)
        n_t, ph_t = tor_n[t], tor_phase[t]
        delta += tor_k[t] * (periodic(c1, s1, n_t, ph_t) - periodic(c0, s0, n_t, ph_t))
    return delta


@njit(cache=True, inline="always")
def delta_crossing_exceptions(exc_pairs, exc_qq, exc_sigma, exc_eps, ids, frame, moving_mask,
                              new_xyz, slot):  # fmt: skip
    """Change of the listed exceptions (one atom moving, one fixed) for a rigid move."""
    delta = 0.0
    for r in range(ids.shape[0]):
        e = ids[r]
        ax, ay, az, ax1, ay1, az1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 0])
        bx, by, bz, bx1, by1, bz1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 1])
        dx, dy, dz = ax - bx, ay - by, az - bz
        lj0, el0 = exception_energy(
            exc_qq[e], exc_sigma[e], exc_eps[e], dx * dx + dy * dy + dz * dz
        )
        dx, dy, dz = ax1 - bx1, ay1 - by1, az1 - bz1
        lj1, el1 = exception_energy(
            exc_qq[e], exc_sigma[e], exc_eps[e], dx * dx + dy * dy + dz * dz
        )
        delta += (lj1 - lj0) + (el1 - el0)
    return delta
