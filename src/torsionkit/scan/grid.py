"""Grids of torsion angles for dihedral scans, in the TorsionDrive convention.

A spacing ``s`` (degrees) must divide 360; the full axis is then
``-180 + s, -180 + 2 s, ..., 180``, every angle in (-180, 180]. A range
``(lo, hi)`` keeps the points of that lattice with ``lo <= angle <= hi``,
read on the unwrapped circle: ``lo`` lies in [-180, 180] and ``hi`` in
``[lo, lo + 360)``, so ``(150, 210)`` is the 60-degree window through 180
(TorsionDrive's dihedral ranges wrap the same way). The angles are reported
wrapped into (-180, 180] but kept in the order of the walk from ``lo`` to ``hi``,
so neighbouring entries are neighbouring grid points.

Grid points of an N-D scan are the Cartesian product of the axes, in C order
(the last torsion varies fastest), as ``numpy.ndindex`` walks them.
"""

from __future__ import annotations

import numbers

import numpy as np

from torsionkit._validation import as_finite_scalar, describe
from torsionkit.errors import InputError, InputTypeError

__all__ = ["MAX_GRID_POINTS", "grid_axis", "grid_neighbors", "grid_points", "scan_grid"]

#: Largest grid :func:`torsionkit.scan` runs without ``allow_large_grid=True``.
#: Each grid point holds a copy of the coordinates (and, relaxed, several
#: relaxations), so a careless four-torsion scan at 15 degrees (331 776
#: points) should be a decision, not an accident.
MAX_GRID_POINTS = 10_000

_TOL = 1e-9


def _wrap(angles: np.ndarray) -> np.ndarray:
    """Angles in degrees folded into (-180, 180]."""
    wrapped = np.mod(np.asarray(angles, dtype=np.float64) + 180.0, 360.0) - 180.0
    wrapped[np.abs(wrapped + 180.0) < _TOL] = 180.0
    return wrapped


def _check_spacing(spacing, name: str) -> tuple[float, int]:
    value = as_finite_scalar(spacing, name)
    if value <= 0.0:
        raise InputError(f"{name} must be a positive number of degrees, got {value}")
    n = round(360.0 / value)
    if n < 1 or abs(n * value - 360.0) > 1e-6:
        raise InputError(
            f"{name} must divide 360 degrees (15, 30, 7.5, ...), got {value}: "
            f"360 / {value} = {360.0 / value:.6g} is not a whole number"
        )
    return 360.0 / n, n


def grid_axis(
    spacing, range_=None, *, name: str = "spacing", range_name: str = "range"
) -> np.ndarray:
    """The angles of one torsion's axis: a lattice of `spacing`, optionally a window.

    Parameters
    ----------
    spacing : float
        Degrees between grid points; must divide 360.
    range_ : (float, float), optional
        ``(lo, hi)`` degrees: keep the lattice points with ``lo <= angle <= hi``
        on the unwrapped circle, ``-180 <= lo <= 180`` and ``lo <= hi < lo + 360``.
        A window through 180 is written with ``hi > 180``, e.g. ``(150, 210)``.
    name, range_name : str
        How error messages call the spacing and the range (``"spacing[1]"``, ...).

    Returns
    -------
    numpy.ndarray, shape (n,), float64
        Degrees in (-180, 180], in walking order from ``lo`` to ``hi`` (the full
        axis starts at ``-180 + spacing``).

    Raises
    ------
    TypeError
        If `spacing` or a range bound is not a number, or the range not a pair.
    ValueError
        If `spacing` does not divide 360, the range is reversed, too wide or out
        of bounds, or it holds no grid point.
    """
    step, n = _check_spacing(spacing, name)
    lattice = -180.0 + step * np.arange(1, n + 1)
    if range_ is None:
        return lattice
    where = range_name
    if isinstance(range_, (str, bytes)) or np.ndim(range_) != 1 or len(range_) != 2:
        raise InputTypeError(f"{where} must be a pair (lo, hi) of degrees, got {describe(range_)}")
    lo = as_finite_scalar(range_[0], f"{where}[0]")
    hi = as_finite_scalar(range_[1], f"{where}[1]")
    if not -180.0 <= lo <= 180.0:
        raise InputError(f"{where} = ({lo:g}, {hi:g}): lo must lie in [-180, 180]")
    if hi < lo:
        raise InputError(
            f"{where} = ({lo:g}, {hi:g}) is empty (hi < lo); a window through 180 "
            f"is written with hi above 180, e.g. (150, 210)"
        )
    if hi - lo >= 360.0:
        raise InputError(f"{where} = ({lo:g}, {hi:g}) spans 360 degrees or more; omit it")
    # Lattice points on the unwrapped stretch [-180, 540), walked upwards from lo.
    unwrapped = -180.0 + step * np.arange(1, 2 * n + 1)
    inside = unwrapped[(unwrapped >= lo - _TOL) & (unwrapped <= hi + _TOL)]
    if inside.size == 0:
        raise InputError(
            f"{where} = ({lo:g}, {hi:g}) holds no grid point of spacing {step:g} "
            f"(grid angles are -180 + k * {step:g})"
        )
    return _wrap(inside)


def _explicit_axis(values, name: str) -> np.ndarray:
    if isinstance(values, (str, bytes, numbers.Number)):
        raise InputTypeError(f"{name} must be a 1-D sequence of angles, got {describe(values)}")
    array = np.asarray(values)
    if array.dtype == object or not np.issubdtype(array.dtype, np.number):
        raise InputTypeError(f"{name} must hold numbers (degrees), got {describe(array)}")
    if array.ndim != 1 or array.size == 0:
        raise InputError(
            f"{name} must be a non-empty 1-D sequence of angles, got shape {array.shape}"
        )
    array = array.astype(np.float64)
    if not np.all(np.isfinite(array)):
        raise InputError(f"{name} must be finite, got {array[~np.isfinite(array)][0]}")
    wrapped = _wrap(array)
    for a in range(wrapped.size):
        for b in range(a):
            gap = abs(wrapped[a] - wrapped[b])
            if min(gap, 360.0 - gap) < 1e-6:
                raise InputError(
                    f"{name} repeats an angle: entries {b} and {a} ({array[b]:g} and "
                    f"{array[a]:g}) are the same torsion angle"
                )
    return wrapped


def scan_grid(n_torsions: int, spacing=15.0, ranges=None, grids=None) -> tuple[np.ndarray, ...]:
    """The axes of a scan over `n_torsions` torsions.

    Parameters
    ----------
    n_torsions : int
        Number of scanned torsions, T >= 1.
    spacing : float or sequence of T floats
        Degrees between grid points, one for all torsions or one each; must
        divide 360. Ignored when `grids` is given.
    ranges : None, (lo, hi), or sequence of T pairs-or-None
        Windows as in :func:`grid_axis`; one pair for all torsions, or one per
        torsion (None: the full circle).
    grids : sequence of T 1-D sequences, optional
        Explicit angles (degrees) per torsion, in the order to scan them;
        wrapped into (-180, 180]. Excludes `ranges`.

    Returns
    -------
    tuple of T numpy.ndarray
        The angles of each axis, degrees in (-180, 180].

    Raises
    ------
    TypeError, ValueError
        For the causes :func:`grid_axis` lists, a count that does not match
        `n_torsions`, repeated explicit angles, or `grids` with `ranges`.
    """
    for name, value in (("grids", grids), ("ranges", ranges)):
        if value is not None and (isinstance(value, (str, bytes)) or not hasattr(value, "__len__")):
            raise InputTypeError(
                f"{name} must be a sequence with one entry per torsion"
                f"{' (or one (lo, hi) pair)' if name == 'ranges' else ''}, got {describe(value)}"
            )
    if grids is not None:
        if ranges is not None:
            raise InputError("give either grids or ranges, not both (grids lists the angles)")
        if len(grids) != n_torsions:
            raise InputError(
                f"grids must hold one sequence of angles per torsion ({n_torsions}), "
                f"got {describe(grids)}"
            )
        return tuple(_explicit_axis(g, f"grids[{t}]") for t, g in enumerate(grids))
    if np.ndim(spacing) == 0:
        spacings = [spacing] * n_torsions
    else:
        spacings = list(spacing)
        if len(spacings) != n_torsions:
            raise InputError(
                f"spacing must be one number or one per torsion ({n_torsions}), "
                f"got {len(spacings)} values"
            )
    if ranges is None:
        per_range = [None] * n_torsions
    elif len(ranges) == 2 and all(isinstance(r, numbers.Real) for r in ranges):
        # One (lo, hi) pair for every torsion; np.ndim would choke on [(lo, hi), None].
        per_range = [ranges] * n_torsions
    else:
        per_range = list(ranges)
        if len(per_range) != n_torsions:
            raise InputError(
                f"ranges must be one (lo, hi) pair or one per torsion ({n_torsions}), "
                f"got {len(per_range)} entries"
            )
    scalar = np.ndim(spacing) == 0
    return tuple(
        grid_axis(
            s,
            r,
            name="spacing" if scalar else f"spacing[{t}]",
            range_name="ranges"
            if ranges is not None and per_range[0] is ranges
            else f"ranges[{t}]",
        )
        for t, (s, r) in enumerate(zip(spacings, per_range, strict=True))
    )


def grid_points(axes) -> np.ndarray:
    """Every grid point of `axes`, in C order (the last axis varies fastest).

    Parameters
    ----------
    axes : sequence of T 1-D arrays
        The angles of each axis (degrees), as :func:`scan_grid` returns them.

    Returns
    -------
    numpy.ndarray, shape (G, T), float64
        Row g holds the angles of grid point g, ``G = prod(len(a) for a in axes)``;
        the same rows, in the same order, as ``itertools.product(*axes)``.
    """
    arrays = [np.asarray(a, dtype=np.float64).ravel() for a in axes]
    n_axes = len(arrays)
    out = np.empty((*(a.size for a in arrays), n_axes), dtype=np.float64)
    # Broadcast each axis along its own dimension: no Python loop over points.
    for t, axis in enumerate(arrays):
        view = [1] * n_axes
        view[t] = axis.size
        out[..., t] = axis.reshape(view)
    return out.reshape(-1, n_axes)


def _is_full_circle(axis: np.ndarray) -> bool:
    """True if `axis` is an evenly spaced lattice around the whole circle."""
    n = axis.size
    if n < 3:
        return False
    steps = np.mod(np.diff(np.append(axis, axis[0])), 360.0)
    return bool(np.all(np.abs(steps - 360.0 / n) < 1e-6))


def grid_neighbors(axes) -> np.ndarray:
    """Neighbours of each grid point: (G, 2 T) int64 flat indices, -1 padding.

    Two points are neighbours when they differ by one step along one axis; an
    axis that goes all the way round the circle wraps (its first and last
    angles are neighbours), as in TorsionDrive's wavefront propagation.
    """
    shape = tuple(len(a) for a in axes)
    periodic = [_is_full_circle(np.asarray(a)) for a in axes]
    n_points = int(np.prod(shape))
    out = np.full((n_points, 2 * len(shape)), -1, dtype=np.int64)
    for flat, index in enumerate(np.ndindex(*shape)):
        column = 0
        for dim, size in enumerate(shape):
            found = []
            for delta in (-1, 1):
                other = index[dim] + delta
                if periodic[dim]:
                    other %= size
                elif not 0 <= other < size:
                    continue
                if other != index[dim] and other not in found:
                    found.append(other)
            for other in found:
                moved = (*index[:dim], other, *index[dim + 1 :])
                out[flat, column] = np.ravel_multi_index(moved, shape)
                column += 1
    return out
