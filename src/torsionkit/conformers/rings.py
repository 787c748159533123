"""Start structures with other ring conformations, from RDKit's ETKDG.

A search in torsion space keeps the ring conformations (chair, boat,
envelope, axial or equatorial substituents) of its start structures. For a
molecule with a flexible ring, :func:`ring_starts` embeds a few conformers
with RDKit's ETKDGv3 (S. Wang, J. Witek, G. Landrum and S. Riniker, J. Chem.
Inf. Model. 60, 2044, 2020), same atoms and same stereo as the input, and
:func:`torsionkit.conformers` searches torsion space from each of them too.
Their bond lengths and angles are ETKDG's, as the input's are the input's.
They are not minimised: on the CDK2 benchmark ETKDG starts relaxed by RDKit's
MMFF94 (50 or 200 iterations) gained non-bonded energy from their relaxed
bonds and angles (which the energies leave out), crowded the input's
conformers out of the set and covered RDKit's conformers less. As
unrelaxed, their conformers rank by the same terms as the input's and enter
a set of 30 but seldom one of 10.

A ring is flexible when it is not aromatic, has at least 4 atoms, and has a
single bond between two sp3 ring atoms (so cyclohexane, piperidine,
cyclopentane and tetrahydrofuran are; benzene, cyclopropane and
cyclohexene's planar part alone are not).
"""

from __future__ import annotations

import numpy as np

from torsionkit.errors import InputError

__all__ = ["AUTO_RING_STARTS", "flexible_rings", "ring_starts"]

#: ETKDG starts embedded by ``ring_starts="auto"`` for a molecule with a flexible ring.
AUTO_RING_STARTS = 2

_ANGSTROM_PER_NM = 10.0


def flexible_rings(rdmol) -> list[tuple[int, ...]]:
    """The flexible rings of an RDKit Mol (its SSSR), as tuples of atom indices.

    Parameters
    ----------
    rdmol : rdkit.Chem.Mol

    Returns
    -------
    list of tuple of int
    """
    from rdkit import Chem

    sp3 = Chem.HybridizationType.SP3
    rings = []
    for ring in rdmol.GetRingInfo().AtomRings():
        if len(ring) < 4:
            continue
        atoms = [rdmol.GetAtomWithIdx(i) for i in ring]
        if all(a.GetIsAromatic() for a in atoms):
            continue
        for i, j in zip(ring, ring[1:] + ring[:1], strict=True):
            bond = rdmol.GetBondBetweenAtoms(i, j)
            if (
                bond.GetBondType() == Chem.BondType.SINGLE
                and rdmol.GetAtomWithIdx(i).GetHybridization() == sp3
                and rdmol.GetAtomWithIdx(j).GetHybridization() == sp3
            ):
                rings.append(tuple(ring))
                break
    return rings


def ring_starts(frame, molecule, count, seed, *, auto: bool = False) -> np.ndarray:
    """ETKDGv3 conformers of `molecule`, as start structures (K, N, 3) float64, nm.

    Parameters
    ----------
    frame : mdtraj.Trajectory
        One frame; its coordinates fix the stereo (``AssignStereochemistryFrom3D``).
    molecule : torsionkit.Molecule
        The bond graph of `frame`; its RDKit chemistry when it came from
        :func:`torsionkit.from_rdkit`, else bond orders as
        :func:`torsionkit.to_rdkit` assigns them.
    count : int
        Conformers to embed (at most; ETKDG may embed fewer).
    seed : numpy.random.SeedSequence
        ETKDG's ``randomSeed`` derives from it.
    auto : bool
        The default policy: embed only if RDKit is installed, the molecule
        came from RDKit and it has a flexible ring (:func:`flexible_rings`);
        otherwise return no starts instead of raising.

    Returns
    -------
    ndarray of float64, shape (K, N, 3), K <= count
        Empty (K = 0) when nothing was embedded.

    Raises
    ------
    MissingExtraError
        If RDKit is not installed (not with `auto`).
    ValueError
        If bond orders cannot be assigned (not with `auto`).
    """
    empty = np.zeros((0, frame.n_atoms, 3), dtype=np.float64)
    if count == 0 or len(molecule.rings) == 0:
        return empty
    if auto:
        if getattr(molecule, "chemistry", None) is None:
            return empty
        try:
            import rdkit  # noqa: F401
        except ImportError:
            return empty
    from torsionkit.topology.rdkit import to_rdkit

    try:
        mol = to_rdkit(frame, molecule)  # MissingExtraError without RDKit
    except InputError:
        if auto:
            return empty
        raise
    from rdkit import Chem, rdBase
    from rdkit.Chem import AllChem

    if auto and not flexible_rings(mol):
        return empty
    Chem.AssignStereochemistryFrom3D(mol)
    params = AllChem.ETKDGv3()
    # randomSeed 0 gives identical conformers in recent RDKit; 31 bits, never 0.
    params.randomSeed = int(seed.generate_state(1)[0] & 0x7FFFFFFF) or 1
    params.numThreads = 1
    mol.RemoveAllConformers()
    with rdBase.BlockLogs():  # ETKDG's advice (e.g. "consider calling AddHs") is not the user's
        ids = list(AllChem.EmbedMultipleConfs(mol, int(count), params))
    if not ids:
        return empty
    xyz = np.array([mol.GetConformer(i).GetPositions() for i in ids], dtype=np.float64)
    return np.ascontiguousarray(xyz / _ANGSTROM_PER_NM)
