"""Plain-numpy references that the compiled kernels are held to.

Written independently of torsionkit's kernels, for clarity over speed:

- rotation: the seven steps of G. Murray's derivation, T^-1 Rx^-1 Ry^-1 Rz(θ)
  Ry Rx T, as explicit 4x4 matrices multiplied together;
- dihedral: the angle between the normals of the planes i-j-k and j-k-l by
  arccos, with its sign from the triple product;
- torsion moves: rotate the moving atoms one by one with the seven-step matrix.

Angles are radians here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["dihedral", "rotate", "scan_axis", "set_torsion", "seven_step_matrix", "splitmix64"]


def _translation(offset) -> np.ndarray:
    m = np.eye(4)
    m[:3, 3] = offset
    return m


def seven_step_matrix(point, direction, theta) -> np.ndarray:
    """Murray's seven-step product for the axis through `point` along `direction`.

    1. T moves `point` to the origin;
    2. Rx turns the axis about x into the xz-plane;
    3. Ry turns it about y onto the z-axis;
    4. Rz(θ) is the rotation itself;
    5-7. Ry^-1, Rx^-1, T^-1 undo steps 3, 2, 1.

    Rx divides by d = sqrt(v² + w²), which vanishes for an axis along x: there
    the axis already lies in the xz-plane, so Rx is the identity.
    """
    u, v, w = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    t = _translation(-np.asarray(point, dtype=np.float64))
    d = np.hypot(v, w)
    rx = np.eye(4)
    if d > 1e-300:
        rx[1:3, 1:3] = [[w / d, -v / d], [v / d, w / d]]
    ry = np.eye(4)
    ry[0, 0], ry[0, 2], ry[2, 0], ry[2, 2] = d, -u, u, d
    rz = np.eye(4)
    c, s = np.cos(theta), np.sin(theta)
    rz[:2, :2] = [[c, -s], [s, c]]
    # The inverses of rotations are their transposes; of T, the opposite shift.
    t_inv = _translation(np.asarray(point, dtype=np.float64))
    return t_inv @ rx.T @ ry.T @ rz @ ry @ rx @ t


def rotate(xyz, point, direction, theta) -> np.ndarray:
    """Rotate points (..., 3) with the seven-step matrix; float64 result."""
    m = seven_step_matrix(point, direction, theta)
    pts = np.asarray(xyz, dtype=np.float64)
    homogeneous = np.concatenate([pts, np.ones((*pts.shape[:-1], 1))], axis=-1)
    return (homogeneous @ m.T)[..., :3]


def dihedral(p0, p1, p2, p3) -> float:
    """Dihedral of four points in radians, (-pi, pi], by arccos of the plane normals.

    Returns nan when either plane is undefined (collinear points).
    """
    p0, p1, p2, p3 = (np.asarray(p, dtype=np.float64) for p in (p0, p1, p2, p3))
    b1, b2, b3 = p1 - p0, p2 - p1, p3 - p2
    n1 = np.cross(b1, b2)
    n2 = np.cross(b2, b3)
    if np.linalg.norm(n1) <= 1e-6 * np.linalg.norm(b1) * np.linalg.norm(b2) or np.linalg.norm(
        n2
    ) <= 1e-6 * np.linalg.norm(b2) * np.linalg.norm(b3):
        return float("nan")
    cos_angle = np.dot(n1, n2) / (np.linalg.norm(n1) * np.linalg.norm(n2))
    angle = np.arccos(np.clip(cos_angle, -1.0, 1.0))
    # Positive when, looking down b2, the far bond turns clockwise from the near one.
    if np.dot(np.cross(n1, n2), b2) < 0:
        angle = -angle
    return float(np.pi if angle <= -np.pi else angle)


def set_torsion(frame, quartet, moving, target, moving_side_is_last=True) -> np.ndarray:
    """Set one dihedral of one frame (N, 3) by rotating the `moving` atoms about j -> k."""
    out = np.asarray(frame, dtype=np.float64).copy()
    i, j, k, l = quartet  # noqa: E741
    current = dihedral(out[i], out[j], out[k], out[l])
    delta = target - current
    theta = delta if moving_side_is_last else -delta
    moving = np.asarray(moving)
    out[moving] = rotate(out[moving], out[j], out[k] - out[j], theta)
    return out


# --- dihedral scans (issue 6) ---------------------------------------------------------------


def scan_axis(spacing, lo=None, hi=None) -> list[float]:
    """TorsionDrive grid angles by brute force: every whole multiple k of `spacing` from -180.

    The full axis is -180 + k * spacing for k = 1 .. 360 / spacing. With a window,
    walk k upwards through two turns and keep -180 + k * spacing in [lo, hi],
    then wrap each kept angle into (-180, 180].
    """
    n = round(360.0 / spacing)
    ks = range(1, n + 1) if lo is None else range(1, 2 * n + 1)
    kept = []
    for k in ks:
        angle = -180.0 + k * spacing
        if lo is None or lo - 1e-9 <= angle <= hi + 1e-9:
            kept.append(angle - 360.0 if angle > 180.0 + 1e-9 else angle)
    return kept


def splitmix64(seed: int, n: int) -> list[int]:
    """The first `n` outputs of Vigna's splitmix64 for `seed`, with Python integers."""
    mask = (1 << 64) - 1
    state = seed & mask
    out = []
    for _ in range(n):
        state = (state + 0x9E3779B97F4A7C15) & mask
        z = state
        z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & mask
        z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & mask
        out.append(z ^ (z >> 31))
    return out
