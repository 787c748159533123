"""Options and loaders shared by the subcommands.

Input files are read through :mod:`torsionkit.io`, so a broken PDB
is reported with its file name and line number, whichever subcommand reads it.
"""

from __future__ import annotations

import argparse

from torsionkit import config
from torsionkit._validation import plural
from torsionkit.cli import CommandError
from torsionkit.errors import InputError

__all__ = [
    "DefaultsHelpFormatter",
    "add_forcefield_option",
    "add_input_options",
    "add_stream_options",
    "check_structure_output",
    "count",
    "is_molecule_file",
    "load_frame",
    "load_structure",
    "load_trajectory",
    "make_forcefield",
    "molecule_of",
    "needs_molecule_file",
    "parse_quartet",
    "several_molecules",
    "write_structures",
]

FORCEFIELDS = ("steric", "amber14", "mmff94", "mmff94s")
#: The force fields typed by RDKit, which need a molecule file's chemistry.
MMFF = ("mmff94", "mmff94s")


class DefaultsHelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """``--help`` with each option's default, where it has one its help does not already give."""

    def _get_help_string(self, action):
        text = action.help or ""
        default = action.default
        if default is None or default is False or default == argparse.SUPPRESS or "default" in text:
            return text
        return super()._get_help_string(action)


def count(minimum: int, maximum: int | None = None):
    """An argparse `type`: an integer in [minimum, maximum], checked as the option is read.

    The error then names the option (``argument --steps: must be at least 0,
    got -5``), not the Python argument the value is passed to.
    """

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be an integer, got {text!r}") from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be at least {minimum}, got {value}")
        if maximum is not None and value > maximum:
            raise argparse.ArgumentTypeError(f"must be at most {maximum}, got {value}")
        return value

    return parse


def add_input_options(parser: argparse.ArgumentParser, *, infer_bonds: bool = False) -> None:
    """IN and --top (and --infer-bonds, for subcommands that build a Molecule)."""
    parser.add_argument(
        "input",
        metavar="IN",
        help="structure or trajectory (any mdtraj format), or a molecule (.sdf, .mol, .mol2)",
    )
    parser.add_argument("--top", metavar="TOP", help="topology for inputs without one (XTC, DCD)")
    if infer_bonds:
        parser.add_argument(
            "--infer-bonds",
            choices=("missing", "all", "none"),
            default="missing",
            help="bonds from distances (covalent radii): for atoms mdtraj gave none (and the "
            "atoms of a ligand whose CONECT records list some bonds only, and each hydrogen "
            "left without a bond), for all atoms, or never",
        )


def add_stream_options(parser: argparse.ArgumentParser) -> None:
    """IN... and --top, --stride, --frames and --chunk, for the streamed subcommands."""
    parser.add_argument("inputs", nargs="+", metavar="IN", help="trajectory files, in order")
    parser.add_argument("--top", help="topology for inputs without one (XTC, DCD, ...)")
    parser.add_argument("--stride", type=count(1), default=1, help="keep every N-th frame")
    parser.add_argument(
        "--frames",
        metavar="START:STOP",
        help="zero-based frame range over the concatenated inputs, STOP exclusive",
    )
    parser.add_argument("--chunk", type=count(1), default=1000, help="frames in memory at a time")


def add_forcefield_option(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--forcefield",
        choices=FORCEFIELDS,
        default=None,
        help="energy model: mmff94 (the default for .sdf/.mol/.mol2 input; RDKit types the "
        "atoms), mmff94s, steric (the default otherwise), or amber14 (OpenMM, standard residues)",
    )


def make_forcefield(name: str | None, frame, molecule):
    """The ForceField that ``--forcefield NAME`` asks for (None: the input's default)."""
    from torsionkit.forcefield import ForceField

    chemistry = getattr(molecule, "chemistry", None)
    if name is None:
        name = "mmff94" if chemistry is not None else "steric"
    if name in MMFF and chemistry is None:
        raise needs_molecule_file(name)
    if name == "amber14":
        return ForceField.from_openmm_xml(frame.topology, "amber14-all.xml")
    if name in MMFF:
        return ForceField.mmff94(molecule, variant="MMFF94" if name == "mmff94" else "MMFF94s")
    return ForceField.steric(molecule)


def check_structure_output(path: str, name: str, *, sdf: bool = True, **rules) -> bool:
    """Whether `path` is written as an SD file; checks that it can be written, before the work.

    With `sdf` (the input is a molecule) a ``.sdf`` path is written through
    RDKit, which must be installed; any other path follows the rules of
    :func:`torsionkit.io.check_output_format` (`rules`: ``n_frames``,
    ``has_box``), its message naming ``.sdf`` too.
    """
    from pathlib import Path

    from torsionkit.io import check_output_format
    from torsionkit.io.molfiles import require_rdkit

    if sdf and Path(path).suffix.lower() == ".sdf":
        require_rdkit(f"writing {path!r}")
        return True
    also = ".sdf (molecules, through RDKit)" if sdf else ""
    check_output_format(path, name, also=also, **rules)
    return False


def molecule_of(rdmol, where: str):
    """``torsionkit.from_rdkit(rdmol)``, its input errors prefixed with `where` (the file)."""
    from torsionkit import from_rdkit

    try:
        return from_rdkit(rdmol)
    except InputError as exc:
        raise InputError(f"{where}: {exc}") from None


def needs_molecule_file(name: str, where: str = "") -> CommandError:
    """The error of ``--forcefield mmff94`` (`name`) on an input without chemistry."""
    return CommandError(
        f"{where}--forcefield {name} needs the bond orders and charges of a molecule file: "
        "give an .sdf, .mol or .mol2 input (or use --forcefield steric or amber14)"
    )


def is_molecule_file(path) -> bool:
    """Whether `path` is read through RDKit (.sdf, .mol, .mol2)."""
    from pathlib import Path

    from torsionkit.io.molfiles import MOLECULE_EXTS

    return Path(path).suffix.lower() in MOLECULE_EXTS


def several_molecules(path) -> bool:
    """Whether `path` is a molecule file with more than one record (many molecules)."""
    from pathlib import Path

    from torsionkit.io.molfiles import count_records

    return is_molecule_file(path) and Path(path).is_file() and count_records(path, 2) > 1


def load_structure(path: str, top=None, frame: int | None = 0, record=None):
    """(trajectory, molecule or None) of `path`: frame `frame` (None: every frame).

    Molecule files (.sdf, .mol, .mol2) are read through RDKit, with their
    bond orders and charges, as one molecule whose conformers are the frames;
    the molecule is then that of :func:`torsionkit.from_rdkit`. `record` (a
    :class:`~torsionkit.io.molfiles.MolRecord` of `path`, as a batch task
    gets it) picks one record of a file of many. Other files go through
    mdtraj and give no molecule (the caller builds one).
    """
    if not is_molecule_file(path):
        if frame is None:
            return load_trajectory(path, top), None
        return load_frame(path, top, frame), None
    from torsionkit import from_rdkit
    from torsionkit.io.molfiles import read_molecules, read_record

    where = path
    if record is not None:
        first = read_record(path, record)
        where = f"{path} record {record.index} ({record.title!r})"
    else:
        records = read_molecules(path)
        first = next(records, None)
        if first is None:
            raise InputError(f"{path}: no molecule")
        if next(records, None) is not None:
            # the commands run a file of many molecules as a batch before reading it
            raise CommandError(f"{path} holds several molecules; this command takes one")
    # A batch task's errors are named by the batch (its input and record).
    traj, molecule = from_rdkit(first) if record is not None else molecule_of(first, path)
    if frame is None:
        return traj, molecule
    if frame < 0 or frame >= traj.n_frames:
        raise CommandError(
            f"{where} has {plural(traj.n_frames, 'conformer')}: there is no frame {frame}"
        )
    return traj[frame], molecule


def write_structures(path: str, traj, molecule, energies=None, properties=None) -> None:
    """Write `traj` to `path`: an SD file through RDKit (with energies and `properties`,
    one value per frame), else mdtraj's format (`energies` and `properties` unused)."""
    from pathlib import Path

    from torsionkit.io import atomic_output, write_trajectory

    if Path(path).suffix.lower() == ".sdf":
        from torsionkit import to_rdkit
        from torsionkit.io.molfiles import write_sdf

        write_sdf(path, to_rdkit(traj, molecule), energies, properties=properties)
        return
    with atomic_output(path, "-o") as tmp:
        write_trajectory(traj, tmp, path)


def parse_quartet(text: str, option: str = "--torsion") -> list[int]:
    """Four zero-based atom indices from ``"i j k l"`` (spaces or commas)."""
    fields = text.replace(",", " ").split()
    try:
        quartet = [int(f) for f in fields]
    except ValueError:
        raise CommandError(
            f'{option} {text!r}: expected four integer atom indices, e.g. "4 6 8 14"'
        ) from None
    if len(quartet) != 4:
        raise CommandError(f"{option} {text!r}: expected four atom indices, got {len(quartet)}")
    if min(quartet) < 0:
        raise CommandError(f"{option} {text!r}: atom indices are zero-based and not negative")
    return quartet


def load_trajectory(path: str, top=None):
    """Every frame of `path`, with errors that name the file (and PDB line)."""
    import mdtraj as md

    from torsionkit.io import iter_chunks, open_input

    topology, _ = open_input(path, top)
    # chunks sized by memory, not frame count: a 47,000-atom frame is 0.5 MB
    chunk = max(1, config.READ_CHUNK_BYTES // (12 * max(1, topology.n_atoms)))
    chunks = [c for c in iter_chunks(path, topology, chunk) if c.n_frames]
    if not chunks:
        raise InputError(f"{path}: no frames")
    return chunks[0] if len(chunks) == 1 else md.join(chunks, check_topology=False)


def load_frame(path: str, top=None, frame: int = 0):
    """Frame `frame` of `path`, streamed (the rest of the file is not kept in memory)."""
    from torsionkit.io import iter_chunks, open_input

    if frame < 0:
        raise CommandError(f"--frame must be >= 0, got {frame}")
    topology, _ = open_input(path, top)
    seen = 0
    for chunk in iter_chunks(path, topology, 1000):
        if frame < seen + chunk.n_frames:
            return chunk[frame - seen]
        seen += chunk.n_frames
    raise CommandError(f"{path} has {plural(seen, 'frame')}: there is no frame {frame}")
