"""Rotations about an axis and dihedral angles: the public API over the kernels.

Angles are in degrees, coordinates in nanometres (any consistent length unit
works: nothing here depends on it). Each function validates its arguments once
and dispatches to a compiled kernel in :mod:`torsionkit.kernels`.
"""

from __future__ import annotations

import math
import os

import mdtraj as md
import numpy as np

from torsionkit._validation import (
    as_coordinates,
    as_direction,
    as_finite_scalar,
    as_index_array,
    as_output,
    as_point,
    as_quartets,
    describe,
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
    if isinstance(angle, float) or np.ndim(angle) == 0:
        thetas = np.empty(n_frames)
        thetas.fill(math.radians(as_finite_scalar(angle, "angle")))
        return thetas
    values = np.asarray(angle, dtype=np.float64)
    if values.shape != (n_frames,):
        raise InputError(
            f"angle must be a number or one value per frame, shape ({n_frames},); "
            f"got shape {values.shape}"
        )
    if not np.all(np.isfinite(values)):
        raise InputError(f"angle must be finite, got {values[~np.isfinite(values)][0]}")
    return np.deg2rad(values)


def _own_frames(xyz) -> np.ndarray:
    """The (F, N, 3) view of `xyz`'s own memory, to be rotated in place."""
    if isinstance(xyz, md.Trajectory):
        frames, name = xyz.xyz, "xyz.xyz"
    elif isinstance(xyz, np.ndarray):
        frames, name = xyz, "xyz"
    else:
        raise InputTypeError(
            f"xyz must be a numpy array or an mdtraj.Trajectory to be rotated in place, "
            f"got {describe(xyz)}"
        )
    if frames.dtype != np.float32 and frames.dtype != np.float64:
        raise InputTypeError(
            f"{name} must be float32 or float64 to be rotated in place, got {describe(frames)}"
        )
    if frames.ndim not in (2, 3) or frames.shape[-1] != 3:
        raise InputError(
            f"{name} must have shape (n_atoms, 3) or (n_frames, n_atoms, 3), "
            f"got shape {frames.shape}"
        )
    if not frames.flags.c_contiguous or not frames.flags.writeable:
        raise InputError(f"{name} must be C-contiguous and writeable to be rotated in place")
    return frames[None] if frames.ndim == 2 else frames


def _same_memory(a: np.ndarray, b: np.ndarray) -> bool:
    """Whether two arrays are views of exactly the same elements in the same layout."""
    return (
        a.__array_interface__["data"][0] == b.__array_interface__["data"][0]
        and a.size == b.size
        and a.dtype == b.dtype
        and a.flags.c_contiguous
        and b.flags.c_contiguous
    )


def rotate_about_axis(xyz, axis_point, direction, angle, atoms=None, *, out=None, inplace=False):
    """Rotate atoms about the line through `axis_point` along `direction`.

    Parameters
    ----------
    xyz : array_like, shape (n_atoms, 3) or (n_frames, n_atoms, 3), or mdtraj.Trajectory
        Coordinates; float32 and float64 keep their dtype, other real types
        (integers, float16) become float64. Not modified unless `inplace`
        (or `out` is `xyz`).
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
    out : numpy.ndarray, optional
        Where to write the result, instead of a new array: the shape of `xyz`
        and the result's dtype, C-contiguous. Saves allocating (and the first
        touch of) new memory on every call. It may be `xyz` itself (then as
        ``inplace=True``), but must not otherwise overlap it. If an error is
        raised after the checks of the arguments (non-finite coordinates),
        `out` may hold part of a result.
    inplace : bool
        Rotate `xyz` (a float32 or float64 C-contiguous array, or a
        Trajectory's ``xyz``) in place and return it. The coordinates are
        checked to be finite before any is changed.

    Returns
    -------
    numpy.ndarray or mdtraj.Trajectory
        A new array of the input's shape and dtype (a new Trajectory for a
        Trajectory input), or `out`, or `xyz` itself with ``inplace=True``.
        Arithmetic is float64; float32 results are rounded once.

    Raises
    ------
    TypeError
        `xyz` is not numeric (for ``inplace``, not a float32 or float64 array
        or Trajectory), `out` is not an array of the result's dtype, or an
        index or angle has the wrong type.
    ValueError
        Wrong shape of `xyz`, `out` or `angle`; non-finite coordinates (the
        first one is named; with ``inplace`` or `out`, the error says which
        argument); zero-length `direction`; an atom index out of range; `out`
        not C-contiguous, read-only or overlapping `xyz`; `out` given with
        ``inplace=True``.
    """
    if out is not None and not inplace:
        source = xyz.xyz if isinstance(xyz, md.Trajectory) else xyz
        inplace = out is source
    elif out is not None:
        raise InputError("out and inplace=True were both given: pass one of them")
    returned = xyz if inplace else out
    if inplace:
        frames, traj = _own_frames(xyz), None
        single = isinstance(xyz, np.ndarray) and xyz.ndim == 2
    else:
        frames, traj = coordinates_of(xyz, "xyz", check_finite=False)
        single = traj is None and np.ndim(xyz) == 2
    name = "xyz.xyz" if isinstance(xyz, md.Trajectory) else "xyz"
    n_frames, n_atoms = frames.shape[:2]
    axis_point = as_point(axis_point, "axis_point")
    direction = as_direction(direction, "direction")
    rts = _rotation.axis_rts(axis_point, direction, _per_frame_angles(angle, n_frames))
    indices = None if atoms is None else as_index_array(atoms, n_atoms, "atoms")
    if inplace:
        result = frames
    elif out is not None:
        shape = frames.shape[1:] if single else frames.shape
        result = as_output(out, shape, frames.dtype, "out").reshape(frames.shape)
        if np.may_share_memory(result, frames):
            if not _same_memory(result, frames):
                raise InputError("out overlaps xyz: pass a separate array, or inplace=True")
            inplace = True  # out is another view of xyz's own memory
    else:
        result = np.empty_like(frames)
    flat_in = frames.reshape(n_frames, -1)
    flat_out = result.reshape(n_frames, -1)
    shown = frames[0] if single else frames  # the input's own shape, for messages
    if indices is not None:
        ensure_finite(shown, name)
        if inplace:
            # each atom once: an atom listed twice would be turned twice
            if indices.size > 1 and not np.all(indices[1:] > indices[:-1]):
                indices = np.unique(indices)
        else:
            np.copyto(result, frames)
        _rotation.apply_rt_frames_indexed(frames, indices, rts, result)
        finite = True
    elif n_frames == 1 and inplace:
        finite = _rotation.rotate_flat_inplace(flat_in[0], rts[0])
    elif n_frames == 1:
        finite = _rotation.rotate_flat(flat_in[0], rts[0], flat_out[0])
    elif inplace:
        finite = _rotation.rotate_frames_inplace(flat_in, rts)
    else:
        finite = _rotation.rotate_frames(flat_in, rts, flat_out)
    if not finite:
        ensure_finite(shown, name)
        raise RuntimeError("the rotation kernel reported non-finite input that is not there")
    if returned is not None:
        return returned
    if traj is not None:
        return with_coordinates(traj, result)
    return result[0] if single else result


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
    np.multiply(degrees, 180.0 / np.pi, out=degrees)
    # One pass for both rare cases (the minimum is NaN if any angle is).
    lowest = degrees.min() if degrees.size else 0.0
    if np.isnan(lowest):
        ensure_finite(xyz, "traj" if source is None else "traj.xyz")
    if not lowest > -180.0:
        # An angle a hair above -pi can round to -180 in degrees: fold it onto +180.
        degrees[degrees <= -180.0] = 180.0
    return degrees
