"""Optional pictures with matplotlib (the ``plot`` extra): scan profiles and heat maps."""

from __future__ import annotations

import os

import numpy as np

from torsionkit._io import atomic_output

__all__ = ["plot_scan", "require_matplotlib"]

_INSTALL = "plotting needs matplotlib, which is not installed: pip install torsionkit[plot]"


def require_matplotlib():
    """Import matplotlib, or raise an ImportError that says what to install."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise ImportError(_INSTALL) from exc
    return Figure


def _unwrapped(axis: np.ndarray) -> np.ndarray:
    """Axis angles made increasing across 180 so a window through 180 plots in one piece."""
    return np.rad2deg(np.unwrap(np.deg2rad(np.asarray(axis, dtype=np.float64))))


def _edges(centers: np.ndarray) -> np.ndarray:
    if centers.size == 1:
        return np.array([centers[0] - 0.5, centers[0] + 0.5])
    mid = 0.5 * (centers[1:] + centers[:-1])
    return np.concatenate([[2 * centers[0] - mid[0]], mid, [2 * centers[-1] - mid[-1]]])


def _wrap_label(value, _position=None) -> str:
    wrapped = (value + 180.0) % 360.0 - 180.0
    return f"{180.0 if wrapped == -180.0 else wrapped:g}"


def _default_top(values: np.ndarray) -> float:
    """Top of the colour/energy scale: a few clashing points must not flatten the rest."""
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 1.0
    top = float(np.max(finite))
    typical = float(np.percentile(finite, 90))
    return typical if top > 3.0 * abs(typical) + 1e-12 else top


def plot_scan(
    result,
    path: str | os.PathLike | None = None,
    *,
    relative: bool = True,
    ax=None,
    vmax: float | None = None,
):
    """Energy profile of a 1-D scan, or heat map of a 2-D scan.

    Parameters
    ----------
    result : ScanResult
        What :func:`torsionkit.scan` returned.
    path : str or path-like, optional
        Save the figure there (format by extension), through a temporary file.
    relative : bool
        Energies relative to the lowest point (default) or absolute, kJ/mol.
    ax : matplotlib.axes.Axes, optional
        Axes to draw into; by default a new figure (no pyplot state is touched).
    vmax : float, optional
        Top of the energy scale (kJ/mol). By default the largest energy, or the
        90th percentile when a few clashing points lie far above the rest (the
        heat map's colour bar then says "extend max").

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ImportError
        If matplotlib is not installed (``pip install torsionkit[plot]``).
    ValueError
        If the scan has more than two torsions.
    OSError
        If `path` cannot be written.
    """
    n_dims = len(result.axes)
    if n_dims > 2:
        raise ValueError(
            f"plot draws 1-D profiles and 2-D heat maps; this scan has {n_dims} torsions "
            f"(use energy_grid() and slice it)"
        )
    figure_class = require_matplotlib()
    from matplotlib.ticker import FuncFormatter

    if ax is None:
        figure = figure_class(figsize=(6.0, 4.5) if n_dims == 1 else (6.0, 5.0))
        ax = figure.add_subplot()
    else:
        figure = ax.figure
    values = result.relative_energies if relative else result.energies
    what = "relative energy (kJ/mol)" if relative else "energy (kJ/mol)"
    kind = "relaxed" if result.relaxed else "rigid"
    top = _default_top(values) if vmax is None else float(vmax)
    clipped = bool(np.nanmax(values) > top)
    if n_dims == 1:
        x = _unwrapped(result.axes[0])
        ax.plot(x, values, marker="o", markersize=3)
        ax.set_xlabel(f"{result.labels[0]} (deg)")
        ax.set_ylabel(what)
        if clipped:
            bottom = float(np.nanmin(values))
            ax.set_ylim(bottom - 0.05 * (top - bottom), top + 0.05 * (top - bottom))
        ax.xaxis.set_major_formatter(FuncFormatter(_wrap_label))
    else:
        x = _unwrapped(result.axes[0])
        y = _unwrapped(result.axes[1])
        grid = values.reshape(result.shape)
        mesh = ax.pcolormesh(_edges(x), _edges(y), grid.T, shading="flat", cmap="viridis", vmax=top)
        figure.colorbar(mesh, ax=ax, label=what, extend="max" if clipped else "neither")
        ax.set_xlabel(f"{result.labels[0]} (deg)")
        ax.set_ylabel(f"{result.labels[1]} (deg)")
        ax.xaxis.set_major_formatter(FuncFormatter(_wrap_label))
        ax.yaxis.set_major_formatter(FuncFormatter(_wrap_label))
        low = result.minimum
        ax.plot(
            *(_unwrapped(result.axes[d])[np.unravel_index(low, result.shape)[d]] for d in (0, 1)),
            marker="x",
            color="red",
            markersize=8,
        )
    ax.set_title(f"{kind} scan")
    if path is not None:
        with atomic_output(path) as tmp:
            figure.savefig(tmp)
    return figure
