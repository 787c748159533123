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
rounding.

The torsion terms on the turned bond itself (every crossing term of a
rotatable bond: a quartet x-j-k-y) need no geometry after the turn: a turn
by alpha about j -> k changes the dihedral of x-j-k-y by exactly +alpha if y
moves and -alpha if x moves, and every other dihedral not at all. They are
listed per quartet as a Fourier series (`axis_quartets`), and a step takes
the dihedral before from the frame and the one after by the angle-addition
formulas (`delta_axis_torsions`): one dihedral per quartet instead of two,
and no term-by-term recurrences. Kernels validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.dihedral import dihedral_yx
from torsionkit.kernels.energy.bonded import (
    before_after,
    cos_sin_before_after,
    exception_energy,
    periodic,
)
from torsionkit.kernels.energy.buffered import buffered_pair
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7

__all__ = [
    "AXIS_MAX_PERIODICITY",
    "NO_STEP_TERMS",
    "axis_quartets",
    "crossing_terms",
    "delta_axis_torsions",
    "delta_crossing_exceptions",
    "delta_crossing_torsions",
    "exception_pair",
    "step_terms",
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


#: Integer periodicities up to this go into the quartets' Fourier series (`axis_quartets`).
AXIS_MAX_PERIODICITY = 6


def axis_quartets(params, quartets, moving, offsets, tor_ids, tor_off):
    """The crossing torsion terms on each torsion's own bond, as one Fourier series per quartet.

    `tor_ids`, `tor_off` are `crossing_terms`' lists. For torsion t (axis
    j = ``quartets[t, 1]`` -> k = ``quartets[t, 2]``) its terms on a quartet
    with middle atoms j, k and an integer periodicity 1 to
    `AXIS_MAX_PERIODICITY` are gathered per quartet x-j-k-y (so oriented)
    into ``E(phi) = sum_n A_n cos(n phi) + B_n sin(n phi)`` (+ a constant):
    ``k (1 + cos(n phi - phase))`` adds k cos(phase) to A_n and k sin(phase)
    to B_n (phases 0 and pi exactly). Returns ``(atoms, sign, coef, off,
    rest_ids, rest_off)``: ``atoms`` (Q, 4) int64 the quartets x, j, k, y;
    ``sign`` (Q,) float64, +1 if y moves and -1 if x moves (the change of
    the dihedral per radian of turn); ``coef`` (Q, 2, n_max) float64, A_n
    and B_n for n = 1..n_max; torsion t's quartets are ``off[t]:off[t + 1]``;
    the other terms (none for rotatable bonds) stay in ``rest_ids``,
    ``rest_off``, in `tor_ids`' form, for `delta_crossing_torsions`.
    """
    n_torsions = offsets.shape[0] - 1
    n_atoms = params.half_sigma.shape[0]
    is_moving = np.zeros(n_atoms, dtype=bool)
    rest, groups = [], []
    off = np.zeros(n_torsions + 1, dtype=np.int64)
    rest_off = np.zeros(n_torsions + 1, dtype=np.int64)
    for t in range(n_torsions):
        j, k = int(quartets[t, 1]), int(quartets[t, 2])
        is_moving[moving[offsets[t] : offsets[t + 1]]] = True
        mine: dict[tuple[int, int], list[int]] = {}
        for term in tor_ids[tor_off[t] : tor_off[t + 1]]:
            a, b, c, d = (int(v) for v in params.tor_atoms[term])
            n = float(params.tor_n[term])
            x, y = (a, d) if (b, c) == (j, k) else (d, a) if (b, c) == (k, j) else (-1, -1)
            if x < 0 or n != int(n) or not 1 <= n <= AXIS_MAX_PERIODICITY:
                rest.append(term)
                continue
            mine.setdefault((x, y), []).append(int(term))
        for (x, y), terms in mine.items():
            groups.append(((x, j, k, y), 1.0 if is_moving[y] else -1.0, terms))
        off[t + 1] = len(groups)
        rest_off[t + 1] = len(rest)
        is_moving[moving[offsets[t] : offsets[t + 1]]] = False
    n_max = 1
    for _, _, terms in groups:
        n_max = max(n_max, *(int(params.tor_n[term]) for term in terms))
    atoms = np.zeros((len(groups), 4), dtype=np.int64)
    sign = np.zeros(len(groups))
    coef = np.zeros((len(groups), 2, n_max))
    for g, (quartet, moves, terms) in enumerate(groups):
        atoms[g] = quartet
        sign[g] = moves
        for term in terms:
            n, k, phase = int(params.tor_n[term]), params.tor_k[term], params.tor_phase[term]
            if phase == 0.0:
                coef[g, 0, n - 1] += k
            elif phase == math.pi:
                coef[g, 0, n - 1] -= k
            else:
                coef[g, 0, n - 1] += k * math.cos(phase)
                coef[g, 1, n - 1] += k * math.sin(phase)
    return atoms, sign, coef, off, np.array(rest, dtype=np.int64), rest_off


@njit(cache=True, inline="always")
def delta_axis_torsions(atoms, sign, coef, lo, hi, frame, cos_turn, sin_turn):
    """Change of `axis_quartets`' quartets lo:hi for a turn (cos, sin given) of their bond.

    The dihedral before is that of `frame` (N, 3); after, it is turned by
    ``sign * turn`` (angle addition, no geometry). A quartet whose dihedral
    is undefined (collinear atoms) stays so, and changes nothing.
    """
    n_max = coef.shape[2]
    delta = 0.0
    for q in range(lo, hi):
        i, j, k, l = atoms[q, 0], atoms[q, 1], atoms[q, 2], atoms[q, 3]  # noqa: E741
        y, x, _, _ = dihedral_yx(
            frame[j, 0] - frame[i, 0], frame[j, 1] - frame[i, 1], frame[j, 2] - frame[i, 2],
            frame[k, 0] - frame[j, 0], frame[k, 1] - frame[j, 1], frame[k, 2] - frame[j, 2],
            frame[l, 0] - frame[k, 0], frame[l, 1] - frame[k, 1], frame[l, 2] - frame[k, 2],
        )  # fmt: skip
        rho = math.sqrt(x * x + y * y)
        if rho == 0.0:
            continue
        inv = 1.0 / rho
        c0, s0 = x * inv, y * inv
        s_turn = sign[q] * sin_turn
        c1, s1 = c0 * cos_turn - s0 * s_turn, s0 * cos_turn + c0 * s_turn
        cn0, sn0, cn1, sn1 = c0, s0, c1, s1
        for n in range(n_max):
            delta += coef[q, 0, n] * (cn1 - cn0) + coef[q, 1, n] * (sn1 - sn0)
            cn0, sn0 = cn0 * c0 - sn0 * s0, sn0 * c0 + cn0 * s0
            cn1, sn1 = cn1 * c1 - sn1 * s1, sn1 * c1 + cn1 * s1
    return delta


#: `step_terms` where there are none: empty arrays of the same types.
NO_STEP_TERMS = (
    *(np.zeros(0, np.int64),) * 4,
    np.zeros((0, 4), np.int64), np.zeros(0), np.zeros((0, 2, 1)), np.zeros(1, np.int64),
)  # fmt: skip


def step_terms(params, quartets, moving, offsets):
    """The bonded terms a one-torsion step sums, for each torsion: eight arrays.

    ``(rest_ids, rest_off, exc_ids, exc_off, axis_atoms, axis_sign, axis_coef,
    axis_off)``: `crossing_terms`' exceptions, and its torsion terms split by
    `axis_quartets` into the quartets on each torsion's own bond (scored by
    angle addition, `delta_axis_torsions`) and the rest
    (`delta_crossing_torsions`). Plain numpy.
    """
    tor_ids, tor_off, exc_ids, exc_off = crossing_terms(params, quartets, moving, offsets)
    atoms, sign, coef, axis_off, rest_ids, rest_off = axis_quartets(
        params, quartets, moving, offsets, tor_ids, tor_off
    )
    return rest_ids, rest_off, exc_ids, exc_off, atoms, sign, coef, axis_off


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
def exception_pair(form, buffered, qq, sig, eps, r2, buffer, power):
    """(vdW, Coulomb) of one exception in the pair form `form` (params.pair_form).

    LJ: `exception_energy` (sigma `sig`); buffered 14-7: `buffered_pair` (R* `sig`).
    `buffered` None says the form is LJ (the buffered code is then not
    compiled); True leaves it to `form`.
    """
    if buffered is not None and form == PAIR_BUFFERED_14_7:
        return buffered_pair(sig, eps, qq, r2, buffer, power)
    return exception_energy(qq, sig, eps, r2)


@njit(cache=True, inline="always")
def delta_crossing_exceptions(form, buffered, buffer, power, exc_pairs, exc_qq, exc_sigma,
                              exc_eps, ids, frame, moving_mask, new_xyz, slot):  # fmt: skip
    """Change of the listed exceptions (one atom moving, one fixed) for a rigid move.

    `form`, `buffer`, `power`: params.pair_form, elec_buffer and elec_power;
    `buffered` as for `exception_pair`.
    """
    delta = 0.0
    for r in range(ids.shape[0]):
        e = ids[r]
        ax, ay, az, ax1, ay1, az1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 0])
        bx, by, bz, bx1, by1, bz1 = before_after(frame, moving_mask, slot, new_xyz, exc_pairs[e, 1])
        dx, dy, dz = ax - bx, ay - by, az - bz
        r2 = dx * dx + dy * dy + dz * dz
        lj0, el0 = exception_pair(
            form, buffered, exc_qq[e], exc_sigma[e], exc_eps[e], r2, buffer, power
        )
        dx, dy, dz = ax1 - bx1, ay1 - by1, az1 - bz1
        r2 = dx * dx + dy * dy + dz * dz
        lj1, el1 = exception_pair(
            form, buffered, exc_qq[e], exc_sigma[e], exc_eps[e], r2, buffer, power
        )
        delta += (lj1 - lj0) + (el1 - el0)
    return delta
