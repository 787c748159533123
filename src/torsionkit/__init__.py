"""torsionkit: fast torsion moves on numba kernels.

Angles are in degrees, lengths in nanometres, energies in kJ/mol and
temperatures in kelvin throughout the public API.
"""

from torsionkit.conformers import ConformerSet, conformers
from torsionkit.dihedrals import DihedralTable, dihedral_table, plot_dihedrals
from torsionkit.forcefield import ForceField
from torsionkit.geometry import (
    compute_dihedrals,
    rotate_about_axis,
    rotate_point,
    rotation_matrix,
)
from torsionkit.plot import plot_scan
from torsionkit.prep import PrepSummary, prep
from torsionkit.sampling import (
    BackboneShear,
    MonteCarlo,
    ReplicaExchange,
    SamplingResult,
    SingleTorsion,
)
from torsionkit.scan import ScanResult, scan
from torsionkit.scan.grid import scan_grid
from torsionkit.topology import Molecule, TorsionSet
from torsionkit.topology.rdkit import from_rdkit, to_rdkit
from torsionkit.torsions import (
    PreparedTorsion,
    molecule_of,
    prepare_torsion,
    rotate_dihedral,
    rotate_dihedrals,
    set_dihedral,
    set_dihedrals,
)

__version__ = "0.1.0"

__all__ = [
    "BackboneShear",
    "ConformerSet",
    "DihedralTable",
    "ForceField",
    "Molecule",
    "MonteCarlo",
    "PrepSummary",
    "PreparedTorsion",
    "ReplicaExchange",
    "SamplingResult",
    "ScanResult",
    "SingleTorsion",
    "TorsionSet",
    "__version__",
    "compute_dihedrals",
    "conformers",
    "dihedral_table",
    "from_rdkit",
    "molecule_of",
    "plot_dihedrals",
    "plot_scan",
    "prep",
    "prepare_torsion",
    "rotate_about_axis",
    "rotate_dihedral",
    "rotate_dihedrals",
    "rotate_point",
    "rotation_matrix",
    "scan",
    "scan_grid",
    "set_dihedral",
    "set_dihedrals",
    "to_rdkit",
]
