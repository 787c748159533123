"""torsionkit: fast torsion moves on numba kernels.

Angles are in degrees, lengths in nanometres, energies in kJ/mol and
temperatures in kelvin throughout the public API.
"""

from torsionkit.geometry import (
    compute_dihedrals,
    rotate_about_axis,
    rotate_point,
    rotation_matrix,
)

__version__ = "0.1.0"

__all__ = [
    "__version__",
    "compute_dihedrals",
    "rotate_about_axis",
    "rotate_point",
    "rotation_matrix",
]
