"""RDKit molecules in and out: ``from_rdkit`` and ``to_rdkit``.

:func:`from_rdkit` turns an RDKit Mol into an mdtraj Trajectory (one frame
per conformer, nm) and a :class:`~torsionkit.topology.molecule.Molecule`
whose bond graph is RDKit's, bond orders included, so no bond is inferred
from distances and no bond order is guessed. The chemistry that mdtraj's
topology has no place for (formal charges, aromaticity, stereo, the
molecule's title and properties) is kept on the Molecule as
:class:`RDKitChemistry`, and :func:`to_rdkit` rebuilds the same RDKit
molecule from it, with one conformer per frame. Atom order is RDKit's
throughout: atom ``i`` of the trajectory is atom ``i`` of the Mol.

RDKit is an optional dependency (extra ``rdkit``).
"""

from __future__ import annotations

from dataclasses import dataclass

import mdtraj as md
import numpy as np

from torsionkit._validation import describe
from torsionkit.errors import InputError, InputTypeError
from torsionkit.io.molfiles import require_rdkit
from torsionkit.io.stream import describe_atom
from torsionkit.topology import covalent as _covalent
from torsionkit.topology.molecule import Molecule

__all__ = ["RDKitChemistry", "from_rdkit", "to_rdkit"]

#: Residue name of a molecule whose atoms carry no PDB residue information.
DEFAULT_RESIDUE = "LIG"

_ANGSTROM_PER_NM = 10.0


@dataclass(frozen=True, eq=False)
class RDKitChemistry:
    """What RDKit knows of a molecule beyond mdtraj's topology.

    Set as ``Molecule.chemistry`` by :func:`from_rdkit`.

    Attributes
    ----------
    bond_orders : ndarray of float64, shape (n_bonds,)
        RDKit's order of each row of ``Molecule.bonds``: 1, 2, 3, 1.5
        (aromatic), 0 for other bond types (dative, zero-order).
    formal_charges : ndarray of int64, shape (n_atoms,)
    aromatic : ndarray of bool, shape (n_atoms,)
        RDKit's aromaticity flag of each atom.
    title : str
        The molecule's ``_Name`` ("" if none).
    template : bytes
        The source Mol without conformers, in RDKit's binary form (with its
        properties), from which :func:`to_rdkit` rebuilds it; bytes, so a
        Molecule pickles and unpickles without RDKit.
    """

    bond_orders: np.ndarray
    formal_charges: np.ndarray
    aromatic: np.ndarray
    title: str
    template: bytes


def _element(atom, md_element):
    try:
        return md_element.get_by_symbol(atom.GetSymbol())
    except KeyError:
        raise InputError(
            f"atom {atom.GetIdx()} ({atom.GetSymbol()}) has no chemical element mdtraj knows"
        ) from None


def _names_and_residues(mol):
    """(atom names, residue key per atom, residue names), from PDB info or generated."""
    infos = [atom.GetPDBResidueInfo() for atom in mol.GetAtoms()]
    if infos and all(info is not None for info in infos):
        keys = [
            (i.GetChainId(), i.GetResidueNumber(), i.GetInsertionCode(), i.GetResidueName())
            for i in infos
        ]
        names = [i.GetName().strip() for i in infos]
        labels = set(zip(keys, names, strict=True))
        if all(names) and len(labels) == len(names):  # unique within each residue
            return names, keys
    counts: dict[str, int] = {}
    names = []
    for atom in mol.GetAtoms():
        symbol = atom.GetSymbol().upper()
        counts[symbol] = counts.get(symbol, 0) + 1
        names.append(f"{symbol}{counts[symbol]}")
    return names, [("A", 1, "", DEFAULT_RESIDUE)] * len(names)


def _topology(Chem, mol):
    from mdtraj.core import element as md_element
    from mdtraj.core.topology import Aromatic, Double, Single, Triple

    kinds = {
        Chem.BondType.SINGLE: (Single, 1, 1.0),
        Chem.BondType.DOUBLE: (Double, 2, 2.0),
        Chem.BondType.TRIPLE: (Triple, 3, 3.0),
        # No integer order: Molecule reads type "aromatic" as a multiple bond.
        Chem.BondType.AROMATIC: (Aromatic, None, 1.5),
    }
    names, keys = _names_and_residues(mol)
    top = md.Topology()
    chains: dict[str, object] = {}
    residues: dict[tuple, object] = {}
    for atom, name, key in zip(mol.GetAtoms(), names, keys, strict=True):
        chain = chains.get(key[0])
        if chain is None:
            chain = chains[key[0]] = top.add_chain()
        residue = residues.get(key)
        if residue is None:
            residue = residues[key] = top.add_residue(
                key[3].strip() or DEFAULT_RESIDUE, chain, resSeq=key[1]
            )
        top.add_atom(name, _element(atom, md_element), residue)
    orders = {}
    for bond in mol.GetBonds():
        a, b = bond.GetBeginAtomIdx(), bond.GetEndAtomIdx()
        kind, order, value = kinds.get(bond.GetBondType(), (None, None, 0.0))
        top.add_bond(top.atom(a), top.atom(b), type=kind, order=order)
        orders[(min(a, b), max(a, b))] = value
    return top, orders


def from_rdkit(rdmol) -> tuple[md.Trajectory, Molecule]:
    """A Trajectory (one frame per conformer) and a Molecule with RDKit's bonds.

    Parameters
    ----------
    rdmol : rdkit.Chem.Mol
        With at least one conformer (3D coordinates in Angstrom). Keep the
        hydrogens explicit (``Chem.AddHs(mol, addCoords=True)``) for sampling:
        implicit hydrogens have no coordinates and are not part of the result.

    Returns
    -------
    trajectory : mdtraj.Trajectory
        Coordinates in nm (float32), frame ``f`` = the ``f``-th conformer.
        Topology: one residue (RDKit's PDB residue information if every
        atom has it, else ``LIG`` in chain A), atom names unique per molecule
        (element and running number per element: C1, C2, N1, CL1, H1, ...).
    molecule : Molecule
        Bonds exactly RDKit's (none inferred), multiple and aromatic bonds
        known as such, and ``molecule.chemistry`` an :class:`RDKitChemistry`
        (bond orders, formal charges, aromaticity, title) for :func:`to_rdkit`.

    Raises
    ------
    TypeError
        If `rdmol` is not an RDKit Mol.
    ValueError
        If it has no atoms, no conformer or a 2D one (embed 3D coordinates
        first: ``AllChem.EmbedMolecule(mol)``), two atoms of a conformer are at
        one position or a bond is far longer than a covalent bond (hydrogens
        added without coordinates), or an atom has no chemical element.
    MissingExtraError
        If RDKit is not installed.
    """
    Chem = require_rdkit("torsionkit.from_rdkit")
    if not isinstance(rdmol, Chem.Mol):
        raise InputTypeError(f"rdmol must be an RDKit Mol, got {describe(rdmol)}")
    if rdmol.GetNumAtoms() == 0:
        raise InputError("rdmol has no atoms")
    if rdmol.GetNumConformers() == 0:
        raise InputError(
            "rdmol has no conformer, so no coordinates: embed one first, e.g. "
            "mol = Chem.AddHs(mol); AllChem.EmbedMolecule(mol, randomSeed=0)"
        )
    top, orders = _topology(Chem, rdmol)
    xyz = np.stack([conf.GetPositions() for conf in rdmol.GetConformers()])
    for conf, frame in zip(rdmol.GetConformers(), xyz, strict=True):
        _check_geometry(top, conf.GetId(), frame / _ANGSTROM_PER_NM)
    flat = [c.GetId() for c in rdmol.GetConformers() if not c.Is3D() or _drawn(rdmol, c)]
    if flat:
        raise InputError(
            f"conformer {flat[0]} is 2D (a drawing, no z coordinates): torsion moves "
            "need 3D coordinates; embed them first, e.g. AllChem.EmbedMolecule(mol, randomSeed=0)"
        )
    traj = md.Trajectory((xyz / _ANGSTROM_PER_NM).astype(np.float32), top)
    molecule = Molecule.from_topology(top, traj.xyz[0], infer_bonds="none")
    template = Chem.Mol(rdmol)
    template.RemoveAllConformers()
    molecule.chemistry = RDKitChemistry(
        bond_orders=np.array(
            [orders[(int(a), int(b))] for a, b in molecule.bonds.tolist()], dtype=np.float64
        ),
        formal_charges=np.array(
            [atom.GetFormalCharge() for atom in rdmol.GetAtoms()], dtype=np.int64
        ),
        aromatic=np.array([atom.GetIsAromatic() for atom in rdmol.GetAtoms()], dtype=bool),
        title=rdmol.GetProp("_Name") if rdmol.HasProp("_Name") else "",
        template=template.ToBinary(Chem.PropertyPickleOptions.AllProps),
    )
    return traj, molecule


_ADD_COORDS = "were hydrogens added without coordinates? (RDKit: Chem.AddHs(mol, addCoords=True))"


def _check_geometry(topology, conformer: int, frame) -> None:
    """Raise if two atoms of a conformer (nm) are at one position or a bond is far too long.

    Both are what ``Chem.AddHs(mol)`` after an embedding gives (hydrogens at
    the origin); a molecule from RDKit has no periodic box to blame.
    """
    pairs = _covalent.coincident_pairs(frame)
    if pairs.size:
        a, b = (int(x) for x in pairs[0])
        gap = float(np.linalg.norm(frame[a] - frame[b]))
        more = f"; {len(pairs) - 1} more such pairs" if len(pairs) > 1 else ""
        raise InputError(
            f"atoms {describe_atom(topology, a)} and {describe_atom(topology, b)} of conformer "
            f"{conformer} are at the same position ({gap:.3g} nm apart{more}): no structure "
            f"has that; {_ADD_COORDS}"
        )
    bonds = np.array([(x.index, y.index) for x, y in topology.bonds], dtype=np.int64)
    elements = [x.element.symbol if x.element else "" for x in topology.atoms]
    broken, length, covalent = _covalent.broken_bonds(frame, elements, bonds)
    if broken.size:
        n = int(broken[0])
        a, b = (int(x) for x in bonds[n])
        raise InputError(
            f"bond {describe_atom(topology, a)} - {describe_atom(topology, b)} of conformer "
            f"{conformer} is {length[n]:.3f} nm long, far longer than a covalent bond "
            f"({covalent[n]:.3f} nm; {broken.size} such bonds): the coordinates are "
            f"broken; {_ADD_COORDS}"
        )


def _drawn(rdmol, conformer) -> bool:
    """Whether a conformer marked 3D is a flat drawing: every z is 0 and some atom is tetrahedral.

    A file's header can call a drawing 3D; a planar molecule placed in the
    xy plane is not refused, as no sp3 atom with three or more neighbours
    can lie flat in a real structure.
    """
    from rdkit import Chem

    if np.any(conformer.GetPositions()[:, 2] != 0.0):
        return False
    sp3 = Chem.HybridizationType.SP3
    return any(a.GetHybridization() == sp3 and a.GetDegree() >= 3 for a in rdmol.GetAtoms())


def _from_topology(Chem, molecule: Molecule, xyz_angstrom: np.ndarray):
    """An RDKit Mol of a Molecule that did not come from RDKit: mdtraj's bond orders."""
    from torsionkit.topology.molecule import _bond_order

    known = {}
    for bond in molecule.topology.bonds:
        a, b = bond[0].index, bond[1].index
        known[(min(a, b), max(a, b))] = bond
    kinds = {1: Chem.BondType.SINGLE, 2: Chem.BondType.DOUBLE, 3: Chem.BondType.TRIPLE}
    rw = Chem.RWMol()
    for atom in molecule.topology.atoms:
        if atom.element is None or not atom.element.symbol:
            raise InputError(f"atom {atom.index} ({atom.name}, {atom.residue}) has no element")
        rw.AddAtom(Chem.Atom(atom.element.atomic_number))
    unknown = False
    for a, b in molecule.bonds.tolist():
        bond = known.get((a, b))
        aromatic = bond is not None and str(getattr(bond, "type", "")).lower() == "aromatic"
        order = 0 if bond is None or aromatic else _bond_order(bond)
        unknown |= order not in kinds
        rw.AddBond(int(a), int(b), kinds.get(order, Chem.BondType.SINGLE))
    mol = rw.GetMol()
    conf = Chem.Conformer(mol.GetNumAtoms())
    conf.SetPositions(np.ascontiguousarray(xyz_angstrom, dtype=np.float64))
    conf.Set3D(True)
    mol.AddConformer(conf, assignId=True)
    from rdkit import rdBase

    with rdBase.BlockLogs():  # the error below says what went wrong, once
        if unknown:
            from rdkit.Chem import rdDetermineBonds

            try:
                rdDetermineBonds.DetermineBondOrders(mol, charge=0)
            except Exception as exc:  # RDKit's own exception types
                raise InputError(
                    "the molecule has bonds of unknown order and RDKit cannot assign them "
                    f"({exc}); read it from an SDF or MOL2 file (tk.from_rdkit) instead"
                ) from None
        else:
            try:
                Chem.SanitizeMol(mol)
            except Exception as exc:  # RDKit's own exception types
                raise InputError(f"RDKit cannot sanitize the molecule: {exc}") from None
    mol.RemoveAllConformers()
    return mol


def to_rdkit(traj: md.Trajectory, molecule: Molecule):
    """An RDKit Mol with one conformer per frame of `traj`.

    Parameters
    ----------
    traj : mdtraj.Trajectory
        Coordinates in nm; written to the conformers in Angstrom.
    molecule : Molecule
        From :func:`from_rdkit`: the source molecule comes back, with its
        bond orders, formal charges, aromaticity, stereo, title and
        properties. Any other Molecule: elements and bonds from its
        topology, bond orders from mdtraj's where it has them, otherwise
        assigned by RDKit (``rdDetermineBonds.DetermineBondOrders``, neutral
        molecule).

    Returns
    -------
    rdkit.Chem.Mol
        Atom ``i`` is atom ``i`` of `traj`; conformer ids 0 .. n_frames - 1.

    Raises
    ------
    TypeError
        If `traj` is not a Trajectory or `molecule` not a Molecule.
    ValueError
        If they have different atom counts, the trajectory has no frames,
        or (without RDKit chemistry) bond orders cannot be assigned.
    MissingExtraError
        If RDKit is not installed.
    """
    Chem = require_rdkit("torsionkit.to_rdkit")
    if not isinstance(traj, md.Trajectory):
        raise InputTypeError(f"traj must be an mdtraj.Trajectory, got {describe(traj)}")
    if not isinstance(molecule, Molecule):
        raise InputTypeError(f"molecule must be a torsionkit Molecule, got {describe(molecule)}")
    if traj.n_atoms != molecule.n_atoms:
        raise InputError(f"traj has {traj.n_atoms} atoms, the molecule {molecule.n_atoms}")
    if traj.n_frames == 0:
        raise InputError("traj has no frames")
    xyz = traj.xyz.astype(np.float64) * _ANGSTROM_PER_NM
    chemistry = getattr(molecule, "chemistry", None)
    if chemistry is not None:
        mol = Chem.Mol(chemistry.template)
    else:
        mol = _from_topology(Chem, molecule, xyz[0])
    for frame in xyz:
        conf = Chem.Conformer(mol.GetNumAtoms())
        conf.SetPositions(np.ascontiguousarray(frame))
        conf.Set3D(True)
        mol.AddConformer(conf, assignId=True)
    return mol
