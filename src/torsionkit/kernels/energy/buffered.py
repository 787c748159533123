"""MMFF94's pair forms: buffered 14-7 van der Waals and buffered Coulomb, in a frame and a move.

Kernels of :mod:`torsionkit.kernels.energy.total` for ``params.pair_form ==
PAIR_BUFFERED_14_7`` (members in :mod:`torsionkit.kernels.energy.params`).
A pair at distance R (nm) with R* and epsilon from the per-type tables
(``vdw_rstar[vdw_type[i], vdw_type[j]]``, ``vdw_eps[...]``) has

    E_vdw = eps (1.07 R* / (R + 0.07 R*))^7 (1.12 R*^7 / (R^7 + 0.12 R*^7) - 2)
    E_el  = coulomb q_i q_j / (R + elec_buffer)^elec_power

(Halgren, J. Comput. Chem. 17, 490 (1996); ``coulomb`` already holds MMFF's
332.0716 kcal/mol Angstrom over the dielectric constant, in kJ/mol nm^n).
Exceptions: pure exclusions (1-2, 1-3 pairs) have all-zero parameters; 1-4
pairs carry their own R* (``exc_sigma``), epsilon (``exc_eps``) and charge
product times ``coulomb`` (``exc_qq``, MMFF's 0.75 scale folded in), with the
same two forms. There is no cutoff. Scalar loops, float64; nothing is validated.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.energy.nonbonded import R2_FLOOR

__all__ = [
    "DIVISOR_FLOOR",
    "buffered_constants",
    "buffered_exceptions",
    "buffered_pair",
    "buffered_pair_folded",
    "buffered_pairs",
    "delta_buffered_pairs",
]


#: Floor of the one divisor of `buffered_pair`, never reached (at the floor of r
#: and R* = 0 the divisor is ~1e-47): it shows LLVM the divisor is not 0, so that
#: a loop of pairs is vectorised (numba checks every float division by 0 otherwise).
DIVISOR_FLOOR = 1e-300


@njit(cache=True, inline="always")
def buffered_constants(rstar, eps):
    """(R*^7, eps (1.07 R*)^7) of a pair type: the constants of `buffered_pair_folded`."""
    rs2 = rstar * rstar
    rs7 = rs2 * rs2 * rs2 * rstar
    k = 1.07 * rstar
    k7 = k * k * k
    k7 = k7 * k7 * k
    return rs7, eps * k7


@njit(cache=True, inline="always")
def buffered_pair(rstar, eps, qq, r2, buffer, power):
    """(vdW, Coulomb) of one pair at squared distance r2: `qq` includes the Coulomb constant.

    With P = R + 0.07 R*, G = R^7 + 0.12 R*^7 and D = (R + buffer)^power,
    vdW = eps (1.07 R*)^7 (1.12 R*^7 - 2 G) / (P^7 G) and Coulomb = qq / D are
    scaled from one division, 1 / (P^7 G D): divisions and the square root
    bound the pair loops. No branch: a zero eps or qq gives an exact 0 term,
    and the same straight-line code serves the vectorised pair-cache rows.
    """
    rs7, ek7 = buffered_constants(rstar, eps)
    return buffered_pair_folded(rstar, rs7, ek7, qq, r2, buffer, power)


@njit(cache=True, inline="always")
def buffered_pair_folded(rstar, rs7, ek7, qq, r2, buffer, power):
    """`buffered_pair` from the pair type's `buffered_constants` (the same bits).

    Loops over many pairs of few types (the pair cache's rows) read the
    constants from a table instead of computing ten products per pair.
    """
    r2 = max(r2, R2_FLOOR)
    r = math.sqrt(r2)
    # seventh powers by multiplication: x**7 is a call to pow, ~4x the cost of the rest
    r7 = r2 * r2 * r2 * r
    p = r + 0.07 * rstar
    p7 = p * p * p
    p7 = p7 * p7 * p
    g = r7 + 0.12 * rs7
    d = r + buffer
    d = d if power == 1 else d * d
    pg = p7 * g
    inv = 1.0 / max(pg * d, DIVISOR_FLOOR)
    return ek7 * (1.12 * rs7 - 2.0 * g) * d * inv, qq * pg * inv


@njit(cache=True)
def buffered_pairs(params, frame, out):
    """Add the ordinary pairs' vdW to out[0] and Coulomb to out[1] (exceptions skipped)."""
    vt, rstar, eps, q = params.vdw_type, params.vdw_rstar, params.vdw_eps, params.charge
    offsets, partners = params.exc_offsets, params.exc_partner
    coulomb, buffer, power = params.coulomb, params.elec_buffer, params.elec_power
    n = frame.shape[0]
    vdw_sum = 0.0
    el_sum = 0.0
    for i in range(n):
        ptr = offsets[i]
        end = offsets[i + 1]
        while ptr < end and partners[ptr] <= i:
            ptr += 1
        ti = vt[i]
        for j in range(i + 1, n):
            if ptr < end and partners[ptr] == j:
                ptr += 1
                continue
            dx = np.float64(frame[i, 0]) - np.float64(frame[j, 0])
            dy = np.float64(frame[i, 1]) - np.float64(frame[j, 1])
            dz = np.float64(frame[i, 2]) - np.float64(frame[j, 2])
            vdw, el = buffered_pair(
                rstar[ti, vt[j]], eps[ti, vt[j]], coulomb * q[i] * q[j],
                dx * dx + dy * dy + dz * dz, buffer, power,
            )  # fmt: skip
            vdw_sum += vdw
            el_sum += el
    out[0] += vdw_sum
    out[1] += el_sum


@njit(cache=True)
def buffered_exceptions(params, frame, out):
    """Add the exceptions' vdW to out[2] and Coulomb to out[3]."""
    pairs, qq, rstar, eps = params.exc_pairs, params.exc_qq, params.exc_sigma, params.exc_eps
    buffer, power = params.elec_buffer, params.elec_power
    vdw_sum = 0.0
    el_sum = 0.0
    for e in range(pairs.shape[0]):
        if qq[e] == 0.0 and eps[e] == 0.0:
            continue
        a, b = pairs[e, 0], pairs[e, 1]
        dx = np.float64(frame[a, 0]) - np.float64(frame[b, 0])
        dy = np.float64(frame[a, 1]) - np.float64(frame[b, 1])
        dz = np.float64(frame[a, 2]) - np.float64(frame[b, 2])
        vdw, el = buffered_pair(rstar[e], eps[e], qq[e], dx * dx + dy * dy + dz * dz, buffer, power)
        vdw_sum += vdw
        el_sum += el
    out[2] += vdw_sum
    out[3] += el_sum


@njit(cache=True)
def delta_buffered_pairs(params, frame, moving, moving_mask, new_xyz):
    """Change of every pair term (ordinary and exceptions) between a moving and a fixed atom.

    `moving` (M,) go rigidly to `new_xyz` (M, 3); `moving_mask` (N,) is 1 on
    them. Before and after are summed apart, so a move to the same place
    gives exactly 0. Cost O(M (N - M)).
    """
    vt, rstar, eps, q = params.vdw_type, params.vdw_rstar, params.vdw_eps, params.charge
    offsets, partners, exc_id = params.exc_offsets, params.exc_partner, params.exc_id
    exc_qq, exc_rstar, exc_eps = params.exc_qq, params.exc_sigma, params.exc_eps
    coulomb, buffer, power = params.coulomb, params.elec_buffer, params.elec_power
    n = frame.shape[0]
    before = 0.0
    after = 0.0
    for m in range(moving.shape[0]):
        a = moving[m]
        ta = vt[a]
        ax, ay, az = np.float64(frame[a, 0]), np.float64(frame[a, 1]), np.float64(frame[a, 2])
        nx, ny, nz = np.float64(new_xyz[m, 0]), np.float64(new_xyz[m, 1]), np.float64(new_xyz[m, 2])
        ptr = offsets[a]
        end = offsets[a + 1]
        for b in range(n):
            if ptr < end and partners[ptr] == b:
                e = exc_id[ptr]
                ptr += 1
                r_ab, e_ab, qq_ab = exc_rstar[e], exc_eps[e], exc_qq[e]
            else:
                r_ab, e_ab, qq_ab = rstar[ta, vt[b]], eps[ta, vt[b]], coulomb * q[a] * q[b]
            if moving_mask[b] or (qq_ab == 0.0 and e_ab == 0.0):
                continue
            bx, by, bz = np.float64(frame[b, 0]), np.float64(frame[b, 1]), np.float64(frame[b, 2])
            dx, dy, dz = ax - bx, ay - by, az - bz
            vdw, el = buffered_pair(r_ab, e_ab, qq_ab, dx * dx + dy * dy + dz * dz, buffer, power)
            before += vdw + el
            dx, dy, dz = nx - bx, ny - by, nz - bz
            vdw, el = buffered_pair(r_ab, e_ab, qq_ab, dx * dx + dy * dy + dz * dz, buffer, power)
            after += vdw + el
    return after - before
