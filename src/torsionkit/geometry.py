"""Rotations about an axis and dihedral angles: the public API over the kernels.

Angles are in degrees, coordinates in nanometres (any consistent length unit
works: nothing here depends on it). Each function validates its arguments once
and dispatches to a compiled kernel in :mod:`torsionkit.kernels`.
"""

from __future__ import annotations

import os

import mdtraj as md
import numpy as np

from torsionkit._validation import (
    as_coordinates,
    as_direction,
    as_finite_scalar,
    as_index_array,
    as_point,
    as_quartets,
    ensure_finite,
)
from torsionkit.errors import InputError, InputTypeError
from torsionkit.kernels import dihedral as _dihedral
from torsionkit.kernels import rotation as _rotation

# Below this many dihedrals (~40 ns each) one thread beats a parallel launch.
_PARALLEL_DIHEDRALS = 20_000

__all__ = [
    "compute_dihedrals",
    "rotate_about_axis",
    "rotate_point",
    "rotation_matrix",
]


def coordinates_of(
    value, name: str = "traj", *, check_finite: bool = True
) -> tuple[np.ndarray, md.Trajectory | None]:
    """Coordinates of a Trajectory or an array, as (F, N, 3), and the Trajectory if any.

    An (N, 3) array is taken as one frame. Arrays keep float32 or float64.
    """
    if isinstance(value, md.Trajectory):
        return as_coordinates(value.xyz, f"{name}.xyz", check_finite=check_finite), value
    if isinstance(value, (str, os.PathLike)):
        raise InputTypeError(
            f"{name} must be an mdtraj.Trajectory or a coordinate array, got the path "
            f"{str(value)!r}: load it first, e.g. mdtraj.load({str(value)!r})"
        )
    xyz = as_coordinates(value, name, check_finite=check_finite)
    return (xyz[None] if xyz.ndim == 2 else xyz), None


def with_coordinates(traj: md.Trajectory, xyz: np.ndarray) -> md.Trajectory:
    """A new Trajectory with `traj`'s topology, times and box, and coordinates `xyz`."""
    return md.Trajectory(
        xyz,
        traj.topology,
        time=traj.time.copy(),
        unitcell_lengths=None if traj.unitcell_lengths is None else traj.unitcell_lengths.copy(),
        unitcell_angles=None if traj.unitcell_angles is None else traj.unitcell_angles.copy(),
    )


def rotation_matrix(point, direction, angle) -> np.ndarray:
    """Affine matrix of the rotation by `angle` about the line through `point`.

    Parameters
    ----------
    point : array_like, shape (3,)
        Any point on the axis.
    direction : array_like, shape (3,)
        Direction of the axis; any non-zero length (it is normalised).
    angle : float
        Degrees, right-handed about `direction`.

    Returns
    -------
    numpy.ndarray, shape (4, 4), float64
        ``M`` with ``M @ [x, y, z, 1] = [x', y', z', 1]`` (Murray's matrix).

    Raises
    ------
    TypeError, ValueError
        If a vector has the wrong shape or is not finite, `direction` has zero
        length, or `angle` is not a finite number.
    """
    point = as_point(point, "point")
    direction = as_direction(direction, "direction")
    theta = np.deg2rad(as_finite_scalar(angle, "angle"))
    return _rotation.murray_matrix(point, direction, theta)


def rotate_point(point, axis_point, direction, angle) -> np.ndarray:
    """Rotate one point about an axis with Murray's closed form.

    Parameters
    ----------
    point : array_like, shape (3,)
        The point to rotate.
    axis_point : array_like, shape (3,)
        Any point on the axis.
    direction : array_like, shape (3,)
        Direction of the axis, any non-zero length.
    angle : float
        Degrees, right-handed about `direction`.

    Returns
    -------
    numpy.ndarray, shape (3,), float64

    Raises
    ------
    TypeError, ValueError
        As :func:`rotation_matrix`, and for a non-finite `point`.
    """
    xyz = as_point(point, "point")
    axis_point = as_point(axis_point, "axis_point")
    direction = as_direction(direction, "direction")
    theta = np.deg2rad(as_finite_scalar(angle, "angle"))
    return _rotation.rotate_point(xyz, axis_point, direction, theta)


def _per_frame_angles(angle, n_frames: int) -> np.ndarray:
    """Angles in radians, shape (n_frames,), from a scalar or one value per frame."""
    if np.ndim(angle) == 0:
        return np.full(n_frames, np.deg2rad(as_finite_scalar(angle, "angle")))
    values = np.asarray(angle, dtype=np.float64)
    if values.shape != (n_frames,):
        raise InputError(
            f"angle must be a number or one value per frame, shape ({n_frames},); "
            f"got shape {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        raise InputError(f"angle must be finite, got {values[~np.isfinite(values)][0]}")
    return np.deg2rad(values)


def rotate_about_axis(xyz, axis_point, direction, angle, atoms=None):
    """Rotate atoms about the line through `axis_point` along `direction`.

    Parameters
    ----------
    xyz : array_like, shape (n_atoms, 3) or (n_frames, n_atoms, 3), or mdtraj.Trajectory
        Coordinates; float32 and float64 keep their dtype, other real types
        (integers, float16) become float64. The input is not modified.
    axis_point : array_like, shape (3,)
        Any point on the axis, the same for every frame.
    direction : array_like, shape (3,)
        Direction of the axis, any non-zero length.
    angle : float or array_like, shape (n_frames,)
        Degrees, right-handed about `direction`; one value for all frames or
        one per frame.
    atoms : array_like of int, optional
        Zero-based indices of the atoms to rotate (default: all). The others
        are copied unchanged, bit for bit.

    Returns
    -------
    numpy.ndarray or mdtraj.Trajectory
        A new array of the input's shape and dtype (a new Trajectory for a
        Trajectory input). Arithmetic is float64; float32 results are rounded
        once.

    Raises
    ------
    TypeError, ValueError
        Wrong shape or dtype, non-finite values, zero-length `direction`, an
        atom index out of range, or `angle` of the wrong length.
    """
    frames, traj = coordinates_of(xyz, "xyz")
    single = traj is None and np.ndim(xyz) == 2
    n_frames, n_atoms = frames.shape[:2]
    axis_point = as_point(axis_point, "axis_point")
    direction = as_direction(direction, "direction")
    thetas = _per_frame_angles(angle, n_frames)
    rot = np.empty((n_frames, 3, 3))
    trans = np.empty((n_frames, 3))
    for f, theta in enumerate(thetas):
        rot[f], trans[f] = _rotation.axis_rt(axis_point, direction, theta)
    if atoms is None:
        out = np.empty_like(frames)
        _rotation.apply_rt_frames(frames, rot, trans, out)
    else:
        indices = as_index_array(atoms, n_atoms, "atoms")
        out = frames.copy()
        _rotation.apply_rt_frames_indexed(frames, indices, rot, trans, out)
    if traj is not None:
        return with_coordinates(traj, out)
    return out[0] if single else out


def compute_dihedrals(traj, quartets) -> np.ndarray:
    """Dihedral angles of atom quartets in every frame, in degrees.

    Parameters
    ----------
    traj : mdtraj.Trajectory or array_like, shape (n_frames, n_atoms, 3) or (n_atoms, 3)
        Coordinates (an (n_atoms, 3) array is one frame).
    quartets : array_like of int, shape (n_quartets, 4) or (4,)
        Zero-based atom indices (i, j, k, l); the angle is about the bond j-k.

    Returns
    -------
    numpy.ndarray, shape (n_frames, n_quartets), float64
        Degrees in (-180, 180], with the IUPAC sign (as mdtraj). NaN where
        three consecutive atoms are collinear (the sine of a bond angle below
        ``1e-6``), so the dihedral is undefined.

    Raises
    ------
    TypeError, ValueError
        If `traj` is not coordinates, a coordinate of an atom in a quartet is
        NaN or infinite (atoms no quartet uses are not searched), or a quartet
        has the wrong shape, an index out of range or a repeated atom.
    """
    # NaN or infinite coordinates can only show up as NaN angles, so the whole
    # array is searched for them only when the result has a NaN.
    xyz, source = coordinates_of(traj, "traj", check_finite=False)
    quartets = as_quartets(quartets, xyz.shape[1], "quartets")
    small = xyz.shape[0] < 2 or xyz.shape[0] * quartets.shape[0] < _PARALLEL_DIHEDRALS
    degrees = (_dihedral.dihedrals_serial if small else _dihedral.dihedrals)(xyz, quartets)
    if np.isnan(degrees).any():
        ensure_finite(xyz, "traj" if source is None else "traj.xyz")
    np.multiply(degrees, 180.0 / np.pi, out=degrees)
    # An angle a hair above -pi can round to -180 in degrees: fold it onto +180.
    degrees[degrees <= -180.0] = 180.0
    return degrees
