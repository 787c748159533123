"""Bond graphs, rings, rotatable torsions and their moving sides."""

from torsionkit.topology.molecule import NAMED_TORSIONS, Molecule, TorsionSet, UnbondedAtomWarning

__all__ = ["NAMED_TORSIONS", "Molecule", "TorsionSet", "UnbondedAtomWarning"]
