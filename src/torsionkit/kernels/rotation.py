"""Rotation about an arbitrary axis (G. Murray), compiled with numba.

Kernels take contiguous arrays and scalars and validate nothing; the public
functions in :mod:`torsionkit.geometry` check their inputs first. Angles are in
radians. Arithmetic is float64 throughout; float32 coordinates are widened on
load and rounded once on store, so a float32 rotation loses no more than one
rounding per coordinate.

A rotation is applied as ``x' = R x + t`` with ``t = p - R p``: building R and t
once per axis and applying them costs 9 multiply-adds per atom, which keeps the
loop bound by memory bandwidth rather than arithmetic.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Fused multiply-adds only (no reordering, NaN and inf kept): R x + t costs
# 9 FMAs instead of 9 products and 9 sums, each rounded once, not twice.
_FMA = {"contract"}

__all__ = [
    "apply_rt",
    "apply_rt_frames",
    "apply_rt_frames_indexed",
    "apply_rt_indexed",
    "axis_rt",
    "axis_rt_into",
    "gather_rt",
    "murray_matrix",
    "rotate_point",
]


@njit(cache=True, inline="always")
def axis_rt_into(a, b, c, d0, d1, d2, theta, rt):
    """Murray's R and t for the axis through (a, b, c) along (d0, d1, d2), into `rt`.

    ``rt`` (12,) float64 receives R row-major in ``rt[:9]`` and t in ``rt[9:]``.
    The direction need not be unit length; it is normalised here. The entries
    are Murray's closed form: R = cos θ I + sin θ [u]x + (1 - cos θ) u uᵀ and
    t = p - R p, with no special case for any orientation of the axis. Writing
    into a caller's buffer lets compiled loops turn many torsions without
    allocating.
    """
    norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
    u, v, w = d0 / norm, d1 / norm, d2 / norm
    cos_t = math.cos(theta)
    sin_t = math.sin(theta)
    one_c = 1.0 - cos_t
    rt[0] = u * u + (v * v + w * w) * cos_t
    rt[1] = u * v * one_c - w * sin_t
    rt[2] = u * w * one_c + v * sin_t
    rt[3] = u * v * one_c + w * sin_t
    rt[4] = v * v + (u * u + w * w) * cos_t
    rt[5] = v * w * one_c - u * sin_t
    rt[6] = u * w * one_c - v * sin_t
    rt[7] = v * w * one_c + u * sin_t
    rt[8] = w * w + (u * u + v * v) * cos_t
    # Murray's translation column, written so that it vanishes for axes through the origin.
    rt[9] = (a * (v * v + w * w) - u * (b * v + c * w)) * one_c + (b * w - c * v) * sin_t
    rt[10] = (b * (u * u + w * w) - v * (a * u + c * w)) * one_c + (c * u - a * w) * sin_t
    rt[11] = (c * (u * u + v * v) - w * (a * u + b * v)) * one_c + (a * v - b * u) * sin_t


@njit(cache=True)
def axis_rt(point, direction, theta):
    """Rotation matrix R (3, 3) and translation t (3,) for the axis through `point`.

    See :func:`axis_rt_into`; R and t are views of one new (12,) array.
    """
    rt = np.empty(12, dtype=np.float64)
    axis_rt_into(point[0], point[1], point[2], direction[0], direction[1], direction[2], theta, rt)
    return rt[:9].reshape((3, 3)), rt[9:]


@njit(cache=True)
def murray_matrix(point, direction, theta):
    """The (4, 4) affine matrix of the rotation by `theta` about the axis."""
    rot, trans = axis_rt(point, direction, theta)
    out = np.zeros((4, 4), dtype=np.float64)
    out[:3, :3] = rot
    out[:3, 3] = trans
    out[3, 3] = 1.0
    return out


@njit(cache=True)
def rotate_point(xyz, point, direction, theta):
    """Murray's closed form for one point: returns the rotated point, float64 (3,)."""
    a, b, c = point[0], point[1], point[2]
    norm = math.sqrt(direction[0] ** 2 + direction[1] ** 2 + direction[2] ** 2)
    u, v, w = direction[0] / norm, direction[1] / norm, direction[2] / norm
    x, y, z = xyz[0], xyz[1], xyz[2]
    cos_t = math.cos(theta)
    sin_t = math.sin(theta)
    one_c = 1.0 - cos_t
    dot = u * x + v * y + w * z
    out = np.empty(3, dtype=np.float64)
    out[0] = (
        (a * (v * v + w * w) - u * (b * v + c * w - dot)) * one_c
        + x * cos_t
        + (-c * v + b * w - w * y + v * z) * sin_t
    )
    out[1] = (
        (b * (u * u + w * w) - v * (a * u + c * w - dot)) * one_c
        + y * cos_t
        + (c * u - a * w + w * x - u * z) * sin_t
    )
    out[2] = (
        (c * (u * u + v * v) - w * (a * u + b * v - dot)) * one_c
        + z * cos_t
        + (-b * u + a * v - v * x + u * y) * sin_t
    )
    return out


@njit(cache=True, fastmath=_FMA)
def apply_rt(xyz, rot, trans, out):
    """out[i] = R xyz[i] + t for every atom; `out` may be `xyz` (in place)."""
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    t0, t1, t2 = trans[0], trans[1], trans[2]
    for i in range(xyz.shape[0]):
        x = np.float64(xyz[i, 0])
        y = np.float64(xyz[i, 1])
        z = np.float64(xyz[i, 2])
        out[i, 0] = r00 * x + r01 * y + r02 * z + t0
        out[i, 1] = r10 * x + r11 * y + r12 * z + t1
        out[i, 2] = r20 * x + r21 * y + r22 * z + t2


@njit(cache=True, fastmath=_FMA)
def apply_rt_indexed(xyz, atoms, rot, trans, out):
    """out[a] = R xyz[a] + t for each index a in `atoms`; other rows of `out` untouched."""
    r00, r01, r02 = rot[0, 0], rot[0, 1], rot[0, 2]
    r10, r11, r12 = rot[1, 0], rot[1, 1], rot[1, 2]
    r20, r21, r22 = rot[2, 0], rot[2, 1], rot[2, 2]
    t0, t1, t2 = trans[0], trans[1], trans[2]
    for n in range(atoms.shape[0]):
        i = atoms[n]
        x = np.float64(xyz[i, 0])
        y = np.float64(xyz[i, 1])
        z = np.float64(xyz[i, 2])
        out[i, 0] = r00 * x + r01 * y + r02 * z + t0
        out[i, 1] = r10 * x + r11 * y + r12 * z + t1
        out[i, 2] = r20 * x + r21 * y + r22 * z + t2


@njit(cache=True, inline="always", fastmath=_FMA)
def gather_rt(xyz, atoms, rt, out):
    """out[m] = R xyz[atoms[m]] + t, with R and t packed in `rt` (12,) as by `axis_rt_into`.

    Rotates the chosen atoms into a compact buffer (M, 3) and leaves `xyz`
    alone: a trial move that may be rejected.
    """
    r00, r01, r02, r10, r11, r12 = rt[0], rt[1], rt[2], rt[3], rt[4], rt[5]
    r20, r21, r22, t0, t1, t2 = rt[6], rt[7], rt[8], rt[9], rt[10], rt[11]
    for m in range(atoms.shape[0]):
        i = atoms[m]
        x = np.float64(xyz[i, 0])
        y = np.float64(xyz[i, 1])
        z = np.float64(xyz[i, 2])
        out[m, 0] = r00 * x + r01 * y + r02 * z + t0
        out[m, 1] = r10 * x + r11 * y + r12 * z + t1
        out[m, 2] = r20 * x + r21 * y + r22 * z + t2


@njit(cache=True, parallel=True)
def apply_rt_frames(xyz, rot, trans, out):
    """Per-frame rotation of every atom: xyz (F, N, 3), rot (F, 3, 3), trans (F, 3)."""
    for f in prange(xyz.shape[0]):
        apply_rt(xyz[f], rot[f], trans[f], out[f])


@njit(cache=True, parallel=True)
def apply_rt_frames_indexed(xyz, atoms, rot, trans, out):
    """Per-frame rotation of the atoms in `atoms` only; other rows of `out` untouched."""
    for f in prange(xyz.shape[0]):
        apply_rt_indexed(xyz[f], atoms, rot[f], trans[f], out[f])
