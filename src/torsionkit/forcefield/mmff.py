"""MMFF94 and MMFF94s parameters from RDKit, for the terms a torsion move changes.

RDKit types the atoms and assigns every parameter
(``MMFFGetMoleculeProperties``); this module only collects them into plain
numpy arrays (:class:`MMFFParameters`) for torsionkit's own kernels. Three
terms change under a rigid turn of one side of a bond, and only those are
kept; bond stretching, angle bending, stretch-bend and out-of-plane bending
are constant under every torsion move and left out (as for the other force
fields), so MMFF energies here are relative, for comparing conformers of one
start structure (structures with other bond lengths and angles, such as
another ETKDG embedding, differ in those terms too).

The terms, in MMFF's own units (Angstrom, kcal/mol, e), with R the distance:

- torsion, per quartet (i, j, k, l) with dihedral phi:
  ``0.5 (V1 (1 + cos phi) + V2 (1 - cos 2 phi) + V3 (1 + cos 3 phi))``;
- buffered 14-7 van der Waals, per pair:
  ``eps (1.07 R* / (R + 0.07 R*))^7 (1.12 R*^7 / (R^7 + 0.12 R*^7) - 2)``;
- buffered Coulomb, per pair: ``332.0716 qi qj / (D (R + 0.05)^n)``,
  n = 1 (constant dielectric) or 2 (distance-dependent), D the dielectric
  constant.

Pairs 1-2 or 1-3 apart (shortest bond path) are excluded; 1-4 pairs count
in full for van der Waals and times 0.75 for electrostatics; every other
pair of the molecule counts, with no cutoff. Unlike RDKit's
``MMFFGetMoleculeForceField`` (``ignoreInterfragInteractions=True`` by
default) pairs between disconnected fragments (a salt's ions) count too.

:class:`MMFFParameters` holds everything in torsionkit's units, converted
once here at the boundary: lengths in nm, energies in kJ/mol
(:data:`~torsionkit.constants.KCAL_TO_KJ` per kcal). The 14-7 form is
unchanged by a common scale of R and R*; the Coulomb form becomes
``electrostatic_constant qi qj / (D (R + electrostatic_buffer)^n)`` with
``electrostatic_constant = 332.0716 * 4.184 / 10**n`` kJ nm^n/(mol e^2)
and ``electrostatic_buffer = 0.005`` nm.
"""

from __future__ import annotations

import contextlib
import os
import re
import sys
import tempfile
from dataclasses import dataclass

import numpy as np

from torsionkit._validation import describe
from torsionkit.constants import KCAL_TO_KJ
from torsionkit.errors import InputError, InputTypeError
from torsionkit.forcefield.forcefield import exclusion_pairs
from torsionkit.io.molfiles import require_rdkit
from torsionkit.topology.molecule import Molecule

__all__ = [
    "DIELECTRICS",
    "MMFF_ELECTROSTATIC_BUFFER",
    "MMFF_ELECTROSTATIC_CONSTANT",
    "MMFF_SCALE14_ELECTROSTATIC",
    "VARIANTS",
    "MMFFParameters",
    "mmff94_parameters",
]

#: The MMFF variants RDKit implements.
VARIANTS = ("MMFF94", "MMFF94s")
#: Dielectric models: n = 1 ("constant") or n = 2 ("distance") in the Coulomb term.
DIELECTRICS = ("constant", "distance")

#: MMFF's electrostatic constant in kcal Angstrom / (mol e^2) (Halgren 1996; RDKit's value).
#: A parameter of the force field, not a physical constant: it differs from
#: ``COULOMB_CONSTANT`` by 2e-5 relative, and MMFF's energies are defined with it.
MMFF_ELECTROSTATIC_CONSTANT = 332.0716
#: MMFF's electrostatic buffering distance, Angstrom.
MMFF_ELECTROSTATIC_BUFFER = 0.05
#: Factor of 1-4 electrostatics in MMFF.
MMFF_SCALE14_ELECTROSTATIC = 0.75

_ANGSTROM_PER_NM = 10.0
# The bonds RDKit's MMFF builder puts torsion terms on (its DefaultTorsionBondSmarts):
# neither end terminal nor in a triple bond; the ends must also be sp2 or sp3.
_TORSION_BOND_SMARTS = "[!$(*#*)&!D1]~[!$(*#*)&!D1]"


@dataclass(frozen=True, eq=False)
class MMFFParameters:
    """MMFF94(s) parameters of one molecule for the torsion-space energy.

    Units are torsionkit's: nm, kJ/mol, elementary charges.

    Attributes
    ----------
    variant : str
        "MMFF94" or "MMFF94s".
    dielectric : str
        "constant" (n = 1) or "distance" (n = 2).
    dielectric_constant : float
        D in the Coulomb term.
    atom_types : ndarray of int64, shape (n_atoms,)
        MMFF numeric atom types (1 .. 99).
    charges : ndarray of float64, shape (n_atoms,)
        MMFF partial charges (e).
    type_index : ndarray of int64, shape (n_atoms,)
        Row/column of each atom in the van der Waals tables.
    vdw_types : ndarray of int64, shape (n_types,)
        The MMFF type of each table row (the distinct types of the molecule).
    vdw_rstar, vdw_epsilon : ndarray of float64, shape (n_types, n_types)
        Symmetric tables of the scaled R*_ij (nm) and epsilon_ij (kJ/mol) of
        the 14-7 term: pair (i, j) uses
        ``vdw_rstar[type_index[i], type_index[j]]`` (RDKit's
        ``GetMMFFVdWParams`` items 2 and 3, which carry MMFF's donor-acceptor
        scaling).
    excluded : ndarray of int64, shape (n_excluded, 2)
        Pairs (a < b, sorted) 1-2 or 1-3 apart: no van der Waals, no Coulomb.
    pairs14 : ndarray of int64, shape (n_14, 2)
        Pairs (a < b, sorted) exactly 1-4 apart: van der Waals in full,
        Coulomb times `scale14_electrostatic`. Every pair in neither list
        counts in full.
    scale14_electrostatic : float
        0.75.
    torsions : ndarray of int64, shape (n_torsions, 4)
        Quartets (i, j, k, l) with a torsion term (those RDKit's MMFF
        builder makes, less the ones whose V1 = V2 = V3 = 0).
    torsion_v : ndarray of float64, shape (n_torsions, 3)
        V1, V2, V3 (kJ/mol) of ``0.5 (V1 (1 + cos phi) + V2 (1 - cos 2 phi)
        + V3 (1 + cos 3 phi))``.
    electrostatic_constant : float
        332.0716 kcal A/(mol e^2) in kJ nm^n / (mol e^2): ``332.0716 * 4.184 / 10**n``.
    electrostatic_buffer : float
        0.005 nm (MMFF's 0.05 Angstrom).
    electrostatic_exponent : int
        n: 1 for "constant", 2 for "distance".
    """

    variant: str
    dielectric: str
    dielectric_constant: float
    atom_types: np.ndarray
    charges: np.ndarray
    type_index: np.ndarray
    vdw_types: np.ndarray
    vdw_rstar: np.ndarray
    vdw_epsilon: np.ndarray
    excluded: np.ndarray
    pairs14: np.ndarray
    scale14_electrostatic: float
    torsions: np.ndarray
    torsion_v: np.ndarray
    electrostatic_constant: float
    electrostatic_buffer: float
    electrostatic_exponent: int

    @property
    def n_atoms(self) -> int:
        return int(self.atom_types.shape[0])

    @property
    def electrostatic_prefactor(self) -> float:
        """``electrostatic_constant / dielectric_constant``: multiply by qi qj / (R + buffer)^n."""
        return self.electrostatic_constant / self.dielectric_constant

    def vdw_pair(self, i, j) -> tuple[np.ndarray, np.ndarray]:
        """R*_ij (nm) and epsilon_ij (kJ/mol) of atoms `i` and `j` (arrays broadcast)."""
        a, b = self.type_index[i], self.type_index[j]
        return self.vdw_rstar[a, b], self.vdw_epsilon[a, b]

    def __repr__(self) -> str:
        return (
            f"<MMFFParameters {self.variant}, {self.dielectric} dielectric "
            f"D={self.dielectric_constant:g}: {self.n_atoms} atoms, "
            f"{len(self.torsions)} torsion terms, {len(self.vdw_types)} atom types>"
        )


def _as_rdkit_mol(Chem, mol):
    """The RDKit Mol of `mol` (a Mol, or a Molecule from from_rdkit)."""
    if isinstance(mol, Chem.Mol):
        return mol
    if isinstance(mol, Molecule):
        chemistry = getattr(mol, "chemistry", None)
        if chemistry is None:
            raise InputError(
                "MMFF94 needs bond orders and formal charges: this Molecule has none from "
                "RDKit; build it with tk.from_rdkit (or read an SDF/MOL2 file)"
            )
        return Chem.Mol(chemistry.template)
    raise InputTypeError(
        f"mol must be an RDKit Mol or a Molecule from tk.from_rdkit, got {describe(mol)}"
    )


def _describe(atom) -> str:
    return f"{atom.GetIdx()} ({atom.GetSymbol()})"


def _untyped_atoms(mol, variant: str) -> list[int]:
    """Atoms MMFF leaves without a type, read from RDKit's verbose typing table.

    RDKit says only that typing failed; its verbose mode prints each atom's
    type (0 = none) on C++'s stdout, so that is captured here (error path only).
    """
    from rdkit.Chem import rdForceFieldHelpers

    sys.stdout.flush()
    saved = os.dup(1)
    with tempfile.TemporaryFile() as capture:
        try:
            os.dup2(capture.fileno(), 1)
            rdForceFieldHelpers.MMFFGetMoleculeProperties(mol, mmffVariant=variant, mmffVerbosity=2)
            with contextlib.suppress(Exception):  # C stdio may buffer C++'s cout
                import ctypes

                ctypes.CDLL(None).fflush(None)
        finally:
            os.dup2(saved, 1)
            os.close(saved)
        capture.seek(0)
        text = capture.read().decode("utf-8", errors="replace")
    untyped = []
    for line in text.splitlines():
        match = re.match(r"\s*([A-Z][a-z]?)\s+#\s*(\d+)\s+(\d+)\s", line)
        if match and int(match.group(3)) == 0:
            untyped.append(int(match.group(2)) - 1)
    return [i for i in untyped if 0 <= i < mol.GetNumAtoms()]


def _raise_untyped(mol, variant: str):
    atoms = _untyped_atoms(mol, variant)
    if not atoms:
        # MMFF94's elements; atoms of other elements can never be typed
        known = {"H", "C", "N", "O", "F", "Si", "P", "S", "Cl", "Br", "I"}
        known |= {"Li", "Na", "K", "Mg", "Ca", "Fe", "Cu", "Zn"}
        atoms = [a.GetIdx() for a in mol.GetAtoms() if a.GetSymbol() not in known]
    if atoms:
        shown = ", ".join(_describe(mol.GetAtomWithIdx(i)) for i in atoms[:10])
        more = f" and {len(atoms) - 10} more" if len(atoms) > 10 else ""
        raise InputError(
            f"{variant} cannot type atom{'s' if len(atoms) > 1 else ''} {shown}{more}: "
            "MMFF has no parameters for this element or environment (boron, most metals); "
            "use another force field (the steric model: ForceField.steric, or "
            "--forcefield steric on the command line)"
        )
    raise InputError(f"{variant} cannot type this molecule (RDKit's MMFF atom typing failed)")


def _torsion_terms(Chem, mol, props):
    """Quartets and (V1, V2, V3) in kcal/mol, exactly as RDKit's MMFF builder finds them."""
    sp2_sp3 = (Chem.HybridizationType.SP2, Chem.HybridizationType.SP3)
    query = Chem.MolFromSmarts(_TORSION_BOND_SMARTS)
    quartets, values = [], []
    for j, k in mol.GetSubstructMatches(query, uniquify=True, maxMatches=1 << 30):
        atom_j, atom_k = mol.GetAtomWithIdx(j), mol.GetAtomWithIdx(k)
        if atom_j.GetHybridization() not in sp2_sp3 or atom_k.GetHybridization() not in sp2_sp3:
            continue
        for i in (n.GetIdx() for n in atom_j.GetNeighbors()):
            if i == k:
                continue
            for l in (n.GetIdx() for n in atom_k.GetNeighbors()):  # noqa: E741
                if l in (j, i):  # l == i: a three-membered ring
                    continue
                found = props.GetMMFFTorsionParams(mol, i, j, k, l)
                if found is None:
                    continue
                v = found[1:4]
                if v[0] == 0.0 and v[1] == 0.0 and v[2] == 0.0:
                    continue  # contributes nothing
                quartets.append((i, j, k, l))
                values.append(v)
    return (
        np.array(quartets, dtype=np.int64).reshape(-1, 4),
        np.array(values, dtype=np.float64).reshape(-1, 3),
    )


def _vdw_tables(props, atom_types):
    """Per-type tables of the scaled R* (Angstrom) and epsilon (kcal/mol)."""
    vdw_types, type_index = np.unique(atom_types, return_inverse=True)
    members = [np.flatnonzero(type_index == t) for t in range(len(vdw_types))]
    n = len(vdw_types)
    rstar = np.zeros((n, n))
    eps = np.zeros((n, n))
    for a in range(n):
        for b in range(a, n):
            i = int(members[a][0])
            # two different atoms where there are two; RDKit's values depend on types only
            j = int(members[b][1]) if a == b and len(members[b]) > 1 else int(members[b][0])
            _r0, _e0, r, e = props.GetMMFFVdWParams(i, j)
            rstar[a, b] = rstar[b, a] = r
            eps[a, b] = eps[b, a] = e
    return vdw_types.astype(np.int64), type_index.astype(np.int64), rstar, eps


def mmff94_parameters(
    mol, variant: str = "MMFF94", dielectric: str = "constant", dielectric_constant: float = 1.0
) -> MMFFParameters:
    """MMFF94 or MMFF94s parameters of a molecule, from RDKit, in kJ/mol and nm.

    Parameters
    ----------
    mol : rdkit.Chem.Mol or Molecule
        An RDKit Mol with explicit hydrogens (``Chem.AddHs(mol,
        addCoords=True)``), or a Molecule from :func:`torsionkit.from_rdkit`.
        Not modified (RDKit's MMFF typing re-perceives aromaticity, so it
        works on a copy). Coordinates are not needed.
    variant : {"MMFF94", "MMFF94s"}
    dielectric : {"constant", "distance"}
        The Coulomb term's ``1 / (R + 0.05)`` or ``1 / (R + 0.05)^2`` (Angstrom).
    dielectric_constant : float
        D, positive (default 1).

    Returns
    -------
    MMFFParameters

    Raises
    ------
    TypeError
        If `mol` is neither an RDKit Mol nor a Molecule.
    ValueError
        If `variant` or `dielectric` is unknown, `dielectric_constant` is
        not a positive number, the molecule has hydrogens that are not
        explicit atoms, the Molecule has no RDKit chemistry, or MMFF cannot
        type some atoms (boron, most metals): the message names them.
    MissingExtraError
        If RDKit is not installed.
    """
    Chem = require_rdkit("MMFF94 parameters")
    from rdkit.Chem import rdForceFieldHelpers

    if variant not in VARIANTS:
        raise InputError(f"variant must be 'MMFF94' or 'MMFF94s', got {variant!r}")
    if dielectric not in DIELECTRICS:
        raise InputError(f"dielectric must be 'constant' or 'distance', got {dielectric!r}")
    if isinstance(dielectric_constant, bool) or not isinstance(
        dielectric_constant, (int, float, np.integer, np.floating)
    ):
        raise InputTypeError(
            f"dielectric_constant must be a number, got {describe(dielectric_constant)}"
        )
    dielectric_constant = float(dielectric_constant)
    if not (np.isfinite(dielectric_constant) and dielectric_constant > 0):
        raise InputError(f"dielectric_constant must be positive, got {dielectric_constant}")
    rdmol = Chem.Mol(_as_rdkit_mol(Chem, mol))  # a copy: MMFF typing changes aromaticity flags
    if rdmol.GetNumAtoms() == 0:
        raise InputError("the molecule has no atoms")
    implicit = [a for a in rdmol.GetAtoms() if a.GetTotalNumHs(includeNeighbors=False) > 0]
    if implicit:
        shown = ", ".join(_describe(a) for a in implicit[:10])
        raise InputError(
            f"MMFF94 needs explicit hydrogens; atoms {shown} carry implicit ones: "
            "add them with Chem.AddHs(mol, addCoords=True)"
        )
    props = rdForceFieldHelpers.MMFFGetMoleculeProperties(rdmol, mmffVariant=variant)
    if props is None:
        _raise_untyped(Chem.Mol(rdmol), variant)
    props.SetMMFFDielectricModel(1 if dielectric == "constant" else 2)
    props.SetMMFFDielectricConstant(dielectric_constant)
    n = rdmol.GetNumAtoms()
    atom_types = np.array([props.GetMMFFAtomType(i) for i in range(n)], dtype=np.int64)
    charges = np.array([props.GetMMFFPartialCharge(i) for i in range(n)], dtype=np.float64)
    vdw_types, type_index, rstar, eps = _vdw_tables(props, atom_types)
    torsions, v = _torsion_terms(Chem, rdmol, props)
    bonds = np.array(
        [sorted((b.GetBeginAtomIdx(), b.GetEndAtomIdx())) for b in rdmol.GetBonds()],
        dtype=np.int64,
    ).reshape(-1, 2)
    excluded, pairs14 = exclusion_pairs(n, bonds)
    exponent = 1 if dielectric == "constant" else 2
    coulomb = MMFF_ELECTROSTATIC_CONSTANT * KCAL_TO_KJ / _ANGSTROM_PER_NM**exponent
    return MMFFParameters(
        variant=variant,
        dielectric=dielectric,
        dielectric_constant=dielectric_constant,
        atom_types=atom_types,
        charges=charges,
        type_index=type_index,
        vdw_types=vdw_types,
        vdw_rstar=rstar / _ANGSTROM_PER_NM,
        vdw_epsilon=eps * KCAL_TO_KJ,
        excluded=excluded,
        pairs14=pairs14,
        scale14_electrostatic=MMFF_SCALE14_ELECTROSTATIC,
        torsions=torsions,
        torsion_v=v * KCAL_TO_KJ,
        electrostatic_constant=coulomb,
        electrostatic_buffer=MMFF_ELECTROSTATIC_BUFFER / _ANGSTROM_PER_NM,
        electrostatic_exponent=exponent,
    )
