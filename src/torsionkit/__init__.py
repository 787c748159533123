"""torsionkit: fast torsion moves on numba kernels.

Angles are in degrees, lengths in nanometres, energies in kJ/mol and
temperatures in kelvin throughout the public API.

The public names are imported on first use (PEP 562), so ``import
torsionkit`` and ``torsionkit --help`` do not load numba, mdtraj and the
kernels until a name that needs them is used.
"""

from __future__ import annotations

from torsionkit import _startup

# Before any other import: a Ctrl-C or SIGTERM while the command starts is one line.
if _startup.started_as_the_command():
    _startup.exit_when_interrupted()

import importlib
import sys
import types
from typing import TYPE_CHECKING

__version__ = "0.1.0"

#: Public name -> module that defines it.
_EXPORTS = {
    "BackboneShear": "torsionkit.sampling",
    "ConformerSet": "torsionkit.conformers",
    "DihedralTable": "torsionkit.dihedrals",
    "ForceField": "torsionkit.forcefield",
    "Molecule": "torsionkit.topology",
    "MonteCarlo": "torsionkit.sampling",
    "PrepSummary": "torsionkit.prep",
    "PreparedTorsion": "torsionkit.torsions",
    "ReplicaExchange": "torsionkit.sampling",
    "SamplingResult": "torsionkit.sampling",
    "ScanResult": "torsionkit.scan.result",
    "SingleTorsion": "torsionkit.sampling",
    "TorsionSet": "torsionkit.topology",
    "compute_dihedrals": "torsionkit.geometry",
    "conformers": "torsionkit.conformers",
    "dihedral_table": "torsionkit.dihedrals",
    "from_rdkit": "torsionkit.topology.rdkit",
    "molecule_of": "torsionkit.torsions",
    "plot_dihedrals": "torsionkit.dihedrals",
    "plot_scan": "torsionkit.plot",
    "prep": "torsionkit.prep",
    "prepare_torsion": "torsionkit.torsions",
    "rotate_about_axis": "torsionkit.geometry",
    "rotate_dihedral": "torsionkit.torsions",
    "rotate_dihedrals": "torsionkit.torsions",
    "rotate_point": "torsionkit.geometry",
    "rotation_matrix": "torsionkit.geometry",
    "scan": "torsionkit.scan.api",
    "scan_grid": "torsionkit.scan.grid",
    "set_dihedral": "torsionkit.torsions",
    "set_dihedrals": "torsionkit.torsions",
    "to_rdkit": "torsionkit.topology.rdkit",
}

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

if TYPE_CHECKING:  # what static tools see; at run time the names come from __getattr__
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


def __getattr__(name: str):
    """A public name, imported on first use; or a subpackage (``tk.sampling``), as before."""
    if name in _EXPORTS:
        value = getattr(importlib.import_module(_EXPORTS[name]), name)
        globals()[name] = value  # later lookups find it without this hook
        return value
    if not name.startswith("_"):
        try:
            return importlib.import_module(f"{__name__}.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"{__name__}.{name}":
                raise
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """The package module: a public function keeps its name over a submodule of that name.

    ``tk.scan``, ``tk.prep`` and ``tk.conformers`` are functions, and
    ``torsionkit/scan/``, ``prep.py`` and ``conformers/`` are modules; the
    import system sets the package's attribute to a submodule when it first
    loads one (``import torsionkit.scan.grid``). That binding is dropped
    here, so the public function stays whatever was imported first; the
    submodule remains in ``sys.modules`` and ``from torsionkit.scan import
    grid`` works as usual.
    """

    def __setattr__(self, name: str, value) -> None:
        if name in _EXPORTS and value is sys.modules.get(f"{self.__name__}.{name}"):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
