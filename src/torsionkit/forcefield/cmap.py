"""CMAP bicubic patch coefficients, computed as OpenMM computes them."""

from __future__ import annotations

import numpy as np

__all__ = ["cmap_coefficients"]


def _bicubic_inverse() -> np.ndarray:
    """Matrix taking corner values and derivatives to bicubic coefficients.

    p(u, v) = sum c[4 i + j] u^i v^j on the unit square; the inputs are f,
    f_u, f_v, f_uv at the corners (0,0), (1,0), (1,1), (0,1), in that order
    within each group of four (OpenMM's order).
    """
    corners = [(0, 0), (1, 0), (1, 1), (0, 1)]
    rows = []
    for du, dv in ((0, 0), (1, 0), (0, 1), (1, 1)):
        for u, v in corners:
            row = np.zeros(16)
            for i in range(4):
                for j in range(4):
                    if i < du or j < dv:
                        continue
                    fi = 1.0 if du == 0 else float(i)
                    fj = 1.0 if dv == 0 else float(j)
                    row[4 * i + j] = fi * fj * u ** (i - du) * v ** (j - dv)
            rows.append(row)
    return np.linalg.inv(np.array(rows))


def _periodic_derivative(values, axis, x):
    """Derivative at the knots x[:-1] of the periodic cubic spline through `values`."""
    from scipy.interpolate import CubicSpline

    size = values.shape[axis]
    closed = np.concatenate([values, np.take(values, [0], axis=axis)], axis=axis)
    spline = CubicSpline(x, closed, axis=axis, bc_type="periodic")
    return np.take(spline(x, 1), np.arange(size), axis=axis)


def cmap_coefficients(maps) -> tuple[np.ndarray, np.ndarray]:
    """Bicubic patch coefficients of CMAP grids, as OpenMM computes them.

    Derivatives at the grid points come from periodic cubic splines along
    each angle (and the cross derivative from a spline of the psi
    derivative along phi), as in OpenMM's ``CMAPTorsionForceImpl``.

    Parameters
    ----------
    maps : list of float64 (size, size)
        Energy grids indexed [phi, psi], angles k 2 pi / size.

    Returns
    -------
    coeff : float64 (n_maps, G, G, 16)
        G is the largest size; patch (s, t) of map m is coeff[m, s, t].
    sizes : int64 (n_maps,)
    """
    if not maps:
        return np.zeros((1, 1, 1, 16)), np.ones(1, dtype=np.int64)
    big = max(m.shape[0] for m in maps)
    coeff = np.zeros((len(maps), big, big, 16))
    sizes = np.array([m.shape[0] for m in maps], dtype=np.int64)
    inverse = _bicubic_inverse()
    for k, grid in enumerate(maps):
        size = grid.shape[0]
        x = np.arange(size + 1) * 2 * np.pi / size
        delta = 2 * np.pi / size

        d1 = _periodic_derivative(grid, 0, x)
        d2 = _periodic_derivative(grid, 1, x)
        d12 = _periodic_derivative(d2, 0, x)
        for s in range(size):
            for t in range(size):
                s1, t1 = (s + 1) % size, (t + 1) % size
                idx = [(s, t), (s1, t), (s1, t1), (s, t1)]
                rhs = np.concatenate(
                    [
                        [grid[i, j] for i, j in idx],
                        [d1[i, j] * delta for i, j in idx],
                        [d2[i, j] * delta for i, j in idx],
                        [d12[i, j] * delta * delta for i, j in idx],
                    ]
                )
                coeff[k, s, t] = inverse @ rhs
    return coeff, sizes
