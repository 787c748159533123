"""Argument checks for the public boundary.

Every public function validates its inputs once, here, and hands the kernels
contiguous arrays of the dtype they expect. Each helper names the argument and
what it got, in the manner of ``mdtraj.utils.ensure_type``.
"""

from __future__ import annotations

import math
import numbers

import numpy as np

from torsionkit.errors import InputError, InputTypeError

__all__ = [
    "as_coordinates",
    "as_count",
    "as_direction",
    "as_finite_scalar",
    "as_flag",
    "as_index_array",
    "as_output",
    "as_point",
    "as_quartets",
    "describe",
    "ensure_finite",
    "plural",
]


def describe(value) -> str:
    """Short description of a value for an error message."""
    if isinstance(value, np.ndarray):
        return f"an array of shape {value.shape} and dtype {value.dtype}"
    return f"{type(value).__name__} {value!r}"[:120]


def plural(n: int, noun: str) -> str:
    """``"1 frame"``, ``"2 frames"``: a count and its noun, for messages."""
    return f"{n} {noun}{'' if n == 1 else 's'}"


def _as_float_array(value, name: str) -> np.ndarray:
    if isinstance(value, (str, bytes)):
        raise InputTypeError(f"{name} must be an array of numbers, got {describe(value)}")
    try:
        array = np.asarray(value)
    except Exception as exc:  # ragged lists and other junk
        raise InputTypeError(f"{name} must be an array of numbers, got {describe(value)}") from exc
    # floating or integer kinds (not bool, complex, object, strings)
    if array.dtype.kind not in "fiu":
        raise InputTypeError(f"{name} must be an array of real numbers, got {describe(array)}")
    return array


def ensure_finite(array: np.ndarray, name: str) -> None:
    """Raise a ValueError naming the first NaN or infinite entry of `array`, if any.

    Public for callers that skip the check in :func:`as_coordinates` because
    their result shows whether one is needed (a kernel that returns NaN for
    NaN input).
    """
    # A float64 sum is NaN or infinite exactly when some entry is (float32 and
    # float64 coordinates cannot overflow it), and it allocates nothing: the
    # full element-wise search runs only to report where the bad entry is.
    if np.isfinite(np.sum(array, dtype=np.float64)):
        return
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        where = ", ".join(str(int(i)) for i in bad)
        raise InputError(f"{name} must be finite, got {array[tuple(bad)]} at index [{where}]")


def as_coordinates(
    xyz, name: str = "xyz", *, allow_frames: bool = True, check_finite: bool = True
) -> np.ndarray:
    """Check a coordinate array of shape (n_atoms, 3) or (n_frames, n_atoms, 3).

    Floating arrays keep their dtype (float32 or float64, C-contiguous);
    integer arrays become float64. The input itself is never modified.

    Raises
    ------
    TypeError
        If `xyz` is not numeric.
    ValueError
        If its shape is wrong or it holds NaN or infinity.
    """
    array = _as_float_array(xyz, name)
    shapes = "(n_atoms, 3) or (n_frames, n_atoms, 3)" if allow_frames else "(n_atoms, 3)"
    ndims = (2, 3) if allow_frames else (2,)
    if array.ndim not in ndims or array.shape[-1] != 3:
        raise InputError(f"{name} must have shape {shapes}, got shape {array.shape}")
    if array.dtype not in (np.float32, np.float64):
        array = array.astype(np.float64)
    array = np.ascontiguousarray(array)
    if check_finite:
        ensure_finite(array, name)
    return array


def as_output(out, shape: tuple, dtype, name: str = "out") -> np.ndarray:
    """Check a caller's array to write a result of `shape` and `dtype` into.

    Raises
    ------
    TypeError
        If `out` is not a numpy array or has another dtype (no casting).
    ValueError
        If its shape differs, or it is not C-contiguous or not writeable.
    """
    if not isinstance(out, np.ndarray):
        raise InputTypeError(f"{name} must be a numpy array, got {describe(out)}")
    if out.dtype != dtype:
        raise InputTypeError(
            f"{name} must have dtype {np.dtype(dtype)} (the result's), got {describe(out)}"
        )
    if out.shape != tuple(shape):
        raise InputError(f"{name} must have shape {tuple(shape)}, got shape {out.shape}")
    if not out.flags.c_contiguous:
        raise InputError(f"{name} must be C-contiguous")
    if not out.flags.writeable:
        raise InputError(f"{name} is read-only")
    return out


def as_point(point, name: str = "point") -> np.ndarray:
    """Check a finite 3-vector; returns float64 of shape (3,)."""
    array = _as_float_array(point, name)
    if array.shape != (3,):
        raise InputError(f"{name} must have shape (3,), got shape {array.shape}")
    array = array.astype(np.float64)
    x, y, z = array.tolist()
    # three floats are checked faster in Python than by a numpy reduction
    if not (math.isfinite(x) and math.isfinite(y) and math.isfinite(z)):
        ensure_finite(array, name)
    return array


def as_direction(direction, name: str = "direction") -> np.ndarray:
    """Check a finite, non-zero 3-vector; returns it as a float64 unit vector."""
    x, y, z = as_point(direction, name).tolist()
    scale = max(abs(x), abs(y), abs(z))
    if scale == 0.0:
        raise InputError(f"{name} must have non-zero length, got {[x, y, z]}")
    # Scaling by the largest component first keeps tiny directions from underflowing.
    # The squared length is numpy's dot, as it always was, so that a direction
    # keeps its last bits from one release to the next.
    scaled = np.array([x / scale, y / scale, z / scale])
    return scaled / math.sqrt(np.dot(scaled, scaled))


def as_flag(value, name: str) -> bool:
    """Check True or False (a numpy bool too) and return it as a Python bool.

    A string such as ``"no"`` is truthy to Python, so it is refused, not read.
    """
    if not isinstance(value, (bool, np.bool_)):
        raise InputTypeError(f"{name} must be True or False, got {describe(value)}")
    return bool(value)


def as_finite_scalar(value, name: str) -> float:
    """Check a finite real number and return it as a Python float."""
    if type(value) is not float and (
        isinstance(value, bool) or not isinstance(value, (numbers.Real, np.number))
    ):
        raise InputTypeError(f"{name} must be a real number, got {describe(value)}")
    result = float(value)
    if not math.isfinite(result):
        raise InputError(f"{name} must be finite, got {result}")
    return result


def as_count(value, name: str, minimum: int = 0, maximum: int | None = None) -> int:
    """Check an integer (a numpy integer too, not a bool) in [minimum, maximum]; return it as int.

    Raises
    ------
    InputTypeError
        If `value` is not an integer.
    InputError
        If it is below `minimum` or above `maximum`.
    """
    if isinstance(value, (bool, np.bool_)) or not isinstance(value, numbers.Integral):
        raise InputTypeError(f"{name} must be an integer, got {describe(value)}")
    if value < minimum:
        raise InputError(f"{name} must be at least {minimum}, got {int(value)}")
    if maximum is not None and value > maximum:
        raise InputError(f"{name} must be at most {maximum}, got {int(value)}")
    return int(value)


def as_index_array(atoms, n_atoms: int, name: str = "atoms") -> np.ndarray:
    """Check a 1-D array of atom indices in [0, n_atoms); returns int64.

    Raises
    ------
    TypeError
        If `atoms` holds non-integers (booleans included).
    ValueError
        If it is not 1-D or an index is out of range.
    """
    array = np.asarray(atoms)
    if array.size == 0:
        return np.zeros(0, dtype=np.int64)
    if not np.issubdtype(array.dtype, np.integer):
        raise InputTypeError(f"{name} must hold integer atom indices, got {describe(array)}")
    if array.ndim != 1:
        raise InputError(f"{name} must be one-dimensional, got shape {array.shape}")
    bad = (array < 0) | (array >= n_atoms)
    if np.any(bad):
        raise InputError(
            f"{name} holds atom index {int(array[bad][0])}, out of range for {n_atoms} atoms"
        )
    return np.ascontiguousarray(array, dtype=np.int64)


def as_quartets(quartets, n_atoms: int, name: str = "quartets") -> np.ndarray:
    """Check atom quartets of shape (4,) or (n, 4); returns int64 (n, 4).

    Raises
    ------
    TypeError
        If the indices are not integers.
    ValueError
        If the shape is wrong, an index is out of range or a quartet repeats an atom.
    """
    array = np.asarray(quartets)
    if array.ndim == 1 and array.shape == (4,):
        array = array[None, :]
    if array.ndim != 2 or array.shape[1] != 4:
        raise InputError(f"{name} must have shape (4,) or (n, 4), got shape {array.shape}")
    if array.size and not np.issubdtype(array.dtype, np.integer):
        raise InputTypeError(f"{name} must hold integer atom indices, got {describe(array)}")
    array = np.ascontiguousarray(array, dtype=np.int64)
    if array.shape[0] == 0:
        return array
    # Array methods, and the per-row searches only on failure: these checks
    # run on every call of the public functions, often on a handful of quartets.
    if array.min() < 0 or array.max() >= n_atoms:
        row = int(((array < 0) | (array >= n_atoms)).any(axis=1).argmax())
        quartet = array[row]
        bad = quartet[(quartet < 0) | (quartet >= n_atoms)][0]
        raise InputError(
            f"{name}[{row}] = {quartet.tolist()} holds atom index {int(bad)}, "
            f"out of range for {n_atoms} atoms"
        )
    ordered = np.sort(array, axis=1)
    repeats = ordered[:, 1:] == ordered[:, :-1]
    if repeats.any():
        row = int(repeats.any(axis=1).argmax())
        raise InputError(f"{name}[{row}] = {array[row].tolist()} repeats an atom")
    return array
