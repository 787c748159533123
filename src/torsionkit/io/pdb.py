"""The PDB reader: model by model, every coordinate line checked.

mdtraj's ``iterload`` loads a whole PDB file before cutting it into chunks,
and its parser reports a broken line as a bare ``could not convert string to
float``. PDB input is therefore read here model by model: the topology (and
box) comes from mdtraj's reader on the first model, the coordinates of every
model are parsed from columns 31-54 and checked line by line, so an error
names the file and the line. The text is decoded as UTF-8 (a byte-order mark
is dropped); gzip files (``.pdb.gz``) are read through gzip.
"""

from __future__ import annotations

import contextlib
import gzip
import os
import tempfile
import warnings
import zlib
from collections.abc import Iterator

import mdtraj as md
import numpy as np

from torsionkit.errors import FileFormatError

__all__ = ["PDBFormatError", "iter_pdb", "pdb_topology"]

_COORD_RECORDS = ("ATOM  ", "HETATM")


class PDBFormatError(FileFormatError):
    """A PDB line that cannot be read; the message names the file and the line."""


def _lines(path: str) -> Iterator[tuple[int, str]]:
    """(1-based number, text) of each line; decoding and gzip errors name the file."""
    opener = gzip.open if path.lower().endswith(".gz") else open
    lineno = 0
    try:
        with opener(path, "rt", encoding="utf-8-sig", newline=None) as handle:
            for lineno, line in enumerate(handle, start=1):
                yield lineno, line
    except UnicodeDecodeError as exc:
        raise PDBFormatError(
            f"{path}, line {lineno + 1}: not UTF-8 text (byte {exc.object[exc.start]:#04x} "
            f"cannot be decoded): is it a PDB file?"
        ) from None
    except (EOFError, gzip.BadGzipFile, zlib.error) as exc:
        raise PDBFormatError(
            f"{path}: the gzip data is truncated or corrupt after line {lineno} "
            f"({type(exc).__name__}: {exc})"
        ) from None


def _coordinates(lines: list[str], linenos: list[int], path: str) -> np.ndarray:
    """Coordinates (n, 3) in nm, float32, of ATOM/HETATM lines; mdtraj's rounding."""
    try:
        angstrom = np.array([(s[30:38], s[38:46], s[46:54]) for s in lines], dtype=np.float64)
    except ValueError:
        angstrom = None
    if angstrom is None or not np.all(np.isfinite(angstrom)):
        for line, lineno in zip(lines, linenos, strict=True):
            _check_coordinate_line(line, lineno, path)
        raise PDBFormatError(f"{path}: unreadable coordinates")  # pragma: no cover
    # mdtraj parses to float64 Angstrom, converts to nm, then stores float32.
    return (angstrom / 10.0).astype(np.float32)


def _check_coordinate_line(line: str, lineno: int, path: str) -> None:
    body = line.rstrip("\r\n")
    record = body[:6].strip()
    if len(body) < 54:
        raise PDBFormatError(
            f"{path}, line {lineno}: {record} record is truncated after column {len(body)} "
            f"(x, y, z need columns 31-54): {body!r}"
        )
    for label, field in (("x", body[30:38]), ("y", body[38:46]), ("z", body[46:54])):
        try:
            value = float(field)
        except ValueError:
            value = None
        if value is None or not np.isfinite(value):
            raise PDBFormatError(
                f"{path}, line {lineno}: {record} record has an unreadable {label} coordinate "
                f"{field!r} in columns 31-54 {body[30:54]!r}"
            )


def _check_conect_line(line: str, lineno: int, path: str) -> None:
    """A CONECT record names its atom in columns 7-11 (mdtraj fails on one that does not)."""
    if not line[6:11].strip():
        raise PDBFormatError(
            f"{path}, line {lineno}: CONECT record has no atom serial (columns 7-11)"
        )


class _PDBModels:
    """Iterate over the models of a PDB file: (coordinate lines, their line numbers)."""

    def __init__(self, path: str):
        self.path = path
        self.header: list[str] = []  # every line before the first model ends

    def __iter__(self) -> Iterator[tuple[list[str], list[int], int]]:
        lines: list[str] = []
        linenos: list[int] = []
        in_first = True
        last = 0
        for lineno, line in _lines(self.path):
            last = lineno
            record = line[:6]
            if in_first:
                self.header.append(line)
                if record == "CONECT":
                    _check_conect_line(line, lineno, self.path)
            if record in _COORD_RECORDS:
                if len(line.rstrip("\r\n")) < 54:
                    _check_coordinate_line(line, lineno, self.path)
                lines.append(line)
                linenos.append(lineno)
            elif record.startswith("ENDMDL") or (record.startswith("MODEL") and lines):
                if lines:
                    yield lines, linenos, lineno
                lines, linenos = [], []
                in_first = False
        if lines:
            yield lines, linenos, last


def _conect_lines(path: str, header: list[str]) -> list[str]:
    """CONECT records after the first model (files put them after the last one)."""
    skip = len(header)
    conect = []
    for number, line in _lines(path):
        if number > skip and line.startswith("CONECT"):
            _check_conect_line(line, number, path)
            conect.append(line)
    return conect


def _load_text(lines, path: str, what: str, prefix: str) -> md.Trajectory:
    """mdtraj's reading of PDB `lines` (decoded text), through a temporary file."""
    fd, tmp = tempfile.mkstemp(suffix=".pdb", prefix=prefix)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            # every line ends with a newline: mdtraj cuts the last character of each
            handle.writelines(ln if ln.endswith("\n") else ln + "\n" for ln in lines)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            return md.load_pdb(tmp)
    except ValueError as exc:
        raise PDBFormatError(f"{path}: mdtraj cannot read {what}: {exc}") from exc
    finally:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)


def _load_first_model(header: list[str], path: str) -> md.Trajectory:
    """mdtraj's reading of the header and first model: topology, box, bonds."""
    lines = [*header, *_conect_lines(path, header), "\nEND\n"]
    return _load_text(lines, path, "the first model", ".torsionkit-model1-")


def _load_whole(path: str) -> md.Trajectory:
    """mdtraj's reading of the whole file, from decoded text (no byte-order mark)."""

    def lines():
        for number, line in _lines(path):
            if line.startswith("CONECT"):
                _check_conect_line(line, number, path)
            yield line

    return _load_text(lines(), path, "it", ".torsionkit-whole-")


def pdb_topology(path: str) -> md.Topology:
    """The topology of a PDB file (its first model), its coordinate lines checked.

    Raises
    ------
    PDBFormatError
        For a broken line of the first model (names the line), or no atoms.
    """
    models = _PDBModels(path)
    for lines, linenos, _ in models:
        _coordinates(lines, linenos, path)
        break
    else:
        raise PDBFormatError(f"{path}: no ATOM or HETATM records")
    return _load_first_model(models.header, path).topology


def _scan_pdb(path: str) -> None:
    """Check every coordinate line of a PDB file; raises naming the first bad line."""
    for lineno, line in _lines(path):
        if line[:6] in _COORD_RECORDS:
            _check_coordinate_line(line, lineno, path)


def iter_pdb(path: str, chunk: int) -> Iterator[md.Trajectory]:
    models = _PDBModels(path)
    iterator = iter(models)
    try:
        lines, linenos, _ = next(iterator)
    except StopIteration:
        raise PDBFormatError(f"{path}: no ATOM or HETATM records") from None
    xyz0 = _coordinates(lines, linenos, path)
    first = _load_first_model(models.header, path)
    n_atoms = first.n_atoms
    if first.n_atoms != len(lines) or not np.array_equal(first.xyz[0], xyz0):
        # Alternate locations or atoms out of residue order: mdtraj's reader
        # drops or reorders lines, so line-by-line parsing would not match it.
        # Check the lines, then let mdtraj read the whole file.
        iterator.close()
        _scan_pdb(path)
        traj = _load_whole(path)
        for start in range(0, traj.n_frames, chunk):
            yield traj[start : start + chunk]
        return
    topology = first.topology
    box = (first.unitcell_lengths, first.unitcell_angles)
    frames = [xyz0]
    n_models = 1

    def emit(frames, first_index):
        xyz = np.stack(frames)
        n = len(frames)
        return md.Trajectory(
            xyz,
            topology,
            time=np.arange(first_index, first_index + n, dtype=np.float64),
            unitcell_lengths=None if box[0] is None else np.repeat(box[0][:1], n, axis=0),
            unitcell_angles=None if box[1] is None else np.repeat(box[1][:1], n, axis=0),
        )

    emitted = 0
    for lines, linenos, end_line in iterator:
        n_models += 1
        if len(lines) != n_atoms:
            raise PDBFormatError(
                f"{path}, line {end_line}: model {n_models} has {len(lines)} atoms, "
                f"model 1 has {n_atoms}"
            )
        frames.append(_coordinates(lines, linenos, path))
        if len(frames) == chunk:
            yield emit(frames, emitted)
            emitted += len(frames)
            frames = []
    if frames:
        yield emit(frames, emitted)
