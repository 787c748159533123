"""Conformer ensembles: search in torsion space, minimise, prune by symmetry-aware RMSD.

See :func:`conformers`. Lengths are nm (an RMSD of 0.05 nm is 0.5 Angstrom),
energies kJ/mol.
"""

from torsionkit.conformers.result import ConformerSet
from torsionkit.conformers.search import check_molecule_size, conformers

__all__ = ["ConformerSet", "check_molecule_size", "conformers"]
