"""Rotation about an arbitrary axis (G. Murray), compiled with numba.

Kernels take contiguous arrays and scalars and validate nothing; the public
functions in :mod:`torsionkit.geometry` check their inputs first. Angles are in
radians. Arithmetic is float64 throughout; float32 coordinates are widened on
load and rounded once on store, so a float32 rotation loses no more than one
rounding per coordinate.

A rotation is applied as ``x' = R x + t`` with ``t = p - R p``: building R and t
once per axis and applying them costs 9 multiply-adds per atom, which keeps the
loop bound by memory bandwidth rather than arithmetic.

The fast kernels (``rotate_flat*``, ``rotate_runs``) take coordinates as flat
(3N,) views and index them ``3 * i + c``: LLVM then knows the rows are three
values apart and vectorises the loop (the (N, 3) form hides the row stride in
the array's runtime strides, so it stays scalar). Per atom they do exactly the
arithmetic of `apply_rt_indexed`, so their results are the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

# Fused multiply-adds only (no reordering, NaN and inf kept): R x + t costs
# 9 FMAs instead of 9 products and 9 sums, each rounded once, not twice.
_FMA = {"contract"}

__all__ = [
    "apply_rt_frames_indexed",
    "apply_rt_indexed",
    "axis_rt",
    "axis_rt_into",
    "axis_rts",
    "gather_rt",
    "murray_matrix",
    "rotate_flat",
    "rotate_flat_inplace",
    "rotate_frames",
    "rotate_frames_inplace",
    "rotate_point",
    "rotate_runs",
]


@njit(cache=True, inline="always")
def axis_rt_into(a, b, c, d0, d1, d2, theta, rt):
    """Murray's R and t for the axis through (a, b, c) along (d0, d1, d2), into `rt`.

    ``rt`` (12,) float64 receives R row-major in ``rt[:9]`` and t in ``rt[9:]``.
    The direction need not be unit length; it is normalised here. The entries
    are Murray's closed form: R = cos θ I + sin θ [u]x + (1 - cos θ) u uᵀ and
    t = p - R p, with no special case for any orientation of the axis. Writing
    into a caller's buffer lets compiled loops turn many torsions without
    allocating. Returns (cos θ, sin θ), which callers may reuse.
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
    return cos_t, sin_t


@njit(cache=True)
def axis_rt(point, direction, theta):
    """Rotation matrix R (3, 3) and translation t (3,) for the axis through `point`.

    See :func:`axis_rt_into`; R and t are views of one new (12,) array.
    """
    rt = np.empty(12, dtype=np.float64)
    axis_rt_into(point[0], point[1], point[2], direction[0], direction[1], direction[2], theta, rt)
    return rt[:9].reshape((3, 3)), rt[9:]


@njit(cache=True)
def axis_rts(point, direction, thetas):
    """R and t packed as by `axis_rt_into`, one row (12,) per angle: (F, 12) float64."""
    rts = np.empty((thetas.shape[0], 12), dtype=np.float64)
    for f in range(thetas.shape[0]):
        axis_rt_into(
            point[0], point[1], point[2], direction[0], direction[1], direction[2],
            thetas[f], rts[f],
        )  # fmt: skip
    return rts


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
def rotate_flat(xyz, rt, out):
    """out = R xyz + t, atom by atom, for flat (3N,) arrays; R and t packed in `rt` (12,).

    `out` may be `xyz` (then the loop runs scalar: use `rotate_flat_inplace`).
    Returns whether every coordinate of `xyz` is finite; `out` is written
    either way. The test rides along the rotation's single pass over memory.
    """
    r00, r01, r02, r10, r11, r12 = rt[0], rt[1], rt[2], rt[3], rt[4], rt[5]
    r20, r21, r22, t0, t1, t2 = rt[6], rt[7], rt[8], rt[9], rt[10], rt[11]
    bad = False
    for i in range(xyz.shape[0] // 3):
        x = np.float64(xyz[3 * i])
        y = np.float64(xyz[3 * i + 1])
        z = np.float64(xyz[3 * i + 2])
        out[3 * i] = r00 * x + r01 * y + r02 * z + t0
        out[3 * i + 1] = r10 * x + r11 * y + r12 * z + t1
        out[3 * i + 2] = r20 * x + r21 * y + r22 * z + t2
        # x - x is 0 for a finite x and NaN for NaN or infinity (no fastmath
        # flag lets LLVM fold it); an OR of booleans vectorises, a float sum would not.
        bad |= ((x - x) + (y - y) + (z - z)) != 0.0
    return not bad


@njit(cache=True)
def _all_finite(flat):
    bad = False
    for m in range(flat.shape[0]):
        bad |= (flat[m] - flat[m]) != 0.0
    return not bad


@njit(cache=True, fastmath=_FMA)
def _rotate_in_place(flat, rt):
    r00, r01, r02, r10, r11, r12 = rt[0], rt[1], rt[2], rt[3], rt[4], rt[5]
    r20, r21, r22, t0, t1, t2 = rt[6], rt[7], rt[8], rt[9], rt[10], rt[11]
    for i in range(flat.shape[0] // 3):
        x = np.float64(flat[3 * i])
        y = np.float64(flat[3 * i + 1])
        z = np.float64(flat[3 * i + 2])
        flat[3 * i] = r00 * x + r01 * y + r02 * z + t0
        flat[3 * i + 1] = r10 * x + r11 * y + r12 * z + t1
        flat[3 * i + 2] = r20 * x + r21 * y + r22 * z + t2


@njit(cache=True)
def rotate_flat_inplace(flat, rt):
    """`rotate_flat` of a flat (3N,) array into itself, if every coordinate is finite.

    Returns False, with `flat` unchanged, if one is not: the test must come
    first here, since the input is the output.
    """
    if not _all_finite(flat):
        return False
    _rotate_in_place(flat, rt)
    return True


@njit(cache=True)
def rotate_runs(flat, runs, rt):
    """Rotate, in place, the atoms ``runs[r, 0] <= a < runs[r, 1]`` of a flat (3N,) frame.

    Contiguous runs of atoms are turned as slices (see the module notes);
    nothing is checked. A chain's moving side is a few long runs.
    """
    for r in range(runs.shape[0]):
        _rotate_in_place(flat[3 * runs[r, 0] : 3 * runs[r, 1]], rt)


@njit(cache=True, parallel=True)
def rotate_frames(xyz, rts, out):
    """`rotate_flat` of each frame: xyz and out (F, 3N), rts (F, 12); whether all finite."""
    finite = np.empty(xyz.shape[0], dtype=np.bool_)
    for f in prange(xyz.shape[0]):
        finite[f] = rotate_flat(xyz[f], rts[f], out[f])
    return finite.all()


@njit(cache=True, parallel=True)
def rotate_frames_inplace(xyz, rts):
    """`rotate_flat_inplace` of each frame of xyz (F, 3N); all or none are changed."""
    finite = np.empty(xyz.shape[0], dtype=np.bool_)
    for f in prange(xyz.shape[0]):
        finite[f] = _all_finite(xyz[f])
    if not finite.all():
        return False
    for f in prange(xyz.shape[0]):
        _rotate_in_place(xyz[f], rts[f])
    return True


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
def apply_rt_frames_indexed(xyz, atoms, rts, out):
    """Per-frame rotation of the atoms in `atoms` only; other rows of `out` untouched.

    xyz and out (F, N, 3), rts (F, 12) as by `axis_rts`.
    """
    for f in prange(xyz.shape[0]):
        rt = rts[f]
        apply_rt_indexed(xyz[f], atoms, rt[:9].reshape((3, 3)), rt[9:], out[f])
