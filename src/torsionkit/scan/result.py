"""The result of a dihedral scan: conformers, angles and energies, and their outputs."""

from __future__ import annotations

import csv
import json
import os
from dataclasses import dataclass, field

import mdtraj as md
import numpy as np

from torsionkit.errors import InputError
from torsionkit.io.atomic import Transaction, atomic_output
from torsionkit.io.formats import check_output_format
from torsionkit.io.writer import write_trajectory

__all__ = ["ScanResult", "check_trajectory_path"]


def check_trajectory_path(path: str | os.PathLike, trajectory: md.Trajectory) -> None:
    """Check that `trajectory` can be written to `path`, by its extension.

    The rules of :func:`torsionkit.io.check_output_format`, the one check
    every trajectory writer applies.

    Parameters
    ----------
    path : str or path-like
        Where :meth:`ScanResult.save` would write (``scan.dcd``, ``scan.pdb.gz``, ...).
    trajectory : mdtraj.Trajectory
        The frames to write (their count and box matter for some formats); not written.

    Raises
    ------
    ValueError
        If mdtraj has no writer for the extension of `path` (the message lists
        the extensions it has), the format cannot hold these frames, or `path`
        is a directory.
    """
    name = _file_name(path, "scan.dcd")
    check_output_format(
        name, n_frames=trajectory.n_frames, has_box=trajectory.unitcell_vectors is not None
    )


def _file_name(path, example: str) -> str:
    """`path` as a string; a directory there is an error (a file would replace it)."""
    name = os.fspath(path)
    if os.path.isdir(name):
        raise InputError(f"{name} is a directory: give a file name such as {example}")
    return name


@dataclass(frozen=True, eq=False)
class ScanResult:
    """Conformers and energies of a dihedral scan, one per grid point.

    Attributes
    ----------
    trajectory : mdtraj.Trajectory
        One frame per grid point, in grid order (C order over `axes`: the last
        torsion varies fastest).
    angles : numpy.ndarray, shape (n_points, n_torsions), float64
        The grid angle of each scanned torsion at each point, degrees in
        (-180, 180].
    energies : numpy.ndarray, shape (n_points,), float64
        Absolute energies, kJ/mol, of the conformations of `trajectory` as
        computed (float64); ``forcefield.energy(result.trajectory)``, from
        the stored float32 coordinates, agrees to float32 precision.
    axes : tuple of numpy.ndarray
        The angles of each torsion's axis, degrees.
    quartets : numpy.ndarray, shape (n_torsions, 4), int64
        The scanned torsions.
    labels : list of str
        A name for each scanned torsion (``"phi:ALA2"``, ``"5-4-6-8"``, ...).
    relaxed : bool
        True for a relaxed scan (all other rotatable torsions optimised).
    """

    trajectory: md.Trajectory
    angles: np.ndarray
    energies: np.ndarray
    axes: tuple
    quartets: np.ndarray
    labels: list
    relaxed: bool = False
    info: dict = field(default_factory=dict)

    @property
    def n_points(self) -> int:
        """Number of grid points."""
        return int(self.energies.shape[0])

    @property
    def shape(self) -> tuple[int, ...]:
        """The grid shape, one length per scanned torsion."""
        return tuple(len(a) for a in self.axes)

    @property
    def relative_energies(self) -> np.ndarray:
        """Energies relative to the lowest grid point, kJ/mol, shape (n_points,)."""
        return self.energies - np.min(self.energies)

    @property
    def minimum(self) -> int:
        """Index of the lowest grid point."""
        return int(np.argmin(self.energies))

    def energy_grid(self, relative: bool = False) -> np.ndarray:
        """Energies (kJ/mol) reshaped to the grid, shape ``self.shape``."""
        values = self.relative_energies if relative else self.energies
        return values.reshape(self.shape)

    def __len__(self) -> int:
        return self.n_points

    def __repr__(self) -> str:
        kind = "relaxed" if self.relaxed else "rigid"
        grid = " x ".join(str(n) for n in self.shape)
        low = ", ".join(f"{a:g}" for a in self.angles[self.minimum])
        return (
            f"<ScanResult {kind} {grid} over {', '.join(self.labels)}; "
            f"lowest {self.energies[self.minimum]:.3f} kJ/mol at ({low})>"
        )

    def _columns(self) -> list[str]:
        return [f"{label} (deg)" for label in self.labels]

    def to_csv(self, path: str | os.PathLike) -> None:
        """Write one row per grid point: the angles, the energy and the relative energy.

        Columns: ``<label> (deg)`` for each torsion, ``energy (kJ/mol)``,
        ``relative energy (kJ/mol)``. Written atomically (temporary file renamed).

        Raises
        ------
        OSError
            If the file cannot be written (its directory missing, ...).
        ValueError
            If `path` is a directory.
        """
        _file_name(path, "scan.csv")
        with atomic_output(path, "csv") as tmp:
            self._write_csv(tmp)

    def _write_csv(self, tmp) -> None:
        with open(tmp, "w", newline="") as handle:
            writer = csv.writer(handle)
            writer.writerow([*self._columns(), "energy (kJ/mol)", "relative energy (kJ/mol)"])
            for angles, energy, rel in zip(
                self.angles, self.energies, self.relative_energies, strict=True
            ):
                # Angles in full (explicit grids may have any decimals); energies to 10 digits.
                writer.writerow(
                    [*(repr(float(a)) for a in angles), f"{energy:.10g}", f"{rel:.10g}"]
                )

    def to_dict(self) -> dict:
        """Plain Python data (lists, floats), as :meth:`to_json` writes it."""
        return {
            "relaxed": bool(self.relaxed),
            "units": {"angle": "degree", "energy": "kJ/mol"},
            "torsions": [
                {"label": label, "atoms": [int(a) for a in quartet], "grid": axis.tolist()}
                for label, quartet, axis in zip(self.labels, self.quartets, self.axes, strict=True)
            ],
            "shape": list(self.shape),
            "points": [
                {"angles": a.tolist(), "energy": float(e), "relative_energy": float(r)}
                for a, e, r in zip(self.angles, self.energies, self.relative_energies, strict=True)
            ],
            "minimum": self.minimum,
            "info": self.info,
        }

    def to_json(self, path: str | os.PathLike) -> None:
        """Write :meth:`to_dict` as JSON, atomically.

        Raises
        ------
        OSError
            If the file cannot be written.
        ValueError
            If `path` is a directory.
        """
        _file_name(path, "scan.json")
        with atomic_output(path, "json") as tmp:
            self._write_json(tmp)

    def _write_json(self, tmp) -> None:
        with open(tmp, "w") as handle:
            json.dump(self.to_dict(), handle, indent=1)
            handle.write("\n")

    def save(self, path: str | os.PathLike) -> None:
        """Write the conformers in any format mdtraj writes (by extension), atomically.

        Raises
        ------
        OSError
            If the file cannot be written.
        ValueError
            If mdtraj does not know the extension (checked before anything is
            written), or `path` is a directory.
        """
        check_trajectory_path(path, self.trajectory)
        with atomic_output(path) as tmp:
            write_trajectory(self.trajectory, tmp, path)

    def write(self, output=None, csv=None, json=None, plot=None) -> None:
        """Write several outputs at once, all or nothing.

        Each is checked first; all are written to temporaries that are renamed
        into place only when every one is written, so a failure (a full disk, a
        read-only folder) leaves none of them.

        Parameters
        ----------
        output, csv, json, plot : path-like, optional
            As :meth:`save`, :meth:`to_csv`, :meth:`to_json`, :meth:`plot`.

        Raises
        ------
        ValueError, OSError, ImportError
            As the single writers; nothing is written then.
        """
        figure = None
        if output is not None:
            check_trajectory_path(output, self.trajectory)
        for value, example in ((csv, "scan.csv"), (json, "scan.json")):
            if value is not None:
                _file_name(value, example)
        if plot is not None:
            from torsionkit.plot import check_image_path

            check_image_path(plot)
        with Transaction() as transaction:
            temps = {
                key: transaction.add(value, key)
                for key, value in (("output", output), ("csv", csv), ("json", json), ("plot", plot))
                if value is not None
            }
            if plot is not None:
                figure = self.plot(None)
            if output is not None:
                write_trajectory(self.trajectory, temps["output"], output)
            if csv is not None:
                self._write_csv(temps["csv"])
            if json is not None:
                self._write_json(temps["json"])
            if figure is not None:
                fmt = os.path.splitext(os.fspath(plot))[1].lstrip(".").lower() or "png"
                figure.savefig(temps["plot"], format=fmt)

    def plot(
        self, path: str | os.PathLike | None = None, *, relative: bool = True, ax=None, vmax=None
    ):
        """Draw the energy profile (1-D scan) or heat map (2-D scan).

        Parameters
        ----------
        path : str or path-like, optional
            Save the figure there (format by extension), atomically.
        relative : bool
            Plot energies relative to the minimum (default) or absolute.
        ax : matplotlib.axes.Axes, optional
            Draw into these axes instead of a new figure.
        vmax : float, optional
            Top of the energy scale, kJ/mol (see :func:`torsionkit.plot.plot_scan`).

        Returns
        -------
        matplotlib.figure.Figure

        Raises
        ------
        ImportError
            If matplotlib is missing: ``pip install torsionkit[plot]``.
        ValueError
            For a scan over more than two torsions.
        """
        from torsionkit.plot import plot_scan

        return plot_scan(self, path, relative=relative, ax=ax, vmax=vmax)
