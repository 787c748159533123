"""Ordinary LJ and Coulomb pair terms with no cutoff, and their change in a move.

Kernels of :mod:`torsionkit.kernels.energy.total` (``params``: kernels.energy.params): the
all-pairs sum of one frame, vectorised rows or a scalar double loop for
small systems, and the moving x fixed pair sum of a rigid move. Also the
energy of one ordinary pair, shared with the cutoff paths of
:mod:`torsionkit.kernels.energy.cells`. Coordinates nm, energies kJ/mol, float64;
kernels validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

__all__ = [
    "MIN_VECTOR_ROW",
    "PAD",
    "R2_FLOOR",
    "delta_pairs_all",
    "delta_pairs_all_apart",
    "lj_columns",
    "lj_coulomb",
    "pairs_all",
    "pairs_all_scalar",
    "pairs_all_scalar_apart",
]

#: Squared pair distances are floored here (nm^2, i.e. r >= 1e-3 nm): coincident
#: atoms then cost a huge finite energy instead of inf or nan (inf - inf).
R2_FLOOR = 1e-6


# Inner pair loops of the no-cutoff paths: straight-line code over contiguous
# float64 columns, so LLVM vectorises them. Their arithmetic is plain IEEE,
# with no fastmath flag: a compiled callee such as `delta_pairs_all` exists in
# several copies (its own, and one linked into each kernel calling it, which
# numba's cache stores with that kernel), and with reassoc (or contract, arcp)
# LLVM may order or fuse the copies' sums differently, so the same kernel gave
# results ~1 ulp apart depending on whether it was compiled in the process or
# loaded from the cache. Now every copy adds in source order, bit for bit; the
# loops are still vectorised (terms 4 wide, then added in order) because the
# kernels package turns on LLVM's ordered reductions (kernels/__init__.py).
# Exception partners are masked with a weight of 0 rather than subtracted
# afterwards: an excluded 1-2 pair's ordinary LJ (~1e6 kJ/mol, ~1e30 at
# coincidence) never enters a sum.


# Work space of delta_energy is one float64 array; its columns are padded to
# a multiple of this many entries (weight 0), so LLVM's vector loop (4 lanes,
# interleaved 4 ways) covers every fixed atom and no scalar remainder is run.
PAD = 16


@njit(cache=True, inline="always")
def lj_coulomb(hs_i, hs_j, se_i, se_j, q_i, q_j, r2, coulomb, cutoff, switch, krf, crf):
    """LJ and Coulomb energy of one ordinary pair at squared distance r2."""
    if cutoff > 0.0 and r2 >= cutoff * cutoff:
        return 0.0, 0.0
    r2 = max(r2, R2_FLOOR)
    # One division and one square root per pair: everything else is products.
    inv_r2 = 1.0 / r2
    eps = se_i * se_j
    lj = 0.0
    if eps != 0.0:
        sig = hs_i + hs_j
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        lj = 4.0 * eps * (s6 * s6 - s6)
        if cutoff > 0.0 and switch < cutoff:
            r = math.sqrt(r2)
            if r > switch:
                x = (r - switch) / (cutoff - switch)
                lj *= 1.0 + x * x * x * (-10.0 + x * (15.0 - 6.0 * x))
    qq = q_i * q_j
    el = 0.0
    if qq != 0.0:
        inv_r = math.sqrt(inv_r2)
        el = coulomb * qq * (inv_r + krf * r2 - crf) if cutoff > 0.0 else coulomb * qq * inv_r
    return lj, el


@njit(cache=True, inline="always")
def _row_lj_el(xi, yi, zi, hi, x, y, z, h, s, q, w, lo, hi_j):
    """Sums over j in [lo, hi_j) of w s_j (s6^2 - s6) and w q_j / r (no cutoff).

    The index is unsigned: with a signed start numba wraps negative indices,
    and LLVM then gathered the columns instead of loading them.
    """
    lj = 0.0
    el = 0.0
    for j in range(np.uint64(lo), np.uint64(hi_j)):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        inv_r2 = 1.0 / r2
        sig = hi + h[j]
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        lj += w[j] * s[j] * (s6 * s6 - s6)
        el += w[j] * q[j] * math.sqrt(inv_r2)
    return lj, el


# Hand-specialised twins of _row_lj_el, kept (not one body with flags): each does
# only the divisions and roots it needs, in its own formula, whose last bits the
# Monte Carlo chains of uncharged or LJ-free atoms and reference.ordered_pairs pin.
@njit(cache=True, inline="always")
def _row_lj(xi, yi, zi, hi, x, y, z, h, s, w, lo, hi_j):
    """`_row_lj_el` without Coulomb (uncharged atom i)."""
    lj = 0.0
    for j in range(np.uint64(lo), np.uint64(hi_j)):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        sig = hi + h[j]
        s6 = sig * sig / r2
        s6 = s6 * s6 * s6
        lj += w[j] * s[j] * (s6 * s6 - s6)
    return lj


@njit(cache=True, inline="always")
def _row_el(xi, yi, zi, x, y, z, q, w, lo, hi_j):
    """`_row_lj_el` without LJ (atom i with epsilon 0)."""
    el = 0.0
    for j in range(np.uint64(lo), np.uint64(hi_j)):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        el += w[j] * q[j] / math.sqrt(r2)
    return el


@njit(cache=True, inline="always")
def _move_lj_el(ox, oy, oz, nx, ny, nz, hi, x, y, z, h, s, q, w, n):
    """Before/after sums of `_row_lj_el` over [0, n): (lj_old, lj_new, el_old, el_new).

    Old and new sums are kept apart (not one sum of differences), so a move to
    the same place gives exactly 0; with exceptions masked, no term is large.
    """
    lj0 = 0.0
    lj1 = 0.0
    el0 = 0.0
    el1 = 0.0
    for j in range(n):
        dx = ox - x[j]
        dy = oy - y[j]
        dz = oz - z[j]
        r2o = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        dx = nx - x[j]
        dy = ny - y[j]
        dz = nz - z[j]
        r2n = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        inv_o = 1.0 / r2o
        inv_n = 1.0 / r2n
        sig = hi + h[j]
        sig2 = sig * sig
        so = sig2 * inv_o
        so = so * so * so
        sn = sig2 * inv_n
        sn = sn * sn * sn
        ws = w[j] * s[j]
        wq = w[j] * q[j]
        lj0 += ws * (so * so - so)
        lj1 += ws * (sn * sn - sn)
        el0 += wq * math.sqrt(inv_o)
        el1 += wq * math.sqrt(inv_n)
    return lj0, lj1, el0, el1


# Twins of _move_lj_el, kept for the reason of _row_lj's.
@njit(cache=True, inline="always")
def _move_lj(ox, oy, oz, nx, ny, nz, hi, x, y, z, h, s, w, n):
    """`_move_lj_el` without Coulomb: (lj_old, lj_new)."""
    lj0 = 0.0
    lj1 = 0.0
    for j in range(n):
        dx = ox - x[j]
        dy = oy - y[j]
        dz = oz - z[j]
        r2o = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        dx = nx - x[j]
        dy = ny - y[j]
        dz = nz - z[j]
        r2n = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        sig = hi + h[j]
        sig2 = sig * sig
        so = sig2 / r2o
        so = so * so * so
        sn = sig2 / r2n
        sn = sn * sn * sn
        ws = w[j] * s[j]
        lj0 += ws * (so * so - so)
        lj1 += ws * (sn * sn - sn)
    return lj0, lj1


@njit(cache=True, inline="always")
def _move_el(ox, oy, oz, nx, ny, nz, x, y, z, q, w, n):
    """`_move_lj_el` without LJ: (el_old, el_new)."""
    el0 = 0.0
    el1 = 0.0
    for j in range(n):
        dx = ox - x[j]
        dy = oy - y[j]
        dz = oz - z[j]
        r2o = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        dx = nx - x[j]
        dy = ny - y[j]
        dz = nz - z[j]
        r2n = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        wq = w[j] * q[j]
        el0 += wq / math.sqrt(r2o)
        el1 += wq / math.sqrt(r2n)
    return el0, el1


# Rows shorter than this run scalar with the exceptions skipped: LLVM's vector
# loop (4 lanes x 4 interleaved) would leave them to its scalar remainder
# anyway, and masked exception pairs would then cost as much as real ones.
MIN_VECTOR_ROW = 32


@njit(cache=True, inline="always")
def _row_skipping(x, y, z, h, s, q, offsets, partners, i):
    """Row i of the pair sum (j > i), scalar, exceptions skipped: (sum s_j (..), sum q_j / r)."""
    xi, yi, zi, hi, s_i, q_i = x[i], y[i], z[i], h[i], s[i], q[i]
    ptr = offsets[i]
    end = offsets[i + 1]
    while ptr < end and partners[ptr] <= i:
        ptr += 1
    lj = 0.0
    el = 0.0
    for j in range(i + 1, x.shape[0]):
        if ptr < end and partners[ptr] == j:
            ptr += 1
            continue
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        inv_r2 = 1.0 / r2
        if s_i != 0.0:
            sig = hi + h[j]
            s6 = sig * sig * inv_r2
            s6 = s6 * s6 * s6
            lj += s[j] * (s6 * s6 - s6)
        if q_i != 0.0:
            el += q[j] * math.sqrt(inv_r2)
    return s_i * lj, q_i * el


# A twin of pairs_all, kept: below ~64 atoms gathering columns costs more than
# it saves, and small molecules' energies keep the bits of this per-pair formula.
# Inlined into the form-specialised energy (the Monte Carlo loop's), as delta_pairs_all is.
@njit(cache=True, inline="always")
def pairs_all_scalar(params, frame, out):
    """Ordinary pairs by the scalar double loop, exceptions skipped: fastest below ~64 atoms.

    No cutoff (a force field with one takes ``cells.pairs_cells``): the cutoff
    arguments of `lj_coulomb` are literal zeros, so LLVM drops its cutoff code.
    """
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    offsets, partners = params.exc_offsets, params.exc_partner
    coulomb = params.coulomb
    n = frame.shape[0]
    lj_sum = 0.0
    el_sum = 0.0
    for i in range(n):
        xi = np.float64(frame[i, 0])
        yi = np.float64(frame[i, 1])
        zi = np.float64(frame[i, 2])
        ptr = offsets[i]
        end = offsets[i + 1]
        while ptr < end and partners[ptr] <= i:
            ptr += 1
        for j in range(i + 1, n):
            if ptr < end and partners[ptr] == j:
                ptr += 1
                continue
            dx = xi - frame[j, 0]
            dy = yi - frame[j, 1]
            dz = zi - frame[j, 2]
            lj, el = lj_coulomb(
                hs[i], hs[j], se[i], se[j], q[i], q[j],
                dx * dx + dy * dy + dz * dz, coulomb, 0.0, 0.0, 0.0, 0.0,
            )  # fmt: skip
            lj_sum += lj
            el_sum += el
    out[0] += lj_sum
    out[1] += el_sum


# The separately compiled twins below serve the energy that picks its pair form at
# run time (energy.total's energy_components and delta_energy_into): the relax
# kernels calling it inline much else, and their first compile took ~10% longer
# with these two inlined too.
@njit(cache=True)
def pairs_all_scalar_apart(params, frame, out):
    """`pairs_all_scalar` compiled as a callee of its own (not inlined)."""
    pairs_all_scalar(params, frame, out)


@njit(cache=True, inline="always")
def lj_columns(params, frame, buf):
    """Rows 0-6 of buf (>= 7, N), filled: x, y, z, half sigma, sqrt eps, charge, weight.

    Every atom's, as contiguous columns for the vectorised LJ rows; the weight
    is 1 (a row sets its atom's exception partners to 0 while it runs).
    """
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    x, y, z, h, s, qc, w = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6]
    for a in range(frame.shape[0]):
        x[a] = frame[a, 0]
        y[a] = frame[a, 1]
        z[a] = frame[a, 2]
        h[a] = hs[a]
        s[a] = se[a]
        qc[a] = q[a]
        w[a] = 1.0
    return x, y, z, h, s, qc, w


@njit(cache=True)
def pairs_all(params, frame, out):
    """Ordinary pairs by the exact double loop (no cutoff): O(N^2), vectorised rows.

    Columns x, y, z, half sigma, sqrt eps, charge and a weight are gathered
    once; row i runs over j > i with the weight 0 on i's exception partners.
    """
    offsets, partners = params.exc_offsets, params.exc_partner
    n = frame.shape[0]
    buf = np.empty((7, n), dtype=np.float64)
    x, y, z, h, s, qc, w = lj_columns(params, frame, buf)
    lj_sum = 0.0
    el_sum = 0.0
    for i in range(n - 1):
        s_i = s[i]
        q_i = qc[i]
        if s_i == 0.0 and q_i == 0.0:
            continue
        if n - i - 1 < MIN_VECTOR_ROW:
            lj, el = _row_skipping(x, y, z, h, s, qc, offsets, partners, i)
            lj_sum += lj
            el_sum += el
            continue
        for p in range(offsets[i], offsets[i + 1]):
            w[partners[p]] = 0.0
        if q_i == 0.0:
            lj_sum += s_i * _row_lj(x[i], y[i], z[i], h[i], x, y, z, h, s, w, i + 1, n)
        elif s_i == 0.0:
            el_sum += q_i * _row_el(x[i], y[i], z[i], x, y, z, qc, w, i + 1, n)
        else:
            lj, el = _row_lj_el(x[i], y[i], z[i], h[i], x, y, z, h, s, qc, w, i + 1, n)
            lj_sum += s_i * lj
            el_sum += q_i * el
        for p in range(offsets[i], offsets[i + 1]):
            w[partners[p]] = 1.0
    out[0] += 4.0 * lj_sum
    out[1] += params.coulomb * el_sum


# Inlined: numba optimises and compiles a separate callee again inside every
# kernel it is linked into (the main job's first run compiled this one three times).
@njit(cache=True, inline="always")
def delta_pairs_all(hs, se, q, offsets, partners, frame, moving, moving_mask, new_xyz, buf,
                    charged):  # fmt: skip
    """Change of ordinary pairs moving x fixed, every pair (no cutoff): O(M (N - M)).

    The fixed atoms are gathered once into the contiguous columns buf[0:7]
    (x, y, z, half sigma, sqrt eps, charge, weight), padded with weight-0
    entries to a multiple of `PAD`; buf[7] holds each fixed atom's column
    (its moving entries, the row in `moving`, are set by the caller and left
    alone). Each moving atom then runs one vectorised loop over the columns,
    before and after, with the weight 0 on its fixed exception partners.
    Returns (4 lj, el) with el still to be multiplied by the Coulomb constant.
    `charged` None says no atom has a charge (`q` all 0): the Coulomb loops
    are then not compiled; True leaves it to each atom's charge.
    """
    n = frame.shape[0]
    x, y, z, h, s, qc, w, slot = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6], buf[7]
    k = 0
    for b in range(n):
        if moving_mask[b]:
            continue
        slot[b] = k
        x[k] = frame[b, 0]
        y[k] = frame[b, 1]
        z[k] = frame[b, 2]
        h[k] = hs[b]
        s[k] = se[b]
        qc[k] = q[b]
        w[k] = 1.0
        k += 1
    kp = (k + PAD - 1) // PAD * PAD
    for c in range(k, kp):
        x[c] = 0.0
        y[c] = 0.0
        z[c] = 0.0
        h[c] = 0.0
        s[c] = 0.0
        qc[c] = 0.0
        w[c] = 0.0
    lj = 0.0
    el = 0.0
    for m in range(moving.shape[0]):
        a = moving[m]
        s_a = se[a]
        q_a = q[a]
        if s_a == 0.0 and q_a == 0.0:
            continue
        for p in range(offsets[a], offsets[a + 1]):
            b = partners[p]
            if not moving_mask[b]:
                w[int(slot[b])] = 0.0
        ox, oy, oz = np.float64(frame[a, 0]), np.float64(frame[a, 1]), np.float64(frame[a, 2])
        nx = np.float64(new_xyz[m, 0])
        ny = np.float64(new_xyz[m, 1])
        nz = np.float64(new_xyz[m, 2])
        if charged is None or q_a == 0.0:
            lj0, lj1 = _move_lj(ox, oy, oz, nx, ny, nz, hs[a], x, y, z, h, s, w, kp)
            lj += s_a * (lj1 - lj0)
        elif s_a == 0.0:
            el0, el1 = _move_el(ox, oy, oz, nx, ny, nz, x, y, z, qc, w, kp)
            el += q_a * (el1 - el0)
        else:
            lj0, lj1, el0, el1 = _move_lj_el(
                ox, oy, oz, nx, ny, nz, hs[a], x, y, z, h, s, qc, w, kp
            )
            lj += s_a * (lj1 - lj0)
            el += q_a * (el1 - el0)
        for p in range(offsets[a], offsets[a + 1]):
            b = partners[p]
            if not moving_mask[b]:
                w[int(slot[b])] = 1.0
    return 4.0 * lj, el


@njit(cache=True)
def delta_pairs_all_apart(hs, se, q, offsets, partners, frame, moving, moving_mask, new_xyz, buf):
    """`delta_pairs_all` compiled as a callee of its own (see `pairs_all_scalar_apart`)."""
    return delta_pairs_all(
        hs, se, q, offsets, partners, frame, moving, moving_mask, new_xyz, buf, True
    )
