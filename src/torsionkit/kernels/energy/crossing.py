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


def crossing_terms(params, quartets, moving, offsets):
    """Terms each torsion's turn changes: (tor_ids, tor_off, exc_ids, exc_off), int64.

    Torsion t turns about the axis ``quartets[t, 1]``-``quartets[t, 2]`` and
    moves ``moving[offsets[t]:offsets[t + 1]]``. Its torsion terms (with a
    moving atom and a fixed one off the axis) are
    ``tor_ids[tor_off[t]:tor_off[t + 1]]``, ascending (so the terms of one
    quartet stay consecutive); its exceptions (with a nonzero term, one atom
    moving and the other fixed off the axis) ``exc_ids[exc_off[t]:exc_off[t + 1]]``,
    in the order of the moving atoms' rows.

    Plain numpy, run once per compiled call: compiled, it cost more than a
    second of every job's first run.
    """
    n = params.half_sigma.shape[0]
    n_torsions = offsets.shape[0] - 1
    nonzero = (params.exc_qq != 0.0) | (params.exc_eps != 0.0)
    tor_parts, exc_parts = [], []
    tor_off = np.zeros(n_torsions + 1, dtype=np.int64)
    exc_off = np.zeros(n_torsions + 1, dtype=np.int64)
    moving_mask = np.zeros(n, dtype=bool)
    for t in range(n_torsions):
        atoms = moving[offsets[t] : offsets[t + 1]]
        moving_mask[atoms] = True
        fixed_off_axis = ~moving_mask
        fixed_off_axis[quartets[t, 1]] = fixed_off_axis[quartets[t, 2]] = False
        terms = np.unique(params.tor_ids[_rows_of(params.tor_offsets, atoms)])
        crossing = fixed_off_axis[params.tor_atoms[terms]].any(axis=1)
        tor_parts.append(terms[crossing])
        rows = _rows_of(params.exc_offsets, atoms)
        ids = params.exc_id[rows]
        exc_parts.append(ids[fixed_off_axis[params.exc_partner[rows]] & nonzero[ids]])
        tor_off[t + 1] = tor_off[t] + tor_parts[-1].shape[0]
        exc_off[t + 1] = exc_off[t] + exc_parts[-1].shape[0]
        moving_mask[atoms] = False
    empty = np.zeros(0, dtype=np.int64)
    tor_ids = np.concatenate(tor_parts).astype(np.int64) if tor_parts else empty
    exc_ids = np.concatenate(exc_parts).astype(np.int64) if exc_parts else empty
    return tor_ids, tor_off, exc_ids, exc_off


def _rows_of(row_offsets, atoms):
    """The rows ``row_offsets[a]:row_offsets[a + 1]`` of each atom in `atoms`, in order."""
    starts = row_offsets[atoms]
    lengths = row_offsets[atoms + 1] - starts
    firsts = np.cumsum(lengths) - lengths
    return np.arange(int(lengths.sum())) + np.repeat(starts - firsts, lengths)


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
