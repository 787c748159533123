"""The bonded terms a torsion turn can change, listed once per torsion.

A turn of torsion t moves its side M_t rigidly about the axis through its
atoms j and k, so of the exceptions and torsion terms only those with a
moving atom and a fixed atom off the axis change: a term whose fixed atoms
are all among j, k keeps its distances and dihedral (a rotation about the
axis maps the fixed ones to themselves). For a rotatable bond these are the
quartets and 1-4 pairs x-j-k-y across the bond itself. The generic
``bonded.delta_exceptions`` and ``bonded.delta_torsions`` find the terms by
visiting every term of every moving atom (on a 140-atom peptide ~185 visits
for ~19 crossing terms per move); the Monte Carlo loop, which turns the same
torsions over and over, lists the changing terms of each torsion once per
chunk, and a step evaluates only those. Each term is evaluated as in
:mod:`torsionkit.kernels.energy.bonded`, an exception in its pair form (LJ, or
MMFF's buffered 14-7 with the 1-4 scaled charges: `exception_pair`); only the
order of the sum differs, and the terms left out, whose change is 0 up to
rounding. Kernels validate nothing.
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
from torsionkit.kernels.energy.buffered import buffered_pair
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7

__all__ = [
    "crossing_terms",
    "delta_crossing_exceptions",
    "delta_crossing_torsions",
    "exception_pair",
]


@njit(cache=True)
def crossing_terms(params, quartets, moving, offsets):
    """Terms each torsion's turn changes: (tor_ids, tor_off, exc_ids, exc_off), int64.

    Torsion t turns about the axis ``quartets[t, 1]``-``quartets[t, 2]`` and
    moves ``moving[offsets[t]:offsets[t + 1]]``. Its torsion terms (with a
    moving atom and a fixed one off the axis) are
    ``tor_ids[tor_off[t]:tor_off[t + 1]]``, ascending (so the terms of one
    quartet stay consecutive); its exceptions (with a nonzero term, one atom
    moving and the other fixed off the axis) ``exc_ids[exc_off[t]:exc_off[t + 1]]``.
    """
    n = params.half_sigma.shape[0]
    tor_atoms, tor_rows, tor_row_ids = params.tor_atoms, params.tor_offsets, params.tor_ids
    exc_qq, exc_eps, exc_rows, exc_partner, exc_row_ids = (
        params.exc_qq, params.exc_eps, params.exc_offsets, params.exc_partner, params.exc_id,
    )  # fmt: skip
    n_torsions = offsets.shape[0] - 1
    mask = np.zeros(n, dtype=np.uint8)
    seen = np.empty(max(tor_atoms.shape[0], 1), dtype=np.int64)
    seen[:] = -1
    # Growing arrays, not lists: numba's list code takes seconds to compile.
    tor_ids = np.empty(16, dtype=np.int64)
    exc_ids = np.empty(16, dtype=np.int64)
    n_tor = n_exc = 0
    tor_off = np.zeros(n_torsions + 1, dtype=np.int64)
    exc_off = np.zeros(n_torsions + 1, dtype=np.int64)
    for t in range(n_torsions):
        j, k = quartets[t, 1], quartets[t, 2]
        atoms = moving[offsets[t] : offsets[t + 1]]
        for a in atoms:
            mask[a] = 1
        # seen[u] is 2 t + 1 for a term crossing torsion t, 2 t for one visited
        # that does not; the crossing ones are listed in ascending order by a
        # scan of the visited span: no sort (its compilation costs seconds).
        lo, hi = seen.shape[0], -1
        for a in atoms:
            for r in range(tor_rows[a], tor_rows[a + 1]):
                u = tor_row_ids[r]
                if seen[u] >= 2 * t:
                    continue
                n_off_axis = 0  # fixed atoms off the axis
                for c in range(4):
                    b = tor_atoms[u, c]
                    n_off_axis += not mask[b] and b != j and b != k
                seen[u] = 2 * t + (n_off_axis > 0)
                lo, hi = min(lo, u), max(hi, u)
            for r in range(exc_rows[a], exc_rows[a + 1]):
                e, b = exc_row_ids[r], exc_partner[r]
                off_axis = not mask[b] and b != j and b != k
                if off_axis and (exc_qq[e] != 0.0 or exc_eps[e] != 0.0):
                    exc_ids = _room(exc_ids, n_exc)
                    exc_ids[n_exc] = e
                    n_exc += 1
        for u in range(lo, hi + 1):
            if seen[u] == 2 * t + 1:
                tor_ids = _room(tor_ids, n_tor)
                tor_ids[n_tor] = u
                n_tor += 1
        tor_off[t + 1] = n_tor
        exc_off[t + 1] = n_exc
        for a in atoms:
            mask[a] = 0
    return tor_ids[:n_tor].copy(), tor_off, exc_ids[:n_exc].copy(), exc_off


@njit(cache=True, inline="always")
def _room(ids, n):
    """`ids` (int64) if it has room for element n, else a copy twice as long."""
    if n < ids.shape[0]:
        return ids
    grown = np.empty(2 * ids.shape[0], dtype=np.int64)
    for i in range(n):
        grown[i] = ids[i]
    return grown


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
def exception_pair(form, qq, sig, eps, r2, buffer, power):
    """(vdW, Coulomb) of one exception in the pair form `form` (params.pair_form).

    LJ: `exception_energy` (sigma `sig`); buffered 14-7: `buffered_pair` (R* `sig`).
    """
    if form == PAIR_BUFFERED_14_7:
        return buffered_pair(sig, eps, qq, r2, buffer, power)
    return exception_energy(qq, sig, eps, r2)


@njit(cache=True, inline="always")
def delta_crossing_exceptions(form, buffer, power, exc_pairs, exc_qq, exc_sigma, exc_eps, ids,
                              frame, moving_mask, new_xyz, slot):  # fmt: skip
    """Change of the listed exceptions (one atom moving, one fixed) for a rigid move.

    `form`, `buffer`, `power`: params.pair_form, elec_buffer and elec_power.
    """
    delta = 0.0
    for r in range(ids.shape[0]):
        e = ids[r]
        ax, ay, az, ax1, ay1, az1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 0])
        bx, by, bz, bx1, by1, bz1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 1])
        dx, dy, dz = ax - bx, ay - by, az - bz
        lj0, el0 = exception_pair(
            form, exc_qq[e], exc_sigma[e], exc_eps[e], dx * dx + dy * dy + dz * dz, buffer, power
        )
        dx, dy, dz = ax1 - bx1, ay1 - by1, az1 - bz1
        lj1, el1 = exception_pair(
            form, exc_qq[e], exc_sigma[e], exc_eps[e], dx * dx + dy * dy + dz * dz, buffer, power
        )
        delta += (lj1 - lj0) + (el1 - el0)
    return delta
