"""Ordinary pair terms within a cutoff, found with a cell list, and their change in a move.

Kernels of :mod:`torsionkit.kernels.energy.total` (``params``: kernels.energy.params) for a
force field with a cutoff: LJ (optionally switched) and reaction-field
Coulomb, pairs at or beyond the cutoff skipped, exceptions skipped (they are
summed by :mod:`torsionkit.kernels.energy.bonded`). Coordinates nm, energies kJ/mol,
float64; kernels validate nothing.

Both paths work in passes per atom position over the candidates of its
group of positions: a vectorised pass writes every candidate's r^2, exception
partners are set out of range, a scalar branch-free pass keeps those within
the cutoff (their cell-order slot and r^2 go into small contiguous buffers),
then a straight-line loop over the buffer evaluates the terms (vectorised by
LLVM). The formulas are those of `nonbonded.lj_coulomb`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.energy.nonbonded import R2_FLOOR

__all__ = [
    "delta_pairs_cutoff",
    "pairs_cells",
]

# Cells in a cell list are never more than this many per atom (and at most
# _MAX_CELLS in all): a sparse or very elongated system would otherwise
# allocate a huge empty grid.
_MAX_CELLS = 1 << 22
_CELLS_PER_ATOM = 16

# Cell sides as fractions of the cutoff. Columns (x, y) are searched one by
# one, so they are kept few; thin z layers let each column's z range be cut
# to the sphere around the point (or the box of positions), which keeps the
# candidates close to the atoms really in range.
_SIDE_XY = 0.5
_SIDE_Z = 0.125
# Moving-atom positions are grouped in cubes of this side (fraction of the
# cutoff): one column search per group, then one long branch-free pass per
# position over the group's candidates (short per-column loops mispredict).
_CLUSTER = 0.4


@njit(cache=True)
def _grid(xyz, side_xy, side_z):
    """Cell grid over the bounding box of xyz (M, 3), cells >= side_xy x side_xy x side_z.

    Returns (lo, side, dims, cell_start, order): atoms of cell c are
    order[cell_start[c]:cell_start[c + 1]] (indices into xyz); cells are
    numbered with z fastest, so a column's z cells are contiguous.
    """
    m = xyz.shape[0]
    lo = np.empty(3, dtype=np.float64)
    hi = np.empty(3, dtype=np.float64)
    for d in range(3):
        lo[d] = np.inf
        hi[d] = -np.inf
    for a in range(m):
        for d in range(3):
            v = np.float64(xyz[a, d])
            lo[d] = min(lo[d], v)
            hi[d] = max(hi[d], v)
    target = np.array([side_xy, side_xy, side_z])
    dims = np.ones(3, dtype=np.int64)
    side = np.empty(3, dtype=np.float64)
    cap = min(_MAX_CELLS, _CELLS_PER_ATOM * m + 64)
    for d in range(3):
        dims[d] = max(1, int((hi[d] - lo[d]) / target[d]))
    while dims[0] * dims[1] * dims[2] > cap:
        for d in range(3):
            dims[d] = max(1, dims[d] // 2)
    for d in range(3):
        side[d] = max((hi[d] - lo[d]) / dims[d], target[d])
    n_cells = dims[0] * dims[1] * dims[2]
    cell = np.empty(m, dtype=np.int64)
    cell_start = np.zeros(n_cells + 1, dtype=np.int64)
    for a in range(m):
        c = 0
        for d in range(3):
            k = min(int((np.float64(xyz[a, d]) - lo[d]) / side[d]), dims[d] - 1)
            c = c * dims[d] + k
        cell[a] = c
        cell_start[c + 1] += 1
    for c in range(n_cells):
        cell_start[c + 1] += cell_start[c]
    fill = cell_start[:-1].copy()
    order = np.empty(m, dtype=np.int64)
    for a in range(m):
        order[fill[cell[a]]] = a
        fill[cell[a]] += 1
    return lo, side, dims, cell_start, order


@njit(cache=True, inline="always")
def _clamp_cell(v, lo, inv_side, dim):
    """Cell index along one axis of coordinate v, clamped into [0, dim)."""
    return min(max(math.floor((v - lo) * inv_side), 0), dim - 1)


@njit(cache=True, inline="always")
def _slab_gap(lo_box, hi_box, x0, width, margin):
    """Distance from the interval [lo_box, hi_box] to the slab [x0, x0 + width], less margin."""
    gap = max(x0 - hi_box, lo_box - (x0 + width), 0.0)
    return max(gap - margin, 0.0)


@njit(cache=True, inline="always")
def _gather_box(bx0, bx1, by0, by1, bz0, bz1, cutoff, glo, side, dims, cell_start,
                x, y, z, lx, ly, lz, ls):  # fmt: skip
    """Copy the cell-order atoms within `cutoff` of a box into lx, ly, lz (slots in ls).

    Conservative: whole cells are taken, columns and z ranges cut to the
    sphere-swept box, with a small margin against rounding at cell borders.
    Returns how many were copied.
    """
    cut2 = cutoff * cutoff
    margin = 1e-6 * cutoff
    reach = cutoff + margin
    ix, iy, iz = 1.0 / side[0], 1.0 / side[1], 1.0 / side[2]
    gx0 = _clamp_cell(bx0 - reach, glo[0], ix, dims[0])
    gx1 = _clamp_cell(bx1 + reach, glo[0], ix, dims[0])
    gy0 = _clamp_cell(by0 - reach, glo[1], iy, dims[1])
    gy1 = _clamp_cell(by1 + reach, glo[1], iy, dims[1])
    nl = 0
    for gx in range(gx0, gx1 + 1):
        ddx = _slab_gap(bx0, bx1, glo[0] + gx * side[0], side[0], margin)
        for gy in range(gy0, gy1 + 1):
            ddy = _slab_gap(by0, by1, glo[1] + gy * side[1], side[1], margin)
            d2 = ddx * ddx + ddy * ddy
            if d2 >= cut2:
                continue
            hz = math.sqrt(cut2 - d2) + margin
            gz0 = _clamp_cell(bz0 - hz, glo[2], iz, dims[2])
            gz1 = _clamp_cell(bz1 + hz, glo[2], iz, dims[2])
            base = (gx * dims[1] + gy) * dims[2]
            for t in range(cell_start[base + gz0], cell_start[base + gz1 + 1]):
                lx[nl] = x[t]
                ly[nl] = y[t]
                lz[nl] = z[t]
                ls[nl] = t
                nl += 1
    return nl


@njit(cache=True, inline="always")
def _r2_pass(px, py, pz, lx, ly, lz, r2l):
    """r2l[t] = squared distance of (px, py, pz) to list entry t (vectorised)."""
    # Loops from a literal 0 over views: with a start of unknown sign numba
    # wraps negative indices, and LLVM turns the loads into gathers.
    for t in range(r2l.shape[0]):
        dx = px - lx[t]
        dy = py - ly[t]
        dz = pz - lz[t]
        r2l[t] = dx * dx + dy * dy + dz * dz


@njit(cache=True, inline="always")
def _compact(r2l, ls, cut2, idx, r2b):
    """Keep the list entries t with r2l[t] < cut2: slots ls[t] in idx, r^2 in r2b.

    Branch-free: every entry is written at the next free place and the place
    advances only when it is kept. Returns how many were kept.
    """
    cnt = 0
    for t in range(r2l.shape[0]):
        r2 = r2l[t]
        idx[cnt] = ls[t]
        r2b[cnt] = r2
        cnt += r2 < cut2
    return cnt


# Plain IEEE sums in source order, as in kernels.nonbonded (no fastmath: the
# copies of a compiled callee must agree bit for bit); LLVM still vectorises
# them as ordered reductions.
@njit(cache=True)
def _sums_rf(idx, r2b, n, h, s, q, hs_a, krf, crf):
    """Sums over the kept pairs of s_j (s6^2 - s6) and q_j (1/r + krf r^2 - crf)."""
    lj = 0.0
    el = 0.0
    for t in range(n):
        j = idx[t]
        r2 = max(r2b[t], R2_FLOOR)
        inv_r2 = 1.0 / r2
        sig = hs_a + h[j]
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        lj += s[j] * (s6 * s6 - s6)
        el += q[j] * (math.sqrt(inv_r2) + krf * r2 - crf)
    return lj, el


@njit(cache=True)
def _sums_rf_switch(idx, r2b, n, h, s, q, hs_a, krf, crf, switch, inv_width):
    """`_sums_rf` with LJ switched from `switch` to the cutoff (1 / width = inv_width)."""
    lj = 0.0
    el = 0.0
    for t in range(n):
        j = idx[t]
        r2 = max(r2b[t], R2_FLOOR)
        inv_r2 = 1.0 / r2
        sig = hs_a + h[j]
        s6 = sig * sig * inv_r2
        s6 = s6 * s6 * s6
        inv_r = math.sqrt(inv_r2)
        # x = 0 below the switch: the polynomial is then exactly 1.
        x = max(r2 * inv_r - switch, 0.0) * inv_width
        lj += s[j] * (s6 * s6 - s6) * (1.0 + x * x * x * (-10.0 + x * (15.0 - 6.0 * x)))
        el += q[j] * (inv_r + krf * r2 - crf)
    return lj, el


@njit(cache=True, inline="always")
def _pair_sums(idx, r2b, n, h, s, q, hs_a, s_a, q_a, cutoff, switch, krf, crf):
    """(LJ, Coulomb / coulomb constant) of one atom with the n kept pairs in idx, r2b."""
    if switch < cutoff:
        lj, el = _sums_rf_switch(
            idx, r2b, n, h, s, q, hs_a, krf, crf, switch, 1.0 / (cutoff - switch)
        )
    else:
        lj, el = _sums_rf(idx, r2b, n, h, s, q, hs_a, krf, crf)
    return 4.0 * s_a * lj, q_a * el


@njit(cache=True, inline="always")
def _columns(frame, atoms, hs, se, q, cols):
    """Columns x, y, z, half sigma, sqrt eps, charge: cols[:, t] of atom atoms[t]."""
    for t in range(atoms.shape[0]):
        b = atoms[t]
        cols[0, t] = frame[b, 0]
        cols[1, t] = frame[b, 1]
        cols[2, t] = frame[b, 2]
        cols[3, t] = hs[b]
        cols[4, t] = se[b]
        cols[5, t] = q[b]


@njit(cache=True)
def _cluster_pass(pos, atom_of, first_of, hs, se, q, offsets, partners, slot_of,
                  cutoff, switch, krf, crf, glo, side, dims, cell_start, cols,
                  lj_out, el_out):  # fmt: skip
    """Pair sums of each position pos[p] (atom atom_of[p]) with the gridded atoms.

    Gridded atoms are the cell-order columns `cols` (x, y, z, half sigma,
    sqrt eps, charge; slot_of maps an atom to its slot, -1 if not gridded);
    pos[p] pairs with slots >= first_of[p], not with its atom's exception
    partners. Positions are grouped in small cubes: the candidates of a
    group are gathered once (in slot order), then each position keeps those
    in range.
    Writes LJ to lj_out[p] and Coulomb (without the constant) to el_out[p].
    """
    k = cols.shape[1]
    x, y, z, h, s, qc = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    cut2 = cutoff * cutoff
    lst = np.empty((3, k), dtype=np.float64)
    ls = np.empty(k, dtype=np.int64)
    # List place of each slot in the current group's list (checked against ls
    # before use, so stale places of earlier groups are harmless).
    place = np.zeros(k, dtype=np.int64)
    r2l = np.empty(k, dtype=np.float64)
    # Unsigned slots: numba then does not wrap negative indices, which keeps
    # the selects out of the vectorised gathers in the sums.
    idx = np.empty(k, dtype=np.uint64)
    r2b = np.empty(k, dtype=np.float64)
    _plo, _pside, _pdims, pstart, porder = _grid(pos, _CLUSTER * cutoff, _CLUSTER * cutoff)
    for c in range(pstart.shape[0] - 1):
        if pstart[c] == pstart[c + 1]:
            continue
        bx0 = by0 = bz0 = np.inf
        bx1 = by1 = bz1 = -np.inf
        for u in range(pstart[c], pstart[c + 1]):
            p = porder[u]
            bx0 = min(bx0, pos[p, 0])
            bx1 = max(bx1, pos[p, 0])
            by0 = min(by0, pos[p, 1])
            by1 = max(by1, pos[p, 1])
            bz0 = min(bz0, pos[p, 2])
            bz1 = max(bz1, pos[p, 2])
        nl = _gather_box(bx0, bx1, by0, by1, bz0, bz1, cutoff, glo, side, dims, cell_start,
                         x, y, z, lst[0], lst[1], lst[2], ls)  # fmt: skip
        for t in range(nl):
            place[ls[t]] = t
        for u in range(pstart[c], pstart[c + 1]):
            p = porder[u]
            a = atom_of[p]
            s_a, q_a = se[a], q[a]
            if s_a == 0.0 and q_a == 0.0:
                lj_out[p] = 0.0
                el_out[p] = 0.0
                continue
            # The list is in slot order (columns in grid order, each a run of
            # contiguous cells), so the slots >= first are a tail of it.
            t0 = 0
            if first_of[p] > 0:
                t0 = np.searchsorted(ls[:nl], first_of[p])
            r2t = r2l[t0:nl]
            _r2_pass(pos[p, 0], pos[p, 1], pos[p, 2], lst[0, t0:nl], lst[1, t0:nl],
                     lst[2, t0:nl], r2t)  # fmt: skip
            # Exception partners in the tail are pushed out of range.
            for pp in range(offsets[a], offsets[a + 1]):
                sl = slot_of[partners[pp]]
                if sl >= 0:
                    t = place[sl]
                    if t >= t0 and t < nl and ls[t] == sl:
                        r2l[t] = np.inf
            cnt = _compact(r2t, ls[t0:nl], cut2, idx, r2b)
            lj, el = _pair_sums(idx, r2b, cnt, h, s, qc, hs[a], s_a, q_a, cutoff, switch, krf, crf)
            lj_out[p] = lj
            el_out[p] = el


@njit(cache=True)
def pairs_cells(params, frame, out):
    """Ordinary pairs within the cutoff, found with a cell list: O(N) for uniform density.

    Each atom is paired with the atoms after it in cell order, so each pair
    is counted once.
    """
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    offsets, partners = params.exc_offsets, params.exc_partner
    coulomb, cutoff, switch = params.coulomb, params.cutoff, params.switch
    krf, crf = params.krf, params.crf
    n = frame.shape[0]
    glo, side, dims, cell_start, order = _grid(frame, _SIDE_XY * cutoff, _SIDE_Z * cutoff)
    cols = np.empty((6, n), dtype=np.float64)
    _columns(frame, order, hs, se, q, cols)
    slot_of = np.empty(n, dtype=np.int64)
    for t in range(n):
        slot_of[order[t]] = t
    pos = np.empty((n, 3), dtype=np.float64)
    atom_of = np.arange(n)
    first_of = np.empty(n, dtype=np.int64)
    for a in range(n):
        for d in range(3):
            pos[a, d] = frame[a, d]
        first_of[a] = slot_of[a] + 1
    lj = np.empty(n, dtype=np.float64)
    el = np.empty(n, dtype=np.float64)
    _cluster_pass(pos, atom_of, first_of, hs, se, q, offsets, partners, slot_of,
                  cutoff, switch, krf, crf, glo, side, dims, cell_start, cols, lj, el)  # fmt: skip
    out[0] += lj.sum()
    out[1] += coulomb * el.sum()


@njit(cache=True)
def delta_pairs_cutoff(params, frame, moving, moving_mask, new_xyz):
    """Change of ordinary pairs moving x fixed within the cutoff when `moving` go to new_xyz.

    One streaming pass over the frame keeps the fixed atoms inside the box of
    the moving atoms (before and after) grown by the cutoff; these are put on
    a grid and each moving atom's position, before and after, is paired with
    them. Before and after sums are kept apart per atom, so a move to the same
    place gives exactly 0. Cost: O(N) box tests plus O(M x neighbours).
    """
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    offsets, partners = params.exc_offsets, params.exc_partner
    coulomb, cutoff, switch = params.coulomb, params.cutoff, params.switch
    krf, crf = params.krf, params.crf
    m = moving.shape[0]
    pos = np.empty((2 * m, 3), dtype=np.float64)
    atom_of = np.empty(2 * m, dtype=np.int64)
    lo = np.full(3, np.inf)
    hi = np.full(3, -np.inf)
    for r in range(m):
        a = moving[r]
        atom_of[r] = a
        atom_of[m + r] = a
        for d in range(3):
            pos[r, d] = frame[a, d]
            pos[m + r, d] = new_xyz[r, d]
            lo[d] = min(lo[d], pos[r, d], pos[m + r, d])
            hi[d] = max(hi[d], pos[r, d], pos[m + r, d])
    for d in range(3):
        lo[d] -= cutoff
        hi[d] += cutoff
    n = frame.shape[0]
    slot_of = np.full(n, -1, dtype=np.int64)
    k = 0
    for b in range(n):
        px, py, pz = frame[b, 0], frame[b, 1], frame[b, 2]
        inside = (px >= lo[0]) & (py >= lo[1]) & (pz >= lo[2])
        inside &= (px <= hi[0]) & (py <= hi[1]) & (pz <= hi[2])
        if inside and not moving_mask[b]:
            slot_of[b] = k
            k += 1
    if k == 0:
        return 0.0
    cand = np.empty(k, dtype=np.int64)
    cxyz = np.empty((k, 3), dtype=np.float64)
    for b in range(n):
        c = slot_of[b]
        if c >= 0:
            cand[c] = b
            for d in range(3):
                cxyz[c, d] = frame[b, d]
    glo, side, dims, cell_start, order = _grid(cxyz, _SIDE_XY * cutoff, _SIDE_Z * cutoff)
    for t in range(k):
        order[t] = cand[order[t]]
        slot_of[order[t]] = t
    cols = np.empty((6, k), dtype=np.float64)
    _columns(frame, order, hs, se, q, cols)
    first_of = np.zeros(2 * m, dtype=np.int64)
    lj = np.empty(2 * m, dtype=np.float64)
    el = np.empty(2 * m, dtype=np.float64)
    _cluster_pass(pos, atom_of, first_of, hs, se, q, offsets, partners, slot_of,
                  cutoff, switch, krf, crf, glo, side, dims, cell_start, cols, lj, el)  # fmt: skip
    total = 0.0
    for r in range(m):
        total += (lj[m + r] + coulomb * el[m + r]) - (lj[r] + coulomb * el[r])
    return total
