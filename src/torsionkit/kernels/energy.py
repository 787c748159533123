"""Energy of a conformation, and its change when one side of a torsion turns.

Every kernel takes the force field as one argument, ``params``, the tuple
built by :meth:`torsionkit.ForceField.kernel_params` (the built-in steric
model and OpenMM imports give the same layout, so one compiled loop serves
both). Coordinates are nm, energies kJ/mol, arithmetic float64. Kernels
validate nothing.

Layout of ``params`` (N atoms, E exceptions, T torsion terms, C CMAP terms)::

     0 half_sigma   (N,)   sigma_i / 2, so sigma_ij = h_i + h_j (Lorentz)
     1 sqrt_eps     (N,)   sqrt(epsilon_i), so eps_ij = s_i s_j (Berthelot)
     2 charge       (N,)   e; Coulomb energy is coulomb * q_i q_j / r
     3 exc_pairs    (E, 2) pairs taken out of the ordinary pair sum (a < b)
     4 exc_qq       (E,)   coulomb * chargeProd of the exception
     5 exc_sigma    (E,)
     6 exc_eps      (E,)   epsilon of the exception (0 for a pure exclusion)
     7 exc_offsets  (N+1,) per-atom rows of the exception graph, both ways:
     8 exc_partner         partners of atom a are exc_partner[exc_offsets[a]:
     9 exc_id              exc_offsets[a+1]] (sorted), exception ids in exc_id
    10 tor_atoms    (T, 4)
    11 tor_n        (T,)   periodicity (float)
    12 tor_phase    (T,)   radians
    13 tor_k        (T,)   kJ/mol; E = k (1 + cos(n phi - phase))
    14 tor_offsets  (N+1,) per-atom rows of torsion term ids
    15 tor_ids
    16 cmap_atoms   (C, 8) two quartets: phi atoms then psi atoms
    17 cmap_map     (C,)   which map
    18 cmap_coeff   (n_maps, G, G, 16) bicubic coefficients per patch, c[4 i + j]
    19 cmap_size    (n_maps,) grid size of each map (<= G)
    20 cmap_offsets (N+1,) per-atom rows of CMAP term ids
    21 cmap_ids
    22 coulomb      float  kJ nm / (mol e^2), OpenMM's ONE_4PI_EPS0
    23 cutoff       float  nm; 0 means no cutoff (every pair, plain Coulomb)
    24 switch       float  nm; LJ switching starts here (== cutoff: no switching)
    25 krf          float  reaction-field k (nm^-3), used only with a cutoff
    26 crf          float  reaction-field c (nm^-1), used only with a cutoff

Pair terms are those of OpenMM's ``NonbondedForce``: with no cutoff, every
pair not in an exception interacts by LJ and plain Coulomb; with a cutoff
(``CutoffNonPeriodic``), pairs closer than the cutoff interact by LJ
(optionally switched) and reaction-field Coulomb ``q_i q_j (1/r + krf r^2 -
crf)``. Exceptions (excluded pairs and scaled 1-4 pairs) are summed apart,
with their own charge product, sigma and epsilon, plain Coulomb and no cutoff,
as OpenMM does. Bonds and angles are absent: a rigid turn about a bond does
not change them.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

__all__ = [
    "N_COMPONENTS",
    "R2_FLOOR",
    "delta_energy",
    "delta_energy_into",
    "delta_workspace",
    "energy_components",
    "energy_components_frames",
    "total_energy",
]

#: Components returned by `energy_components`, in order:
#: lj, coulomb, lj14, coulomb14, torsion, cmap.
N_COMPONENTS = 6

#: Squared pair distances are floored here (nm^2, i.e. r >= 1e-3 nm): coincident
#: atoms then cost a huge finite energy instead of inf or nan (inf - inf).
R2_FLOOR = 1e-6

# Cells in a cell list are never more than this many per atom (and at most
# _MAX_CELLS in all): a sparse or very elongated system would otherwise
# allocate a huge empty grid.
_MAX_CELLS = 1 << 22

# Inner pair loops of the no-cutoff paths: straight-line code over contiguous
# float64 columns, so LLVM vectorises them. fastmath is limited to flags that
# keep inf/nan semantics (a nan coordinate still gives nan); reassoc lets the
# sums be vectorised, so results are deterministic for a build but may differ
# from a scalar loop in the last bits. Exception partners are masked with a
# weight of 0 rather than subtracted afterwards: an excluded 1-2 pair's
# ordinary LJ (~1e6 kJ/mol, ~1e30 at coincidence) never enters a sum.
_FAST = {"nsz", "arcp", "contract", "reassoc"}


@njit(cache=True, inline="always")
def _lj_coulomb(hs_i, hs_j, se_i, se_j, q_i, q_j, r2, coulomb, cutoff, switch, krf, crf):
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
def _exception(qq, sig, eps, r2):
    """LJ and Coulomb energy of one exception (no cutoff, plain Coulomb)."""
    r2 = max(r2, R2_FLOOR)
    lj = 0.0
    if eps != 0.0:
        s6 = sig * sig / r2
        s6 = s6 * s6 * s6
        lj = 4.0 * eps * (s6 * s6 - s6)
    el = 0.0
    if qq != 0.0:
        el = qq / math.sqrt(r2)
    return lj, el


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
def _dihedral(p):
    """Dihedral of the four rows of p (4, 3), radians; 0 when undefined (as atan2(0, 0))."""
    b1x = p[1, 0] - p[0, 0]
    b1y = p[1, 1] - p[0, 1]
    b1z = p[1, 2] - p[0, 2]
    b2x = p[2, 0] - p[1, 0]
    b2y = p[2, 1] - p[1, 1]
    b2z = p[2, 2] - p[1, 2]
    b3x = p[3, 0] - p[2, 0]
    b3y = p[3, 1] - p[2, 1]
    b3z = p[3, 2] - p[2, 2]
    n1x = b1y * b2z - b1z * b2y
    n1y = b1z * b2x - b1x * b2z
    n1z = b1x * b2y - b1y * b2x
    n2x = b2y * b3z - b2z * b3y
    n2y = b2z * b3x - b2x * b3z
    n2z = b2x * b3y - b2y * b3x
    len2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    y = len2 * (b1x * n2x + b1y * n2y + b1z * n2z)
    x = n1x * n2x + n1y * n2y + n1z * n2z
    return math.atan2(y, x)


# The term helpers take arrays and scalars, never the whole ``params`` tuple:
# passing that tuple to a non-inlined call costs a reference-count update per
# member, which made each torsion term ~20x dearer than its trigonometry.


@njit(cache=True)
def _cmap_term(coeff, m, size, p_phi, p_psi):
    """Bicubic CMAP energy, as OpenMM: angles taken in [0, 2 pi), patch of the grid."""
    delta = 2.0 * math.pi / size
    phi = _dihedral(p_phi) % (2.0 * math.pi)
    psi = _dihedral(p_psi) % (2.0 * math.pi)
    s = min(int(phi / delta), size - 1)
    t = min(int(psi / delta), size - 1)
    u = (phi - s * delta) / delta
    v = (psi - t * delta) / delta
    e = 0.0
    for i in range(3, -1, -1):
        row = (
            (coeff[m, s, t, 4 * i + 3] * v + coeff[m, s, t, 4 * i + 2]) * v
            + coeff[m, s, t, 4 * i + 1]
        ) * v + coeff[m, s, t, 4 * i]
        e = e * u + row
    return e


@njit(cache=True)
def _exceptions_all(pairs, qq, sig, eps, frame):
    """LJ and Coulomb sums of every exception; pure exclusions are skipped first."""
    lj = 0.0
    el = 0.0
    for e in range(pairs.shape[0]):
        if qq[e] == 0.0 and eps[e] == 0.0:
            continue
        a = pairs[e, 0]
        b = pairs[e, 1]
        dx = np.float64(frame[a, 0]) - np.float64(frame[b, 0])
        dy = np.float64(frame[a, 1]) - np.float64(frame[b, 1])
        dz = np.float64(frame[a, 2]) - np.float64(frame[b, 2])
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        s6 = sig[e] * sig[e] / r2
        s6 = s6 * s6 * s6
        lj += eps[e] * (s6 * s6 - s6)
        el += qq[e] / math.sqrt(r2)
    return 4.0 * lj, el


@njit(cache=True)
def _torsions_all(atoms, per, phase, k, frame):
    """Sum of k (1 + cos(n phi - phase)); one dihedral per run of terms on one quartet."""
    p = np.empty((4, 3), dtype=np.float64)
    total = 0.0
    phi = 0.0
    for t in range(atoms.shape[0]):
        if (
            t == 0
            or atoms[t, 0] != atoms[t - 1, 0]
            or atoms[t, 1] != atoms[t - 1, 1]
            or atoms[t, 2] != atoms[t - 1, 2]
            or atoms[t, 3] != atoms[t - 1, 3]
        ):
            for q in range(4):
                for d in range(3):
                    p[q, d] = frame[atoms[t, q], d]
            phi = _dihedral(p)
        total += k[t] * (1.0 + math.cos(per[t] * phi - phase[t]))
    return total


@njit(cache=True)
def _bonded_terms(params, frame, out):
    """Add exceptions, torsions and CMAP of one frame to out[2:6]."""
    lj, el = _exceptions_all(params[3], params[4], params[5], params[6], frame)
    out[2] += lj
    out[3] += el
    out[4] += _torsions_all(params[10], params[11], params[12], params[13], frame)
    p = np.empty((4, 3), dtype=np.float64)
    cmap_atoms = params[16]
    p2 = np.empty((4, 3), dtype=np.float64)
    for c in range(cmap_atoms.shape[0]):
        for q in range(4):
            for d in range(3):
                p[q, d] = frame[cmap_atoms[c, q], d]
                p2[q, d] = frame[cmap_atoms[c, 4 + q], d]
        m = params[17][c]
        out[5] += _cmap_term(params[18], m, params[19][m], p, p2)


@njit(cache=True, fastmath=_FAST, inline="always")
def _row_lj_el(xi, yi, zi, hi, x, y, z, h, s, q, w, lo, hi_j):
    """Sums over j in [lo, hi_j) of w s_j (s6^2 - s6) and w q_j / r (no cutoff)."""
    lj = 0.0
    el = 0.0
    for j in range(lo, hi_j):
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


@njit(cache=True, fastmath=_FAST, inline="always")
def _row_lj(xi, yi, zi, hi, x, y, z, h, s, w, lo, hi_j):
    """`_row_lj_el` without Coulomb (uncharged atom i)."""
    lj = 0.0
    for j in range(lo, hi_j):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        sig = hi + h[j]
        s6 = sig * sig / r2
        s6 = s6 * s6 * s6
        lj += w[j] * s[j] * (s6 * s6 - s6)
    return lj


@njit(cache=True, fastmath=_FAST, inline="always")
def _row_el(xi, yi, zi, x, y, z, q, w, lo, hi_j):
    """`_row_lj_el` without LJ (atom i with epsilon 0)."""
    el = 0.0
    for j in range(lo, hi_j):
        dx = xi - x[j]
        dy = yi - y[j]
        dz = zi - z[j]
        r2 = max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
        el += w[j] * q[j] / math.sqrt(r2)
    return el


@njit(cache=True, fastmath=_FAST, inline="always")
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


@njit(cache=True, fastmath=_FAST, inline="always")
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


@njit(cache=True, fastmath=_FAST, inline="always")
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
_MIN_VECTOR_ROW = 32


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


@njit(cache=True)
def _pairs_all_scalar(params, frame, out):
    """Ordinary pairs by the scalar double loop, exceptions skipped: fastest below ~64 atoms."""
    hs, se, q = params[0], params[1], params[2]
    offsets, partners = params[7], params[8]
    coulomb, cutoff, switch, krf, crf = params[22], params[23], params[24], params[25], params[26]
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
            lj, el = _lj_coulomb(
                hs[i], hs[j], se[i], se[j], q[i], q[j],
                dx * dx + dy * dy + dz * dz, coulomb, cutoff, switch, krf, crf,
            )  # fmt: skip
            lj_sum += lj
            el_sum += el
    out[0] += lj_sum
    out[1] += el_sum


@njit(cache=True, fastmath=_FAST)
def _pairs_all(params, frame, out):
    """Ordinary pairs by the exact double loop (no cutoff): O(N^2), vectorised rows.

    Columns x, y, z, half sigma, sqrt eps, charge and a weight are gathered
    once; row i runs over j > i with the weight 0 on i's exception partners.
    """
    hs, se, q = params[0], params[1], params[2]
    offsets, partners = params[7], params[8]
    n = frame.shape[0]
    buf = np.empty((7, n), dtype=np.float64)
    x, y, z, h, s, qc, w = buf[0], buf[1], buf[2], buf[3], buf[4], buf[5], buf[6]
    for a in range(n):
        x[a] = frame[a, 0]
        y[a] = frame[a, 1]
        z[a] = frame[a, 2]
        h[a] = hs[a]
        s[a] = se[a]
        qc[a] = q[a]
        w[a] = 1.0
    lj_sum = 0.0
    el_sum = 0.0
    for i in range(n - 1):
        s_i = s[i]
        q_i = qc[i]
        if s_i == 0.0 and q_i == 0.0:
            continue
        if n - i - 1 < _MIN_VECTOR_ROW:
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
    out[1] += params[22] * el_sum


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
def _pairs_cells(params, frame, out):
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
                                    lj, el = _lj_coulomb(
                                        hs[i], hs[j], se[i], se[j], q[i], q[j],
                                        r2, coulomb, cutoff, switch, krf, crf,
                                    )  # fmt: skip
                                    lj_sum += lj
                                    el_sum += el
    out[0] += lj_sum
    out[1] += el_sum


@njit(cache=True)
def energy_components(params, frame):
    """Energy terms of one frame (N, 3): float64 (6,) lj, coulomb, lj14, coulomb14, torsion, cmap.

    With no cutoff every pair is summed exactly (O(N^2)); with a cutoff, a
    cell list finds the pairs in range (O(N)).
    """
    out = np.zeros(N_COMPONENTS, dtype=np.float64)
    if params[23] > 0.0:
        _pairs_cells(params, frame, out)
    elif frame.shape[0] < 2 * _MIN_VECTOR_ROW:
        _pairs_all_scalar(params, frame, out)
    else:
        _pairs_all(params, frame, out)
    _bonded_terms(params, frame, out)
    return out


@njit(cache=True)
def total_energy(params, frame):
    """Total energy of one frame (N, 3) float64, kJ/mol."""
    return energy_components(params, frame).sum()


@njit(cache=True, parallel=True)
def energy_components_frames(params, xyz):
    """`energy_components` of every frame of xyz (F, N, 3): float64 (F, 6)."""
    out = np.empty((xyz.shape[0], N_COMPONENTS), dtype=np.float64)
    for f in prange(xyz.shape[0]):
        out[f] = energy_components(params, xyz[f])
    return out


# Work space of delta_energy is one float64 array; its columns are padded to
# a multiple of this many entries (weight 0), so LLVM's vector loop (4 lanes,
# interleaved 4 ways) covers every fixed atom and no scalar remainder is run.
_PAD = 16


@njit(cache=True, inline="always")
def _before_after(frame, moving_mask, slot, new_xyz, b):
    """Position of atom b before and after the move: (x0, y0, z0, x1, y1, z1)."""
    x0 = np.float64(frame[b, 0])
    y0 = np.float64(frame[b, 1])
    z0 = np.float64(frame[b, 2])
    if moving_mask[b]:
        r = int(slot[b])
        return (
            x0,
            y0,
            z0,
            np.float64(new_xyz[r, 0]),
            np.float64(new_xyz[r, 1]),
            np.float64(new_xyz[r, 2]),
        )
    return x0, y0, z0, x0, y0, z0


@njit(cache=True, inline="always")
def _cos_sin_dihedral(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """(cos phi, sin phi) of the dihedral a-b-c-d, as `_dihedral`; (1, 0) when undefined."""
    b1x = bx - ax
    b1y = by - ay
    b1z = bz - az
    b2x = cx - bx
    b2y = cy - by
    b2z = cz - bz
    b3x = dx - cx
    b3y = dy - cy
    b3z = dz - cz
    n1x = b1y * b2z - b1z * b2y
    n1y = b1z * b2x - b1x * b2z
    n1z = b1x * b2y - b1y * b2x
    n2x = b2y * b3z - b2z * b3y
    n2y = b2z * b3x - b2x * b3z
    n2z = b2x * b3y - b2y * b3x
    len2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    y = len2 * (b1x * n2x + b1y * n2y + b1z * n2z)
    x = n1x * n2x + n1y * n2y + n1z * n2z
    rho = math.sqrt(x * x + y * y)
    if rho == 0.0:
        return 1.0, 0.0
    inv = 1.0 / rho
    return x * inv, y * inv


# Integer periodicities up to this go by the recurrence, others by atan2 + cos.
_MAX_RECURRENCE = 16


@njit(cache=True, inline="always")
def _periodic(c, s, n, phase):
    """cos(n phi - phase) from c = cos phi, s = sin phi, without atan2 for integer n.

    cos(n phi) and sin(n phi) come from n complex multiplications by
    (c, s) (de Moivre), each adding ~1 ulp of error, so for n <= 6 the
    result is good to ~1e-15 absolute; the phases 0 and pi (all of amber's)
    need no trigonometry at all.
    """
    ni = int(n)
    if ni != n or ni < 0 or ni > _MAX_RECURRENCE:
        return math.cos(n * math.atan2(s, c) - phase)
    cn = 1.0
    sn = 0.0
    for _ in range(ni):
        cn, sn = cn * c - sn * s, sn * c + cn * s
    if phase == 0.0:
        return cn
    if phase == math.pi:
        return -cn
    return cn * math.cos(phase) + sn * math.sin(phase)


@njit(cache=True, inline="always")
def _delta_exceptions(exc_qq, exc_sigma, exc_eps, exc_offsets, exc_partner, exc_id,
                      frame, moving, moving_mask, new_xyz):  # fmt: skip
    """Change of the exception terms between a moving and a fixed atom."""
    delta = 0.0
    for m in range(moving.shape[0]):
        a = moving[m]
        ax = np.float64(frame[a, 0])
        ay = np.float64(frame[a, 1])
        az = np.float64(frame[a, 2])
        nx = np.float64(new_xyz[m, 0])
        ny = np.float64(new_xyz[m, 1])
        nz = np.float64(new_xyz[m, 2])
        for r in range(exc_offsets[a], exc_offsets[a + 1]):
            b = exc_partner[r]
            if moving_mask[b]:
                continue
            e = exc_id[r]
            qq, sig, eps = exc_qq[e], exc_sigma[e], exc_eps[e]
            if qq == 0.0 and eps == 0.0:
                continue
            bx, by, bz = np.float64(frame[b, 0]), np.float64(frame[b, 1]), np.float64(frame[b, 2])
            dx = ax - bx
            dy = ay - by
            dz = az - bz
            lj0, el0 = _exception(qq, sig, eps, dx * dx + dy * dy + dz * dz)
            dx = nx - bx
            dy = ny - by
            dz = nz - bz
            lj1, el1 = _exception(qq, sig, eps, dx * dx + dy * dy + dz * dz)
            delta += (lj1 - lj0) + (el1 - el0)
    return delta


@njit(cache=True, inline="always")
def _delta_torsions(tor_atoms, tor_n, tor_phase, tor_k, tor_offsets, tor_ids,
                    frame, moving, moving_mask, new_xyz, slot):  # fmt: skip
    """Change of the torsion terms that straddle the moving set.

    A term is counted once, from its first moving atom, and only if it has a
    fixed atom too. Consecutive terms on one quartet (amber's several
    periodicities) share one dihedral before and one after.
    """
    delta = 0.0
    last = -2
    c0 = s0 = c1 = s1 = 0.0
    for m in range(moving.shape[0]):
        a = moving[m]
        for r in range(tor_offsets[a], tor_offsets[a + 1]):
            t = tor_ids[r]
            i, j, k, l = tor_atoms[t, 0], tor_atoms[t, 1], tor_atoms[t, 2], tor_atoms[t, 3]  # noqa: E741
            mi, mj, mk, ml = moving_mask[i], moving_mask[j], moving_mask[k], moving_mask[l]
            n_moving = (mi != 0) + (mj != 0) + (mk != 0) + (ml != 0)
            if n_moving == 4:
                continue
            first = i if mi else (j if mj else (k if mk else l))
            if first != a:
                continue
            same = (
                t == last + 1
                and i == tor_atoms[last, 0]
                and j == tor_atoms[last, 1]
                and k == tor_atoms[last, 2]
                and l == tor_atoms[last, 3]
            )
            if not same:
                ix, iy, iz, ix1, iy1, iz1 = _before_after(frame, moving_mask, slot, new_xyz, i)
                jx, jy, jz, jx1, jy1, jz1 = _before_after(frame, moving_mask, slot, new_xyz, j)
                kx, ky, kz, kx1, ky1, kz1 = _before_after(frame, moving_mask, slot, new_xyz, k)
                lx, ly, lz, lx1, ly1, lz1 = _before_after(frame, moving_mask, slot, new_xyz, l)
                c0, s0 = _cos_sin_dihedral(ix, iy, iz, jx, jy, jz, kx, ky, kz, lx, ly, lz)
                c1, s1 = _cos_sin_dihedral(
                    ix1, iy1, iz1, jx1, jy1, jz1, kx1, ky1, kz1, lx1, ly1, lz1
                )
            last = t
            n_t, ph_t = tor_n[t], tor_phase[t]
            delta += tor_k[t] * (_periodic(c1, s1, n_t, ph_t) - _periodic(c0, s0, n_t, ph_t))
    return delta


@njit(cache=True, inline="always")
def _quartet(frame, moving_mask, slot, new_xyz, atoms, t, col, p0, p1):
    """Positions of atoms[t, col:col + 4] before (p0) and after (p1) the move."""
    for k in range(4):
        b = atoms[t, col + k]
        for d in range(3):
            v = np.float64(frame[b, d])
            p0[k, d] = v
            p1[k, d] = v
        if moving_mask[b]:
            r = int(slot[b])
            for d in range(3):
                p1[k, d] = new_xyz[r, d]


@njit(cache=True)
def _delta_cmap(cmap_atoms, cmap_map, coeff, cmap_size, cmap_offsets, cmap_ids,
                frame, moving, moving_mask, new_xyz, slot):  # fmt: skip
    """Change of the CMAP terms that straddle the moving set."""
    delta = 0.0
    p0 = np.empty((4, 3), dtype=np.float64)
    p1 = np.empty((4, 3), dtype=np.float64)
    q0 = np.empty((4, 3), dtype=np.float64)
    q1 = np.empty((4, 3), dtype=np.float64)
    for m in range(moving.shape[0]):
        a = moving[m]
        for r in range(cmap_offsets[a], cmap_offsets[a + 1]):
            c = cmap_ids[r]
            first = -1
            n_moving = 0
            for k in range(8):
                if moving_mask[cmap_atoms[c, k]]:
                    n_moving += 1
                    if first < 0:
                        first = cmap_atoms[c, k]
            if first != a or n_moving == 8:
                continue
            _quartet(frame, moving_mask, slot, new_xyz, cmap_atoms, c, 0, p0, p1)
            _quartet(frame, moving_mask, slot, new_xyz, cmap_atoms, c, 4, q0, q1)
            mc = cmap_map[c]
            size = cmap_size[mc]
            delta += _cmap_term(coeff, mc, size, p1, q1) - _cmap_term(coeff, mc, size, p0, q0)
    return delta


# Not inlined: inlined code is compiled with its caller's flags, and these
# loops need reassoc to vectorise while the rest of delta_energy must not
# have it (a move to the same place must give exactly 0). Arrays only are
# passed, so the call costs ~50 ns, not the ~0.1 us of the params tuple.
@njit(cache=True, fastmath=_FAST)
def _delta_pairs_all(hs, se, q, offsets, partners, frame, moving, moving_mask, new_xyz, buf):
    """Change of ordinary pairs moving x fixed, every pair (no cutoff): O(M (N - M)).

    The fixed atoms are gathered once into the contiguous columns buf[0:7]
    (x, y, z, half sigma, sqrt eps, charge, weight), padded with weight-0
    entries to a multiple of `_PAD`; buf[7] holds each fixed atom's column
    (its moving entries, the row in `moving`, are set by the caller and left
    alone). Each moving atom then runs one vectorised loop over the columns,
    before and after, with the weight 0 on its fixed exception partners.
    Returns (4 lj, el) with el still to be multiplied by the Coulomb constant.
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
    kp = (k + _PAD - 1) // _PAD * _PAD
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
        if q_a == 0.0:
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
def _delta_pairs_cutoff(params, frame, moving, moving_mask, old_xyz, new_xyz):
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
                        lj, el = _lj_coulomb(
                            hs_a, hs[b], se_a, se[b], q_a, q[b],
                            r2, coulomb, cutoff, switch, krf, crf,
                        )  # fmt: skip
                        part += lj + el
            total += sign * part
    return total


@njit(cache=True)
def delta_workspace(params, n_atoms):
    """Work space for `delta_energy_into` on `n_atoms` atoms: a float64 (rows, cols) array.

    Its contents need no initialisation and are garbage between calls; one
    array serves any number of sequential calls (not concurrent ones).
    """
    rows = 8 if params[23] <= 0.0 else 1
    return np.empty((rows, (n_atoms + _PAD - 1) // _PAD * _PAD), dtype=np.float64)


@njit(cache=True)
def delta_energy(params, frame, moving, moving_mask, new_moving_xyz):
    """E(after) - E(before) when the atoms `moving` go rigidly to `new_moving_xyz`.

    Parameters
    ----------
    params : tuple
        From ``ForceField.kernel_params()``.
    frame : float64 (N, 3)
        Current coordinates; not modified.
    moving : int64 (M,)
        Atoms that move (distinct).
    moving_mask : uint8 or bool (N,)
        1 exactly on `moving`.
    new_moving_xyz : float64 (M, 3)
        Their new positions, row m for atom moving[m].

    Only the terms coupling a moving atom with a fixed one are evaluated, so
    the result is exact for a rigid motion of the moving set (a torsion move)
    and ignores any change inside it otherwise. Cost: with no cutoff
    O(M (N - M)); with a cutoff O(N) cheap box tests plus O(M x neighbours).
    This allocates its work space on every call; a loop of many calls passes
    one from `delta_workspace` to `delta_energy_into` instead (same result,
    bit for bit).
    """
    if moving.shape[0] == 0:
        return 0.0
    work = delta_workspace(params, frame.shape[0])
    return delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work)


@njit(cache=True, inline="always")
def delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work):
    """`delta_energy` with caller-owned work space: nothing is allocated with no cutoff.

    `work` is ``delta_workspace(params, N)`` (any contents; overwritten).
    Inlined into its caller, which saves passing `params` through one more
    compiled call. With a cutoff, the cell search still allocates its own
    (O(M + neighbours)) arrays.
    """
    m = moving.shape[0]
    if m == 0:
        return 0.0
    cutoff = params[23]
    # With no cutoff, rows 0-6 are the fixed atoms' columns, row 7 `slot`;
    # with a cutoff only `slot`. slot[a] is the row in `moving` of a moving
    # atom a (and, with no cutoff, the column of a fixed one), stored as float.
    slot = work[work.shape[0] - 1]
    for r in range(m):
        slot[moving[r]] = r
    delta = _delta_exceptions(
        params[4], params[5], params[6], params[7], params[8], params[9],
        frame, moving, moving_mask, new_moving_xyz,
    )  # fmt: skip
    if params[10].shape[0] > 0:
        delta += _delta_torsions(
            params[10], params[11], params[12], params[13], params[14], params[15],
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if params[16].shape[0] > 0:
        delta += _delta_cmap(
            params[16], params[17], params[18], params[19], params[20], params[21],
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if cutoff > 0.0:
        old_xyz = np.empty((m, 3), dtype=np.float64)
        new_xyz = np.empty((m, 3), dtype=np.float64)
        for r in range(m):
            for d in range(3):
                old_xyz[r, d] = frame[moving[r], d]
                new_xyz[r, d] = new_moving_xyz[r, d]
        delta += _delta_pairs_cutoff(params, frame, moving, moving_mask, old_xyz, new_xyz)
    else:
        lj, el = _delta_pairs_all(
            params[0], params[1], params[2], params[7], params[8],
            frame, moving, moving_mask, new_moving_xyz, work,
        )  # fmt: skip
        delta += lj + params[22] * el
    return delta
