"""Chemists' molecule files (SDF, MOL, MOL2) read and written through RDKit.

RDKit reads the records (bond orders, formal charges, stereo, SD
properties); this module splits a file into records itself, so a record
RDKit cannot read is reported by its number (1-based), its first line and
RDKit's reason, and a batch can go on past it (:func:`iter_records`).
Hydrogens are kept as they are in the file (``removeHs=False``), and every
record is sanitized by default.

RDKit is an optional dependency (extra ``rdkit``): it is imported inside the
functions that use it, and a missing one raises
:class:`~torsionkit.errors.MissingExtraError`.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import NamedTuple

import numpy as np

from torsionkit._validation import describe
from torsionkit.errors import (
    FileFormatError,
    InputError,
    InputTypeError,
    MissingExtraError,
)
from torsionkit.io.atomic import atomic_output
from torsionkit.io.formats import check_readable

__all__ = [
    "ENERGY_PROPERTY",
    "MOLECULE_EXTS",
    "MolRecord",
    "count_records",
    "iter_records",
    "read_molecules",
    "read_record",
    "require_rdkit",
    "write_sdf",
]

#: File extensions read by :func:`read_molecules` (lower case).
MOLECULE_EXTS = (".sdf", ".mol", ".mol2")

#: SD property that :func:`write_sdf` gives each record's energy in (kJ/mol).
ENERGY_PROPERTY = "torsionkit_energy_kj_mol"


def require_rdkit(what: str = "this function"):
    """Return the ``rdkit.Chem`` module, or raise MissingExtraError naming the extra.

    Raises
    ------
    MissingExtraError
        If RDKit is not installed.
    """
    try:
        from rdkit import Chem
    except ImportError as exc:  # pragma: no cover - depends on the environment
        raise MissingExtraError(
            f"{what} needs RDKit, an optional dependency: install it with "
            "pip install 'torsionkit[rdkit]' (or conda install -c conda-forge rdkit)"
        ) from exc
    return Chem


class MolRecord(NamedTuple):
    """One record of a molecule file, read or not.

    Attributes
    ----------
    index : int
        Record number in the file, from 1.
    title : str
        The record's first line (SDF/MOL) or molecule name (MOL2), stripped.
    mol : rdkit.Chem.Mol or None
        The molecule, or None if RDKit could not read the record.
    error : FileFormatError or None
        Why the record could not be read (names file, record, line and title).
    block : str
        The record's text as it is in the file (a task sends this, not the
        Mol, and :func:`read_record` reads it again where it runs).
    """

    index: int
    title: str
    mol: object
    error: FileFormatError | None
    block: str = ""

    def label(self, path) -> str:
        """``path record N (title)``: how a record of `path` is named in reports."""
        title = f" ({self.title})" if self.title else ""
        return f"{os.fspath(path)} record {self.index}{title}"


def _check_input(path) -> tuple[Path, str]:
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"path must be a file name, got {describe(path)}")
    p = Path(path)
    ext = p.suffix.lower()
    if ext not in MOLECULE_EXTS:
        raise InputError(
            f"{os.fspath(path)!r}: unknown molecule file format {ext or '(no extension)'!r}; "
            f"expected one of {', '.join(MOLECULE_EXTS)}"
        )
    check_readable(p, "input file")  # missing, a folder, a pipe, a symlink loop: said so
    return p, ext


def _sdf_blocks(handle) -> Iterator[tuple[int, list[str]]]:
    """(first line number, lines) of each record, split at ``$$$$`` lines."""
    lines: list[str] = []
    start = 1
    for number, line in enumerate(handle, start=1):
        if not lines:
            start = number
        lines.append(line)
        if line.rstrip("\r\n").strip() == "$$$$":
            yield start, lines
            lines = []
    if any(line.strip() for line in lines):
        yield start, lines


def _mol2_blocks(handle) -> Iterator[tuple[int, list[str]]]:
    """(first line number, lines) of each ``@<TRIPOS>MOLECULE`` record."""
    lines: list[str] = []
    start = 1
    for number, line in enumerate(handle, start=1):
        if line.startswith("@<TRIPOS>MOLECULE"):
            if any(x.strip() for x in lines):
                yield start, lines
            lines, start = [], number
        lines.append(line)
    if any(x.strip() for x in lines):
        yield start, lines


def _title(lines: list[str], mol2: bool) -> str:
    if mol2:
        # the molecule name is the line after @<TRIPOS>MOLECULE
        for n, line in enumerate(lines):
            if line.startswith("@<TRIPOS>MOLECULE"):
                return lines[n + 1].strip() if n + 1 < len(lines) else ""
        return ""
    return lines[0].strip() if lines else ""


def _parse(Chem, block: str, mol2: bool, sanitize: bool):
    """The Mol of one record, or (None, reason)."""
    from rdkit import rdBase

    with rdBase.BlockLogs():  # our message says what went wrong, once
        if mol2:
            mol = Chem.MolFromMol2Block(block, sanitize=sanitize, removeHs=False)
        else:
            supplier = Chem.SDMolSupplier()
            supplier.SetData(block, sanitize=sanitize, removeHs=False)
            mol = supplier[0] if len(supplier) else None
        if mol is not None:
            return mol, ""
        # Tell a chemistry problem (valence, aromaticity) from an unreadable block.
        if mol2:
            raw = Chem.MolFromMol2Block(block, sanitize=False, removeHs=False)
        else:
            raw = Chem.MolFromMolBlock(block, sanitize=False, removeHs=False)
        if raw is None:
            return None, "RDKit cannot parse it"
        try:
            Chem.SanitizeMol(raw)
        except Exception as exc:  # RDKit raises its own MolSanitizeException types
            return None, f"RDKit cannot sanitize it: {exc}"
        return None, "RDKit cannot read it"


def iter_records(path, sanitize: bool = True) -> Iterator[MolRecord]:
    """Every record of an SDF, MOL or MOL2 file, read or not, in file order.

    Unlike :func:`read_molecules` this never stops at a bad record: each
    yielded :class:`MolRecord` holds either the molecule or the error, so a
    batch can report failures and carry on.

    Parameters
    ----------
    path : str or os.PathLike
        ``.sdf`` (any number of records, separated by ``$$$$``), ``.mol``
        (one record) or ``.mol2`` (records starting at ``@<TRIPOS>MOLECULE``).
    sanitize : bool
        Sanitize each molecule (RDKit's valence, aromaticity and ring checks).

    Yields
    ------
    MolRecord
        ``(index, title, mol, error)``; hydrogens as in the file.

    Raises
    ------
    TypeError
        If `path` is not a file name.
    ValueError
        If the extension is not one of :data:`MOLECULE_EXTS`.
    FileNotFoundError
        If the file does not exist.
    MissingExtraError
        If RDKit is not installed.
    """
    p, ext = _check_input(path)
    Chem = require_rdkit("reading molecule files")
    mol2 = ext == ".mol2"
    split = _mol2_blocks if mol2 else _sdf_blocks
    with open(p, encoding="utf-8", errors="replace", newline="") as handle:
        for index, (line, lines) in enumerate(split(handle), start=1):
            title = _title(lines, mol2)
            block = "".join(lines)
            mol, reason = _parse(Chem, block, mol2, sanitize)
            error = None
            if mol is None:
                error = FileFormatError(
                    f"{os.fspath(path)}: record {index} (line {line}, title {title!r}): {reason}"
                )
            yield MolRecord(index, title, mol, error, block)


def count_records(path, at_most: int | None = None) -> int:
    """The number of records of a molecule file, split only (RDKit is not called).

    Parameters
    ----------
    path : str or os.PathLike
        ``.sdf``, ``.mol`` or ``.mol2``.
    at_most : int, optional
        Stop counting there (``count_records(path, 2) > 1``: several records?).

    Raises
    ------
    TypeError, ValueError, FileNotFoundError
        As :func:`iter_records`.
    """
    p, ext = _check_input(path)
    split = _mol2_blocks if ext == ".mol2" else _sdf_blocks
    n = 0
    with open(p, encoding="utf-8", errors="replace", newline="") as handle:
        for n, _ in enumerate(split(handle), start=1):
            if at_most is not None and n >= at_most:
                break
    return n


def read_record(path, record: MolRecord, sanitize: bool = True):
    """The molecule of `record` (from :func:`iter_records` of `path`), read from its text.

    Parameters
    ----------
    path : str or os.PathLike
        The file the record is from (its format, and the error message).
    record : MolRecord
        Its ``block`` is parsed; ``mol`` is not needed (it need not travel).
    sanitize : bool

    Returns
    -------
    rdkit.Chem.Mol
        As :func:`read_molecules` gives it.

    Raises
    ------
    FileFormatError
        If RDKit cannot read the record (names file, record and title).
    MissingExtraError
        If RDKit is not installed.
    """
    Chem = require_rdkit("reading molecule files")
    mol2 = Path(path).suffix.lower() == ".mol2"
    mol, reason = _parse(Chem, record.block, mol2, sanitize)
    if mol is None:
        raise FileFormatError(
            f"{os.fspath(path)}: record {record.index} (title {record.title!r}): {reason}"
        )
    return mol


def read_molecules(path, sanitize: bool = True) -> Iterator:
    """The molecules of an SDF, MOL or MOL2 file, one per record, in file order.

    Parameters
    ----------
    path : str or os.PathLike
    sanitize : bool

    Yields
    ------
    rdkit.Chem.Mol
        With hydrogens as in the file, its title in the ``_Name`` property
        and (SDF) its data fields as properties.

    Raises
    ------
    FileFormatError
        At the first record RDKit cannot read: the message names the file,
        the record number (from 1), its first line number and title, and
        RDKit's reason; or if the file holds no record at all.
    TypeError, ValueError, FileNotFoundError, MissingExtraError
        As :func:`iter_records`.
    """
    n = 0
    for record in iter_records(path, sanitize=sanitize):
        if record.error is not None:
            raise record.error
        n += 1
        yield record.mol
    if n == 0:
        raise FileFormatError(f"{os.fspath(path)}: no molecule records in the file")


def _as_mols(Chem, molecules) -> list:
    if isinstance(molecules, Chem.Mol):
        return [molecules]
    if isinstance(molecules, (str, bytes)) or not isinstance(molecules, Iterable):
        raise InputTypeError(
            f"molecules must be an RDKit Mol or a sequence of them, got {describe(molecules)}"
        )
    mols = list(molecules)
    for n, mol in enumerate(mols):
        if not isinstance(mol, Chem.Mol):
            raise InputTypeError(f"molecules[{n}] must be an RDKit Mol, got {describe(mol)}")
    return mols


def write_sdf(
    path,
    molecules,
    energies=None,
    *,
    energy_property: str = ENERGY_PROPERTY,
    properties=None,
) -> int:
    """Write molecules to an SD file, one record per conformer, atomically.

    Parameters
    ----------
    path : str or os.PathLike
        Output file; must end in ``.sdf``. Written to a temporary file beside
        it and renamed on success, so a failure leaves no half-written file.
    molecules : rdkit.Chem.Mol or sequence of Mol
        Every conformer of every molecule is a record, in order. A
        trajectory with its Molecule goes through
        :func:`torsionkit.to_rdkit` first (one conformer per frame).
    energies : array_like of float, shape (n_records,), optional
        Energy of each record in kJ/mol, written as the SD property
        `energy_property` (six decimals).
    energy_property : str
        Name of the energy property (default ``torsionkit_energy_kj_mol``).
    properties : dict of str to sequence, optional
        More SD properties: name -> one value per record.

    Returns
    -------
    int
        The number of records written.

    Raises
    ------
    TypeError
        If `molecules` holds something other than RDKit Mols.
    ValueError
        If `path` does not end in ``.sdf``, a molecule has no conformer, or
        `energies` or a property has a length other than the record count or
        a non-finite energy.
    FileNotFoundError
        If the output directory does not exist.
    MissingExtraError
        If RDKit is not installed.
    """
    if not isinstance(path, (str, os.PathLike)):
        raise InputTypeError(f"path must be a file name, got {describe(path)}")
    if Path(path).suffix.lower() != ".sdf":
        raise InputError(f"{os.fspath(path)!r}: write_sdf writes .sdf files only")
    Chem = require_rdkit("writing SD files")
    mols = _as_mols(Chem, molecules)
    records = []
    for n, mol in enumerate(mols):
        if mol.GetNumConformers() == 0:
            raise InputError(f"molecules[{n}] has no conformer, so no coordinates to write")
        records.extend((mol, conf.GetId()) for conf in mol.GetConformers())
    columns = {}
    if energies is not None:
        values = np.asarray(energies, dtype=np.float64).reshape(-1)
        if values.shape[0] != len(records):
            raise InputError(
                f"energies has {values.shape[0]} values for {len(records)} records (conformers)"
            )
        if not np.all(np.isfinite(values)):
            raise InputError(f"energies must be finite, got {values[~np.isfinite(values)][0]}")
        columns[energy_property] = [f"{e:.6f}" for e in values.tolist()]
    for name, column in (properties or {}).items():
        column = list(column)
        if len(column) != len(records):
            raise InputError(
                f"property {name!r} has {len(column)} values for {len(records)} records"
            )
        columns[str(name)] = [str(v) for v in column]
    from rdkit import rdBase

    with atomic_output(path) as tmp, rdBase.BlockLogs():  # our message says it, once
        writer = Chem.SDWriter(str(tmp))
        try:
            copies: dict[int, object] = {}
            for row, (mol, conf_id) in enumerate(records):
                if columns:
                    # properties go on one copy per molecule; the caller's Mol is unchanged
                    key = id(mol)
                    if key not in copies:
                        copies[key] = Chem.Mol(mol)
                    mol = copies[key]
                    for name, column in columns.items():
                        mol.SetProp(name, column[row])
                try:
                    writer.write(mol, confId=conf_id)
                except Exception as exc:  # RDKit's own types (a ring it cannot kekulize)
                    raise InputError(
                        f"{os.fspath(path)}: record {row + 1}: RDKit cannot write it: "
                        f"{' '.join(str(exc).split())}"
                    ) from None
        finally:
            writer.close()
    return len(records)
