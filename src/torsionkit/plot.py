"""Optional pictures with matplotlib (the ``plot`` extra): scan profiles and heat maps."""

from __future__ import annotations

import os

import numpy as np

from torsionkit._validation import plural
from torsionkit.errors import InputError, MissingExtraError
from torsionkit.io.atomic import atomic_output, check_output_path

__all__ = ["check_image_path", "plot_scan", "require_matplotlib"]

_INSTALL = "plotting needs matplotlib, which is not installed: pip install 'torsionkit[plot]'"


def require_matplotlib():
    """Import matplotlib, or raise an ImportError that says what to install."""
    try:
        import matplotlib  # noqa: F401
        from matplotlib.figure import Figure
    except ImportError as exc:
        raise MissingExtraError(_INSTALL) from exc
    return Figure


def check_image_path(path: str | os.PathLike) -> None:
    """Check that matplotlib can save a figure to `path`, by its extension.

    Raises
    ------
    ImportError
        If matplotlib is not installed (``pip install torsionkit[plot]``).
    ValueError
        If `path` is a directory, or matplotlib has no writer for its extension
        (the message lists those it has).
    FileNotFoundError
        If the folder of `path` does not exist.
    """
    figure_class = require_matplotlib()
    name = os.fspath(path)
    if os.path.isdir(name):
        raise InputError(f"{name} is a directory: give a file name such as scan.png")
    check_output_path(name, "plot")
    extension = os.path.splitext(name)[1].lstrip(".").lower()
    known = figure_class().canvas.get_supported_filetypes()
    if extension not in known:
        raise InputError(
            f"cannot save a plot to {name}: matplotlib has no writer for "
            f"{extension or 'a name without extension'!r} (it writes {', '.join(sorted(known))})"
        )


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
    """Top of the colour/energy scale: clashing points must not flatten the rest.

    Measured from the lowest point: the largest energy, or the 90th percentile
    if that is far below the largest, and at most ten times the median (rigid
    scans of ligands clash at a quarter of their points, at 1e5-1e9 kJ/mol).
    """
    finite = values[np.isfinite(values)]
    if finite.size == 0:
        return 1.0
    bottom = float(np.min(finite))
    above = finite - bottom
    top = float(np.max(above))
    typical = float(np.percentile(above, 90))
    if top > 3.0 * typical + 1e-12:
        top = typical
    median = float(np.median(above))
    if median > 0.0 and top > 10.0 * median:
        top = 10.0 * median
    return bottom + top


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
        Top of the energy scale (kJ/mol, on the scale of `relative`). By default
        the largest energy, or less when clashing points lie far above the rest
        (the 90th percentile, at most ten times the median, counted from the
        lowest point); the heat map's colour bar then says "extend max" and a
        profile says how many points are off scale.

    Returns
    -------
    matplotlib.figure.Figure

    Raises
    ------
    ImportError
        If matplotlib is not installed (``pip install torsionkit[plot]``).
    ValueError
        If the scan has more than two torsions, or `path` is a directory or has
        an extension matplotlib cannot write (checked before drawing).
    OSError
        If `path` cannot be written.
    """
    n_dims = len(result.axes)
    if n_dims > 2:
        raise InputError(
            f"plot draws 1-D profiles and 2-D heat maps; this scan has {n_dims} torsions "
            f"(use energy_grid() and slice it)"
        )
    figure_class = require_matplotlib()
    if path is not None:
        check_image_path(path)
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
    n_clipped = int(np.sum(values > top))
    # Explicit grids may list angles in any order: draw them increasing.
    coords = [_unwrapped(a) for a in result.axes]
    orders = [np.argsort(c, kind="stable") for c in coords]
    title = f"{kind} scan"
    if n_dims == 1:
        x = coords[0][orders[0]]
        ax.plot(x, values[orders[0]], marker="o", markersize=3)
        ax.set_xlabel(f"{result.labels[0]} (deg)")
        ax.set_ylabel(what)
        if n_clipped:
            bottom = float(np.nanmin(values))
            ax.set_ylim(bottom - 0.05 * (top - bottom), top + 0.05 * (top - bottom))
            ax.text(
                0.99, 0.98, f"{plural(n_clipped, 'point')} above {top:.4g} kJ/mol off scale",
                transform=ax.transAxes, ha="right", va="top", fontsize=8,
            )  # fmt: skip
        ax.xaxis.set_major_formatter(FuncFormatter(_wrap_label))
    else:
        x = coords[0][orders[0]]
        y = coords[1][orders[1]]
        grid = values.reshape(result.shape)[np.ix_(orders[0], orders[1])]
        mesh = ax.pcolormesh(_edges(x), _edges(y), grid.T, shading="flat", cmap="viridis", vmax=top)
        figure.colorbar(mesh, ax=ax, label=what, extend="max" if n_clipped else "neither")
        ax.set_xlabel(f"{result.labels[0]} (deg)")
        ax.set_ylabel(f"{result.labels[1]} (deg)")
        ax.xaxis.set_major_formatter(FuncFormatter(_wrap_label))
        ax.yaxis.set_major_formatter(FuncFormatter(_wrap_label))
        low = np.unravel_index(result.minimum, result.shape)
        ax.plot(coords[0][low[0]], coords[1][low[1]], marker="x", color="red", markersize=8)
        title += " (x: lowest point)"
    ax.set_title(title)
    if path is not None:
        with atomic_output(path) as tmp:
            figure.savefig(tmp)
    return figure
