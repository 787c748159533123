"""Dihedral angles, and torsion moves given their moving atoms, compiled with numba.

Angles are radians, in (-pi, pi]. Arithmetic is float64 whatever the
coordinate dtype. Kernels validate nothing (see :mod:`torsionkit.geometry`).

A torsion move is described by flat arrays, built once per molecule:

- ``quartets`` (T, 4) int64: atoms i, j, k, l; the axis is j -> k;
- ``moving`` int64 and ``offsets`` (T + 1,) int64: the atoms that move for
  torsion t are ``moving[offsets[t]:offsets[t + 1]]``;
- ``signs`` (T,) float64: +1 when the moving side is that of l, -1 when it is
  that of i (turning i's side by +θ about j -> k changes the dihedral by -θ).

The ``*_runs`` kernels take the moving atoms as runs of consecutive indices
instead (``runs`` (R, 2) int64 [start, stop), torsion t owning the rows
``run_offsets[t]:run_offsets[t + 1]``; see ``TorsionSet.runs``): a run is
turned as one vectorised slice, not atom by atom through an index. Atom for
atom they compute the same bits as ``torsion_moves``.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from torsionkit.kernels.rotation import apply_rt_indexed, axis_rt_into, rotate_runs

__all__ = [
    "COLLINEAR_SIN",
    "copy_frame",
    "dihedral_one",
    "dihedral_yx",
    "dihedrals",
    "dihedrals_serial",
    "torsion_moves",
    "torsion_runs",
    "torsion_runs_frames",
    "turn_torsion",
    "turn_torsions",
]

#: Below this sine of the i-j-k or j-k-l bond angle the dihedral is undefined (nan).
COLLINEAR_SIN = 1e-6


@njit(cache=True, inline="always")
def copy_frame(source, target):
    """target[:] = source for (N, 3) arrays, as a loop.

    A slice assignment compiles numba's shape check and its error message
    with it (~2 s of a first run per kind of array, for nothing a loop needs).
    """
    for i in range(source.shape[0]):
        for d in range(3):
            target[i, d] = source[i, d]


@njit(cache=True, inline="always")
def dihedral_yx(b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z):
    """The dihedral of bonds b1 = j - i, b2 = k - j, b3 = l - k as atan2(y, x).

    Returns ``(y, x, n1_sq, n2_sq)``: y = |b2| b1 . (b2 x b3) and
    x = (b1 x b2) . (b2 x b3), the IUPAC sign convention (as mdtraj), and the
    squared normals |b1 x b2|^2, |b2 x b3|^2 for callers that test for
    collinear atoms. It is inlined into each caller and so compiled with the
    caller's own floating-point flags: the measuring kernel and the energy
    terms share the formula, each keeping its own last bits.
    """
    n1x = b1y * b2z - b1z * b2y
    n1y = b1z * b2x - b1x * b2z
    n1z = b1x * b2y - b1y * b2x
    n2x = b2y * b3z - b2z * b3y
    n2y = b2z * b3x - b2x * b3z
    n2z = b2x * b3y - b2y * b3x
    len2 = math.sqrt(b2x * b2x + b2y * b2y + b2z * b2z)
    y = len2 * (b1x * n2x + b1y * n2y + b1z * n2z)
    x = n1x * n2x + n1y * n2y + n1z * n2z
    return y, x, n1x * n1x + n1y * n1y + n1z * n1z, n2x * n2x + n2y * n2y + n2z * n2z


@njit(cache=True, fastmath={"contract"})
def dihedral_one(frame, i, j, k, l):  # noqa: E741 - the conventional name of the fourth atom
    """Dihedral i-j-k-l of one frame (N, 3), radians in (-pi, pi]; nan if collinear."""
    b1x = np.float64(frame[j, 0]) - frame[i, 0]
    b1y = np.float64(frame[j, 1]) - frame[i, 1]
    b1z = np.float64(frame[j, 2]) - frame[i, 2]
    b2x = np.float64(frame[k, 0]) - frame[j, 0]
    b2y = np.float64(frame[k, 1]) - frame[j, 1]
    b2z = np.float64(frame[k, 2]) - frame[j, 2]
    b3x = np.float64(frame[l, 0]) - frame[k, 0]
    b3y = np.float64(frame[l, 1]) - frame[k, 1]
    b3z = np.float64(frame[l, 2]) - frame[k, 2]
    y, x, n1_sq, n2_sq = dihedral_yx(b1x, b1y, b1z, b2x, b2y, b2z, b3x, b3y, b3z)
    # |b1 x b2| = |b1| |b2| sin(angle): compared squared, so no square roots are spent on it.
    limit = COLLINEAR_SIN * COLLINEAR_SIN * (b2x * b2x + b2y * b2y + b2z * b2z)
    if not (
        n1_sq > limit * (b1x * b1x + b1y * b1y + b1z * b1z)
        and n2_sq > limit * (b3x * b3x + b3y * b3y + b3z * b3z)
    ):
        return np.nan
    angle = math.atan2(y, x)
    if angle <= -math.pi:
        angle = math.pi
    return angle


@njit(cache=True, inline="always")
def _frame_dihedrals(frame, quartets, out):
    for q in range(quartets.shape[0]):
        out[q] = dihedral_one(frame, quartets[q, 0], quartets[q, 1], quartets[q, 2], quartets[q, 3])


@njit(cache=True, parallel=True)
def dihedrals(xyz, quartets):
    """Dihedrals of every quartet in every frame: xyz (F, N, 3) -> (F, Q) float64 radians."""
    out = np.empty((xyz.shape[0], quartets.shape[0]), dtype=np.float64)
    for f in prange(xyz.shape[0]):
        _frame_dihedrals(xyz[f], quartets, out[f])
    return out


@njit(cache=True)
def dihedrals_serial(xyz, quartets):
    """`dihedrals` on the calling thread: for small inputs, where a parallel launch
    costs more than it saves (and on a busy machine waits for a free core)."""
    out = np.empty((xyz.shape[0], quartets.shape[0]), dtype=np.float64)
    for f in range(xyz.shape[0]):
        _frame_dihedrals(xyz[f], quartets, out[f])
    return out


@njit(cache=True, inline="always")
def _torsion_rt(frame, i, j, k, l, sign, value, relative, rt):  # noqa: E741
    """Write into `rt` the R and t that set (or turn by) one torsion of frame (N, 3).

    Returns False, and leaves the torsion alone, when setting one whose
    dihedral is undefined (collinear atoms), or when atoms j and k coincide.
    """
    if relative:
        delta = value
    else:
        current = dihedral_one(frame, i, j, k, l)
        if math.isnan(current):
            return False
        delta = value - current
    d0 = np.float64(frame[k, 0]) - frame[j, 0]
    d1 = np.float64(frame[k, 1]) - frame[j, 1]
    d2 = np.float64(frame[k, 2]) - frame[j, 2]
    if d0 == 0.0 and d1 == 0.0 and d2 == 0.0:
        return False  # j and k coincide: there is no axis to turn about
    axis_rt_into(
        np.float64(frame[j, 0]), np.float64(frame[j, 1]), np.float64(frame[j, 2]),
        d0, d1, d2, sign * delta, rt,
    )  # fmt: skip
    return True


@njit(cache=True)
def torsion_moves(frame, quartets, moving, offsets, signs, values, relative):
    """Set (or, if `relative`, turn by) each torsion of one frame in turn, in place.

    `values` (T,) radians: the target dihedral, or the change if `relative`.
    A torsion whose dihedral is undefined (collinear atoms) is left unchanged
    when setting, and so is one whose atoms j and k coincide.
    """
    rt = np.empty(12, dtype=np.float64)
    rot = rt[:9].reshape((3, 3))
    trans = rt[9:]
    for t in range(quartets.shape[0]):
        q = quartets[t]
        if _torsion_rt(frame, q[0], q[1], q[2], q[3], signs[t], values[t], relative, rt):
            apply_rt_indexed(frame, moving[offsets[t] : offsets[t + 1]], rot, trans, frame)


@njit(cache=True)
def turn_torsions(frame, quartets, moving, offsets, turns, out):
    """out = frame with torsion t turned by turns[t] (radians), one torsion after another."""
    copy_frame(frame, out)
    rt = np.empty(12, dtype=np.float64)
    for t in range(quartets.shape[0]):
        if turns[t] == 0.0:
            continue
        j = quartets[t, 1]
        k = quartets[t, 2]
        axis_rt_into(
            out[j, 0], out[j, 1], out[j, 2],
            out[k, 0] - out[j, 0], out[k, 1] - out[j, 1], out[k, 2] - out[j, 2],
            turns[t], rt,
        )  # fmt: skip
        for m in range(offsets[t], offsets[t + 1]):
            a = moving[m]
            x, y, z = out[a, 0], out[a, 1], out[a, 2]
            for d in range(3):
                out[a, d] = rt[3 * d] * x + rt[3 * d + 1] * y + rt[3 * d + 2] * z + rt[9 + d]


@njit(cache=True, inline="always")
def _turn_runs(frame, i, j, k, l, runs, sign, value, relative, rt):  # noqa: E741
    """One torsion of one frame (N, 3), in place, as `torsion_moves` does it."""
    if _torsion_rt(frame, i, j, k, l, sign, value, relative, rt):
        rotate_runs(frame.reshape(-1), runs, rt)


@njit(cache=True)
def turn_torsion(xyz, i, j, k, l, runs, sign, value, relative):  # noqa: E741
    """Set (or turn by) one torsion to `value` radians in every frame of xyz (F, N, 3).

    The one-torsion, one-value case of `torsion_runs`, with scalars for
    arguments: a call on one frame costs little more than the rotation.
    """
    rt = np.empty(12, dtype=np.float64)
    for f in range(xyz.shape[0]):
        _turn_runs(xyz[f], i, j, k, l, runs, sign, value, relative, rt)


@njit(cache=True)
def _frame_runs(frame, quartets, runs, run_offsets, signs, values, relative, rt):
    for t in range(quartets.shape[0]):
        _turn_runs(
            frame, quartets[t, 0], quartets[t, 1], quartets[t, 2], quartets[t, 3],
            runs[run_offsets[t] : run_offsets[t + 1]], signs[t], values[t], relative, rt,
        )  # fmt: skip


@njit(cache=True)
def torsion_runs(xyz, quartets, runs, run_offsets, signs, values, relative):
    """`torsion_moves` on every frame of xyz (F, N, 3), serially, moving sides as runs.

    `values` (F, T) radians. For one frame or a few: no parallel launch.
    """
    rt = np.empty(12, dtype=np.float64)
    for f in range(xyz.shape[0]):
        _frame_runs(xyz[f], quartets, runs, run_offsets, signs, values[f], relative, rt)


@njit(cache=True, parallel=True)
def torsion_runs_frames(xyz, quartets, runs, run_offsets, signs, values, relative):
    """`torsion_runs` with the frames shared among threads."""
    for f in prange(xyz.shape[0]):
        rt = np.empty(12, dtype=np.float64)
        _frame_runs(xyz[f], quartets, runs, run_offsets, signs, values[f], relative, rt)
