"""Exceptions, periodic torsions and CMAP: their sums in a frame and change in a move.

Kernels of :mod:`torsionkit.kernels.energy.total` (``params``: kernels.energy.params).
Exceptions (excluded and scaled 1-4 pairs) have their own charge product,
sigma and epsilon, plain Coulomb and no cutoff, as OpenMM's. A move's change
counts only the terms that couple a moving atom with a fixed one.
Coordinates nm, angles radians, energies kJ/mol, float64; kernels validate
nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.dihedral import dihedral_yx
from torsionkit.kernels.energy.buffered import buffered_exceptions
from torsionkit.kernels.energy.nonbonded import R2_FLOOR
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7

__all__ = [
    "before_after",
    "bonded_terms",
    "cmap_energy",
    "cmap_terms",
    "cos_sin_before_after",
    "cos_sin_dihedral",
    "delta_cmap",
    "delta_cmap_into",
    "delta_exceptions",
    "delta_torsions",
    "dihedral_angle",
    "exception_energy",
    "exception_terms",
    "periodic",
    "torsion_terms",
]


@njit(cache=True, inline="always")
def exception_energy(qq, sig, eps, r2):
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


# Not kernels.dihedral.dihedral_one: that one is compiled with fastmath
# "contract" (fused multiply-adds, so other last bits) and returns nan for a
# near-collinear quartet, where an energy term needs a finite angle (this one
# gives atan2(0, 0) = 0 there, as the torsion and CMAP terms always have). Both
# use the one formula, dihedral_yx, inlined with each caller's flags.
@njit(cache=True)
def dihedral_angle(p):
    """Dihedral of the four rows of p (4, 3), radians; 0 when undefined (as atan2(0, 0))."""
    y, x, _, _ = dihedral_yx(
        p[1, 0] - p[0, 0], p[1, 1] - p[0, 1], p[1, 2] - p[0, 2],
        p[2, 0] - p[1, 0], p[2, 1] - p[1, 1], p[2, 2] - p[1, 2],
        p[3, 0] - p[2, 0], p[3, 1] - p[2, 1], p[3, 2] - p[2, 2],
    )  # fmt: skip
    return math.atan2(y, x)


# The term helpers take arrays and scalars, never the whole ``params`` tuple:
# passing that tuple to a non-inlined call costs a reference-count update per
# member, which made each torsion term ~20x dearer than its trigonometry.


@njit(cache=True)
def cmap_energy(coeff, m, size, p_phi, p_psi):
    """Bicubic CMAP energy, as OpenMM: angles taken in [0, 2 pi), patch of the grid."""
    delta = 2.0 * math.pi / size
    phi = dihedral_angle(p_phi) % (2.0 * math.pi)
    psi = dihedral_angle(p_psi) % (2.0 * math.pi)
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


@njit(cache=True, inline="always")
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


@njit(cache=True, inline="always")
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
            phi = dihedral_angle(p)
        total += k[t] * (1.0 + math.cos(per[t] * phi - phase[t]))
    return total


@njit(cache=True, inline="always")
def exception_terms(params, frame, out):
    """Add the LJ and Coulomb sums of the exceptions (LJ 12-6 pair form) to out[2:4]."""
    p = params
    lj, el = _exceptions_all(p.exc_pairs, p.exc_qq, p.exc_sigma, p.exc_eps, frame)
    out[2] += lj
    out[3] += el


@njit(cache=True, inline="always")
def torsion_terms(params, frame, out):
    """Add the periodic torsions of one frame to out[4]."""
    p = params
    out[4] += _torsions_all(p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, frame)


@njit(cache=True, inline="always")
def cmap_terms(params, frame, out):
    """Add the CMAP terms of one frame to out[5]."""
    p = np.empty((4, 3), dtype=np.float64)
    cmap_atoms = params.cmap_atoms
    p2 = np.empty((4, 3), dtype=np.float64)
    for c in range(cmap_atoms.shape[0]):
        for q in range(4):
            for d in range(3):
                p[q, d] = frame[cmap_atoms[c, q], d]
                p2[q, d] = frame[cmap_atoms[c, 4 + q], d]
        m = params.cmap_map[c]
        out[5] += cmap_energy(params.cmap_coeff, m, params.cmap_size[m], p, p2)


@njit(cache=True)
def bonded_terms(params, frame, out):
    """Add exceptions, torsions and CMAP of one frame to out[2:6] (any pair form)."""
    if params.pair_form == PAIR_BUFFERED_14_7:
        buffered_exceptions(params, frame, out)
    else:
        exception_terms(params, frame, out)
    torsion_terms(params, frame, out)
    cmap_terms(params, frame, out)


@njit(cache=True, inline="always")
def before_after(frame, moving_mask, slot, new_xyz, b):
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
def cos_sin_dihedral(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """(cos phi, sin phi) of the dihedral a-b-c-d, as `_dihedral`; (1, 0) when undefined."""
    y, x, _, _ = dihedral_yx(
        bx - ax, by - ay, bz - az, cx - bx, cy - by, cz - bz, dx - cx, dy - cy, dz - cz
    )
    rho = math.sqrt(x * x + y * y)
    if rho == 0.0:
        return 1.0, 0.0
    inv = 1.0 / rho
    return x * inv, y * inv


@njit(cache=True, inline="always")
def cos_sin_before_after(frame, moving_mask, slot, new_xyz, i, j, k, l):  # noqa: E741
    """(cos, sin) of the dihedral i-j-k-l before and after a move: (c0, s0, c1, s1)."""
    ix, iy, iz, ix1, iy1, iz1 = before_after(frame, moving_mask, slot, new_xyz, i)
    jx, jy, jz, jx1, jy1, jz1 = before_after(frame, moving_mask, slot, new_xyz, j)
    kx, ky, kz, kx1, ky1, kz1 = before_after(frame, moving_mask, slot, new_xyz, k)
    lx, ly, lz, lx1, ly1, lz1 = before_after(frame, moving_mask, slot, new_xyz, l)
    c0, s0 = cos_sin_dihedral(ix, iy, iz, jx, jy, jz, kx, ky, kz, lx, ly, lz)
    c1, s1 = cos_sin_dihedral(ix1, iy1, iz1, jx1, jy1, jz1, kx1, ky1, kz1, lx1, ly1, lz1)
    return c0, s0, c1, s1


# Integer periodicities up to this go by the recurrence, others by atan2 + cos.
_MAX_RECURRENCE = 16


@njit(cache=True, inline="always")
def periodic(c, s, n, phase):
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
def delta_exceptions(exc_qq, exc_sigma, exc_eps, exc_offsets, exc_partner, exc_id,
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
            lj0, el0 = exception_energy(qq, sig, eps, dx * dx + dy * dy + dz * dz)
            dx = nx - bx
            dy = ny - by
            dz = nz - bz
            lj1, el1 = exception_energy(qq, sig, eps, dx * dx + dy * dy + dz * dz)
            delta += (lj1 - lj0) + (el1 - el0)
    return delta


@njit(cache=True, inline="always")
def delta_torsions(tor_atoms, tor_n, tor_phase, tor_k, tor_offsets, tor_ids,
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
                c0, s0, c1, s1 = cos_sin_before_after(frame, moving_mask, slot, new_xyz, i, j, k, l)
            last = t
            n_t, ph_t = tor_n[t], tor_phase[t]
            delta += tor_k[t] * (periodic(c1, s1, n_t, ph_t) - periodic(c0, s0, n_t, ph_t))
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
def delta_cmap(cmap_atoms, cmap_map, coeff, cmap_size, cmap_offsets, cmap_ids,
                frame, moving, moving_mask, new_xyz, slot):  # fmt: skip
    """Change of the CMAP terms that straddle the moving set."""
    scratch = np.empty((4, 4, 3), dtype=np.float64)
    return delta_cmap_into(cmap_atoms, cmap_map, coeff, cmap_size, cmap_offsets, cmap_ids,
                           frame, moving, moving_mask, new_xyz, slot, scratch)  # fmt: skip


@njit(cache=True)
def delta_cmap_into(cmap_atoms, cmap_map, coeff, cmap_size, cmap_offsets, cmap_ids,
                    frame, moving, moving_mask, new_xyz, slot, scratch):  # fmt: skip
    """`delta_cmap` with the caller's scratch (4, 4, 3) float64: it allocates nothing."""
    delta = 0.0
    p0, p1, q0, q1 = scratch[0], scratch[1], scratch[2], scratch[3]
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
            delta += cmap_energy(coeff, mc, size, p1, q1) - cmap_energy(coeff, mc, size, p0, q0)
    return delta
