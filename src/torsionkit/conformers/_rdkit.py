"""Conformers to RDKit and SDF (optional extra ``rdkit``).

The molecule goes through :func:`torsionkit.topology.rdkit.to_rdkit`, which
keeps the bond orders, charges and aromaticity of a molecule read from RDKit.
Until that module is in this checkout, a molecule is rebuilt here from its
elements and bond graph, with the bond orders of the topology where it has
them and RDKit's ``DetermineBondOrders`` (neutral molecule) otherwise.
"""

from __future__ import annotations

import numpy as np

from torsionkit.errors import MissingExtraError
from torsionkit.io.atomic import atomic_output

__all__ = ["conformer_mol", "write_conformers"]

_INSTALL = "writing RDKit molecules or SDF files needs RDKit: pip install 'torsionkit[rdkit]'"


def _chem():
    try:
        from rdkit import Chem
    except ImportError as exc:
        raise MissingExtraError(_INSTALL) from exc
    return Chem


def conformer_mol(traj, molecule, energies):
    """An RDKit Mol with one conformer per frame, each with its ``energy`` (kJ/mol)."""
    _chem()
    try:
        from torsionkit.topology.rdkit import to_rdkit
    except ModuleNotFoundError as exc:
        if exc.name != "torsionkit.topology.rdkit":
            raise
        to_rdkit = _rebuild
    rdmol = to_rdkit(traj, molecule)
    for conf, energy in zip(rdmol.GetConformers(), np.asarray(energies).tolist(), strict=True):
        conf.SetDoubleProp("energy", float(energy))
    return rdmol


def write_conformers(path, sets) -> None:
    """Write the conformers of each ConformerSet in `sets` to one SDF file, atomically.

    One record per conformer, lowest energy first within each set, with the
    properties ``energy`` (kJ/mol), ``energy_unit`` and ``rank``.
    """
    Chem = _chem()
    with atomic_output(path) as tmp:
        writer = Chem.SDWriter(str(tmp))
        try:
            for conformer_set in sets:
                energies = conformer_set.energies
                rdmol = conformer_mol(conformer_set.trajectory, conformer_set.molecule, energies)
                name = rdmol.GetProp("_Name") if rdmol.HasProp("_Name") else ""
                confs = list(rdmol.GetConformers())
                for rank, (conf, energy) in enumerate(zip(confs, energies, strict=True)):
                    record = Chem.Mol(rdmol, False, conf.GetId())
                    record.SetProp("_Name", name or f"conformer {rank}")
                    record.SetProp("energy", repr(float(energy)))
                    record.SetProp("energy_unit", "kJ/mol")
                    record.SetIntProp("rank", rank)
                    writer.write(record)
        finally:
            writer.close()


def _rebuild(traj, molecule):
    """An RDKit Mol from elements, bonds and (known or perceived) bond orders."""
    Chem = _chem()
    from rdkit.Geometry import Point3D

    orders = {tuple(sorted((b.atom1.index, b.atom2.index))): b for b in molecule.topology.bonds}
    kinds = {
        1: Chem.BondType.SINGLE, 2: Chem.BondType.DOUBLE, 3: Chem.BondType.TRIPLE,
    }  # fmt: skip
    rw = Chem.RWMol()
    for atom in molecule.topology.atoms:
        symbol = atom.element.symbol if atom.element is not None else "*"
        rd_atom = Chem.Atom(symbol)
        rd_atom.SetNoImplicit(True)
        rw.AddAtom(rd_atom)
    known = True
    for a, b in np.asarray(molecule.bonds).tolist():
        bond = orders.get((a, b))
        kind = str(getattr(bond, "type", "") or "").lower() if bond is not None else ""
        order = getattr(bond, "order", None) if bond is not None else None
        if kind == "aromatic":
            rw.AddBond(a, b, Chem.BondType.AROMATIC)
        elif order in kinds:
            rw.AddBond(a, b, kinds[order])
        else:
            known = False
            rw.AddBond(a, b, Chem.BondType.SINGLE)
    mol = rw.GetMol()
    for frame in np.asarray(traj.xyz, dtype=np.float64) * 10.0:  # nm -> Angstrom
        conf = Chem.Conformer(mol.GetNumAtoms())
        for i, (x, y, z) in enumerate(frame.tolist()):
            conf.SetAtomPosition(i, Point3D(x, y, z))
        mol.AddConformer(conf, assignId=True)
    if not known:
        mol = _perceive_orders(mol)
    else:
        Chem.SanitizeMol(mol, catchErrors=True)
    residues = list(molecule.topology.residues)
    if residues:
        mol.SetProp("_Name", residues[0].name)
    return mol


def _perceive_orders(mol):
    """Bond orders from the geometry of the first conformer (neutral molecule), if RDKit can."""
    Chem = _chem()
    from rdkit.Chem import rdDetermineBonds

    trial = Chem.Mol(mol)
    try:
        rdDetermineBonds.DetermineBondOrders(trial, charge=0)
    except Exception:  # RDKit raises plain errors when it finds no assignment: keep single bonds
        Chem.SanitizeMol(mol, catchErrors=True)
        return mol
    return trial
