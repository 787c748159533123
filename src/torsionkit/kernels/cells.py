"""Ordinary pair terms within a cutoff, found with a cell list, and their change in a move.

Kernels of :mod:`torsionkit.kernels.energy` (``params`` layout there) for a
force field with a cutoff: LJ (optionally switched) and reaction-field
Coulomb, pairs at or beyond the cutoff skipped, exceptions skipped (they are
summed by :mod:`torsionkit.kernels.bonded`). Coordinates nm, energies
kJ/mol, float64; kernels validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.nonbonded import lj_coulomb

__all__ = [
    "delta_pairs_cutoff",
    "pairs_cells",
]

# Cells in a cell list are never more than this many per atom (and at most
# _MAX_CELLS in all): a sparse or very elongated system would otherwise
# allocate a huge empty grid.
_MAX_CELLS = 1 << 22


@njit(cache=True, inline="always")
def _is_partner(partners, lo, hi, b):
    """Whether b is in the sorted slice partners[lo:hi] (binary search)."""
    while lo < hi:
        mid = (lo + hi) >> 1
        p = partners[mid]
        if p == b:
            return True
        if p < b:
            lo = mid + 1
        else:
            hi = mid
    return False


@njit(cache=True)
def _grid(xyz, cutoff):
    """Cell grid of side >= cutoff over the bounding box of xyz (M, 3).

    Returns (lo, side, dims, cell_start, order): atoms of cell c are
    order[cell_start[c]:cell_start[c + 1]] (indices into xyz).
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
    dims = np.ones(3, dtype=np.int64)
    side = np.empty(3, dtype=np.float64)
    cap = min(_MAX_CELLS, 4 * m + 27)
    for d in range(3):
        dims[d] = max(1, int((hi[d] - lo[d]) / cutoff))
    while dims[0] * dims[1] * dims[2] > cap:
        for d in range(3):
            dims[d] = max(1, dims[d] // 2)
    for d in range(3):
        side[d] = max((hi[d] - lo[d]) / dims[d], cutoff)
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
def _cell_of(x, y, z, lo, side, dims):
    """Integer cell coordinates of a point, clamped into the grid."""
    cx = min(max(int((x - lo[0]) / side[0]), 0), dims[0] - 1)
    cy = min(max(int((y - lo[1]) / side[1]), 0), dims[1] - 1)
    cz = min(max(int((z - lo[2]) / side[2]), 0), dims[2] - 1)
    return cx, cy, cz


@njit(cache=True)
def pairs_cells(params, frame, out):
    """Ordinary pairs within the cutoff, found with a cell list: O(N) for uniform density."""
    hs, se, q = params[0], params[1], params[2]
    offsets, partners = params[7], params[8]
    coulomb, cutoff, switch, krf, crf = params[22], params[23], params[24], params[25], params[26]
    cut2 = cutoff * cutoff
    _lo, _side, dims, cell_start, order = _grid(frame, cutoff)
    n = frame.shape[0]
    # Coordinates in cell order keep the inner loop on contiguous memory.
    sx = np.empty((n, 3), dtype=np.float64)
    for s in range(n):
        for d in range(3):
            sx[s, d] = frame[order[s], d]
    lj_sum = 0.0
    el_sum = 0.0
    for cx in range(dims[0]):
        for cy in range(dims[1]):
            for cz in range(dims[2]):
                c = (cx * dims[1] + cy) * dims[2] + cz
                for s in range(cell_start[c], cell_start[c + 1]):
                    i = order[s]
                    xi, yi, zi = sx[s, 0], sx[s, 1], sx[s, 2]
                    for nx in range(max(cx - 1, 0), min(cx + 2, dims[0])):
                        for ny in range(max(cy - 1, 0), min(cy + 2, dims[1])):
                            for nz in range(max(cz - 1, 0), min(cz + 2, dims[2])):
                                c2 = (nx * dims[1] + ny) * dims[2] + nz
                                for s2 in range(cell_start[c2], cell_start[c2 + 1]):
                                    j = order[s2]
                                    if j <= i:
                                        continue
                                    dx = xi - sx[s2, 0]
                                    dy = yi - sx[s2, 1]
                                    dz = zi - sx[s2, 2]
                                    r2 = dx * dx + dy * dy + dz * dz
                                    if r2 >= cut2:
                                        continue
                                    if _is_partner(partners, offsets[i], offsets[i + 1], j):
                                        continue
                                    lj, el = lj_coulomb(
                                        hs[i], hs[j], se[i], se[j], q[i], q[j],
                                        r2, coulomb, cutoff, switch, krf, crf,
                                    )  # fmt: skip
                                    lj_sum += lj
                                    el_sum += el
    out[0] += lj_sum
    out[1] += el_sum


@njit(cache=True)
def delta_pairs_cutoff(params, frame, moving, moving_mask, old_xyz, new_xyz):
    """Change of ordinary pairs moving x fixed within the cutoff.

    One streaming pass over the frame keeps the fixed atoms inside the box of
    the moving atoms (before and after) grown by the cutoff; a grid of cells
    of about half the cutoff over those candidates is then searched around
    each moving atom, before and after. Cost: O(N) box tests plus
    O(M x neighbours), whatever N is.
    """
    hs, se, q = params[0], params[1], params[2]
    offsets, partners = params[7], params[8]
    coulomb, cutoff, switch, krf, crf = params[22], params[23], params[24], params[25], params[26]
    cut2 = cutoff * cutoff
    m = moving.shape[0]
    lo = np.empty(3, dtype=np.float64)
    hi = np.empty(3, dtype=np.float64)
    for d in range(3):
        lo[d] = np.inf
        hi[d] = -np.inf
    for r in range(m):
        for d in range(3):
            lo[d] = min(lo[d], old_xyz[r, d], new_xyz[r, d])
            hi[d] = max(hi[d], old_xyz[r, d], new_xyz[r, d])
    for d in range(3):
        lo[d] -= cutoff
        hi[d] += cutoff
    n = frame.shape[0]
    cand = np.empty(n, dtype=np.int64)
    k = 0
    for b in range(n):
        x, y, z = frame[b, 0], frame[b, 1], frame[b, 2]
        if x < lo[0] or y < lo[1] or z < lo[2] or x > hi[0] or y > hi[1] or z > hi[2]:
            continue
        if moving_mask[b]:
            continue
        cand[k] = b
        k += 1
    if k == 0:
        return 0.0
    cxyz = np.empty((k, 3), dtype=np.float64)
    for c in range(k):
        for d in range(3):
            cxyz[c, d] = frame[cand[c], d]
    glo, side, dims, cell_start, order = _grid(cxyz, 0.5 * cutoff)
    reach = np.empty(3, dtype=np.int64)
    for d in range(3):
        reach[d] = min(math.ceil(cutoff / side[d]), dims[d])
    # Candidates in cell order, so each cell's atoms are contiguous in memory.
    sx = np.empty((k, 3), dtype=np.float64)
    sb = np.empty(k, dtype=np.int64)
    for s in range(k):
        sb[s] = cand[order[s]]
        for d in range(3):
            sx[s, d] = cxyz[order[s], d]
    total = 0.0
    for r in range(m):
        a = moving[r]
        lo_p, hi_p = offsets[a], offsets[a + 1]
        hs_a, se_a, q_a = hs[a], se[a], q[a]
        for which in range(2):
            if which == 0:
                px, py, pz, sign = old_xyz[r, 0], old_xyz[r, 1], old_xyz[r, 2], -1.0
            else:
                px, py, pz, sign = new_xyz[r, 0], new_xyz[r, 1], new_xyz[r, 2], 1.0
            cx, cy, cz = _cell_of(px, py, pz, glo, side, dims)
            part = 0.0
            for gx in range(max(cx - reach[0], 0), min(cx + reach[0] + 1, dims[0])):
                for gy in range(max(cy - reach[1], 0), min(cy + reach[1] + 1, dims[1])):
                    base = (gx * dims[1] + gy) * dims[2]
                    g0 = base + max(cz - reach[2], 0)
                    g1 = base + min(cz + reach[2] + 1, dims[2])
                    for s in range(cell_start[g0], cell_start[g1]):
                        dx = px - sx[s, 0]
                        dy = py - sx[s, 1]
                        dz = pz - sx[s, 2]
                        r2 = dx * dx + dy * dy + dz * dz
                        if r2 >= cut2:
                            continue
                        b = sb[s]
                        if _is_partner(partners, lo_p, hi_p, b):
                            continue
                        lj, el = lj_coulomb(
                            hs_a, hs[b], se_a, se[b], q_a, q[b],
                            r2, coulomb, cutoff, switch, krf, crf,
                        )  # fmt: skip
                        part += lj + el
            total += sign * part
    return total
