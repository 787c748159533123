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
        ``n_candidates`` (minimised candidates), ``n_refined`` (those
        refined after the coarse minimisation), ``n_starts`` (all start
        structures), ``n_ring_starts`` (of which ETKDG ring starts),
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

        Through :func:`torsionkit.to_rdkit`: a molecule read from RDKit comes
        back with its bond orders, charges and properties; any other gets
        RDKit's bond-order assignment. Conformer ``i`` is frame ``i`` and
        carries its energy (kJ/mol) as the double property ``energy``.

        Raises
        ------
        ImportError
            (MissingExtraError) if RDKit is not installed.
        ValueError
            If the molecule is not from RDKit and RDKit cannot assign its
            bond orders.
        """
        from torsionkit.topology.rdkit import to_rdkit

        rdmol = to_rdkit(self.trajectory, self.molecule)
        for conf, energy in zip(rdmol.GetConformers(), self.energies.tolist(), strict=True):
            conf.SetDoubleProp("energy", float(energy))
        return rdmol

    def to_sdf(self, path: str | os.PathLike) -> int:
        """Write the conformers to an SDF file, one record per conformer, lowest first.

        Each record carries its energy (kJ/mol, property
        ``torsionkit_energy_kj_mol``) and its ``rank`` (0 = lowest), written
        by :func:`torsionkit.io.molfiles.write_sdf`: whole or not at all.
        Returns the number of records.

        Raises
        ------
        ImportError
            (MissingExtraError) if RDKit is not installed.
        ValueError
            As :meth:`to_rdkit`, or if `path` does not end in ``.sdf``.
        OSError
            If the file cannot be written.
        """
        return write_sdf(path, [self])


def write_sdf(path: str | os.PathLike, conformer_sets) -> int:
    """Write several ConformerSets (e.g. of the records of one SDF) to one SDF file.

    The records follow the sets in order, each set lowest energy first, each
    record with its energy (kJ/mol, ``torsionkit_energy_kj_mol``) and its
    ``rank`` within its set, through :func:`torsionkit.io.molfiles.write_sdf`
    (whole or not at all). Returns the number of records.

    Raises
    ------
    ImportError
        (MissingExtraError) if RDKit is not installed.
    ValueError
        As :meth:`ConformerSet.to_sdf`.
    OSError
        If the file cannot be written.
    """
    from torsionkit.io import molfiles

    sets = list(conformer_sets)
    mols = [s.to_rdkit() for s in sets]
    energies = np.concatenate([s.energies for s in sets]) if sets else np.zeros(0)
    ranks = [rank for s in sets for rank in range(len(s))]
    return molfiles.write_sdf(path, mols, energies, properties={"rank": ranks})
