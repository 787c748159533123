"""Dihedral scans over grids of torsion angles, rigid or relaxed."""

from torsionkit.scan.api import MAX_GRID_POINTS, MAX_GROUPED_ATOMS, WAVEFRONT_TOLERANCE, scan
from torsionkit.scan.grid import scan_grid
from torsionkit.scan.result import ScanResult

__all__ = [
    "MAX_GRID_POINTS",
    "MAX_GROUPED_ATOMS",
    "WAVEFRONT_TOLERANCE",
    "ScanResult",
    "scan",
    "scan_grid",
]
