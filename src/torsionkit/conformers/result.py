"""The result of a conformer search: :class:`ConformerSet`."""

from __future__ import annotations

import os
from dataclasses import dataclass, field

import mdtraj as md
import numpy as np

__all__ = ["ConformerSet", "write_sdf"]


@dataclass
class ConformerSet:
    """Distinct low-energy conformers of one molecule, lowest energy first.

    Attributes
    ----------
    trajectory : mdtraj.Trajectory
        One frame per conformer, nm, in order of ascending energy.
    energies : ndarray of float64, shape (n_conformers,)
        ``forcefield.energy(trajectory)``, kJ/mol, ascending. Relative
        energies: bonds and angles are left out (they do not change under
        torsion moves).
    molecule : torsionkit.Molecule
        The bond graph the search used.
    rmsd : float
        The pruning threshold, nm: no two conformers are within this
        heavy-atom RMSD of each other (after superposition, symmetry-aware).
    info : dict
        ``n_candidates`` (minimised candidates), ``n_starts``,
        ``n_torsions``, ``n_automorphisms``, ``automorphisms_capped`` (the
        symmetric RMSD then used a subset), ``seed``.
    """

    trajectory: md.Trajectory
    energies: np.ndarray
    molecule: object
    rmsd: float
    info: dict = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.trajectory.n_frames)

    def __repr__(self) -> str:
        low = f", lowest {self.energies[0]:.2f} kJ/mol" if len(self) else ""
        return f"<ConformerSet: {len(self)} conformers of {self.trajectory.n_atoms} atoms{low}>"

    @property
    def relative_energies(self) -> np.ndarray:
        """Energies above the lowest, kJ/mol (n_conformers,)."""
        return self.energies - self.energies[0] if len(self) else self.energies.copy()

    def to_rdkit(self):
        """An RDKit Mol with one conformer per frame (Angstrom, as RDKit has them).

        Each conformer carries its energy as the property ``energy`` (kJ/mol).
        Needs the ``rdkit`` extra.

        Raises
        ------
        ImportError
            (MissingExtraError) if RDKit is not installed.
        """
        from torsionkit.conformers._rdkit import conformer_mol

        return conformer_mol(self.trajectory, self.molecule, self.energies)

    def to_sdf(self, path: str | os.PathLike) -> None:
        """Write the conformers to an SDF file, one record per conformer, lowest first.

        Each record carries its energy (kJ/mol) and its rank. Needs the
        ``rdkit`` extra. The file is written whole or not at all.

        Raises
        ------
        ImportError
            (MissingExtraError) if RDKit is not installed.
        OSError
            If the file cannot be written.
        """
        write_sdf(path, [self])


def write_sdf(path: str | os.PathLike, conformer_sets) -> None:
    """Write several ConformerSets (e.g. of the records of one SDF) to one SDF file.

    The records follow the sets in order, each set lowest energy first, each
    record with its ``energy`` (kJ/mol), ``energy_unit`` and ``rank`` within
    its set. The file is written whole or not at all.

    Raises
    ------
    ImportError
        (MissingExtraError) if RDKit is not installed.
    OSError
        If the file cannot be written.
    """
    from torsionkit.conformers._rdkit import write_conformers

    write_conformers(path, list(conformer_sets))
