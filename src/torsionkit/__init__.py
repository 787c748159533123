"""torsionkit: fast torsion moves on numba kernels.

Angles are in degrees, lengths in nanometres, energies in kJ/mol and
temperatures in kelvin throughout the public API.
"""

from torsionkit.dihedral_table import DihedralTable, dihedral_table, plot_dihedrals
from torsionkit.forcefield import ForceField
from torsionkit.geometry import (
    compute_dihedrals,
    rotate_about_axis,
    rotate_point,
    rotation_matrix,
)
from torsionkit.prep import PrepSummary, prep

__version__ = "0.1.0"

__all__ = [
    "DihedralTable",
    "PrepSummary",
    "ForceField",
    "__version__",
    "compute_dihedrals",
    "dihedral_table",
    "plot_dihedrals",
    "prep",
    "rotate_about_axis",
    "rotate_point",
    "rotation_matrix",
]
