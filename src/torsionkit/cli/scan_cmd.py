"""``torsionkit scan``: rigid or relaxed dihedral scans from the command line."""

from __future__ import annotations

import argparse
from pathlib import Path

from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch, run_batch
from torsionkit.cli._common import (
    add_forcefield_option,
    add_input_options,
    check_structure_output,
    count,
    load_structure,
    make_forcefield,
    parse_quartet,
    write_structures,
)
from torsionkit.errors import InputError

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  torsionkit scan data/dipeptide.pdb --named phi:2 --named psi:2 --spacing 15 \\
      -o scan.dcd --csv scan.csv --plot scan.png
  torsionkit scan mol.pdb --torsion "4 6 8 14" --range -90 90 --relax --forcefield amber14 \\
      --csv scan.csv
  torsionkit scan data/ligands/ibuprofen.sdf --torsion "0 1 3 4" --spacing 30 -o scan.sdf
  torsionkit scan start1.pdb start2.pdb --named phi:2 --csv 'scans/{stem}.csv' --workers 2

Grid angles are -180 + k * spacing (spacing must divide 360), within --range
LO HI if given (hi above 180 wraps: --range 150 210). Energies in kJ/mol.
-o ending in .sdf writes one SD record per grid point, with the angles as
properties "<label> (deg)" and the energy as torsionkit_energy_kj_mol.
An SDF of several molecules is a batch, one task per record (see below).
"""


class _TorsionSpec(argparse.Action):
    """Collect --torsion and --named in the order given: they are the grid axes."""

    def __call__(self, parser, namespace, values, option_string=None):
        specs = list(getattr(namespace, self.dest, None) or [])
        specs.append((self.const, values))
        setattr(namespace, self.dest, specs)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "scan",
        help="rigid or relaxed dihedral scan over a grid of angles",
        description="Scan one or more torsions over a grid (TorsionDrive convention), "
        "rigidly or with the other rotatable torsions relaxed; write the conformers, "
        "a table of energies and a plot.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_input_options(parser)
    parser.add_argument(
        "--torsion",
        dest="torsions",
        action=_TorsionSpec,
        const="quartet",
        metavar='"I J K L"',
        help="zero-based atom indices of a torsion to scan (repeatable)",
    )
    parser.add_argument(
        "--named",
        dest="torsions",
        action=_TorsionSpec,
        const="named",
        metavar="NAME:RES",
        help="a named backbone/side-chain torsion, e.g. phi:2, psi:ALA2, or phi:B:ALA2 in "
        "chain B (repeatable)",
    )
    parser.add_argument(
        "--spacing",
        type=float,
        nargs="+",
        default=[15.0],
        metavar="DEG",
        help="grid spacing in degrees, one for all torsions or one each (default 15)",
    )
    parser.add_argument(
        "--range",
        dest="ranges",
        type=float,
        nargs=2,
        action="append",
        metavar=("LO", "HI"),
        help="window of angles, once for all torsions or once per torsion in order",
    )
    parser.add_argument(
        "--relax", action="store_true", help="optimise the other rotatable torsions"
    )
    add_forcefield_option(parser)
    parser.add_argument(
        "-o", "--output", help="conformers, one frame per grid point (.sdf or any mdtraj format)"
    )
    parser.add_argument("--csv", help="table of angles and energies")
    parser.add_argument("--json", help="angles and energies as JSON")
    parser.add_argument("--plot", help="1-D profile or 2-D heat map (needs matplotlib)")
    parser.add_argument(
        "--frame", type=count(0), default=0, help="frame of IN to start from (default 0)"
    )
    parser.add_argument(
        "--seed", type=count(0), default=0, help="seed of the relaxation (default 0)"
    )
    parser.add_argument(
        "--energy-upper-limit",
        type=float,
        metavar="KJ",
        help="relaxed scans: points this far above the minimum do not seed neighbours",
    )
    parser.add_argument(
        "--allow-large-grid", action="store_true", help="run grids above the point limit"
    )
    add_batch_options(
        parser,
        BatchSpec(
            "scan",
            per_input={"output": "trajectory", "csv": "file", "json": "file", "plot": "file"},
            seed="seed",
        ),
    )
    parser.set_defaults(func=run)


def _named(molecule, text: str):
    """The one torsion ``NAME:[CHAIN:]RESIDUE`` names (``phi:2``, ``psi:ALA2``, ``phi:B:ALA2``).

    Every quartet mdtraj defines is matched, so one on a ring bond (proline's
    phi) is named with the reason it cannot turn, not reported missing.
    """
    name, sep, where = text.partition(":")
    if not sep or not name or not where:
        raise InputError(
            f"--named needs NAME:RESIDUE like phi:2, psi:ALA2 or phi:B:ALA2 (chain B), got {text!r}"
        )
    from torsionkit.topology.named import chain_id, chain_label, named_labels

    name = name.lower()
    try:
        quartets = molecule.named_quartets(name)
    except ValueError as exc:
        raise InputError(f"--named {text}: {exc}") from None
    chain, _, residue = where.rpartition(":")
    atoms = [molecule.topology.atom(int(q[2])) for q in quartets]
    labels = named_labels(molecule.topology, name, quartets)
    matches = [
        t
        for t, atom in enumerate(atoms)
        if _is_residue(atom.residue, residue) and chain.upper() in ("", chain_id(atom))
    ]
    if not matches:
        known = ", ".join(labels[:8]) + (" ..." if len(labels) > 8 else "") or "none"
        raise InputError(f"--named {text}: no {name} torsion in residue {where} (found: {known})")
    if len(matches) > 1:
        found = ", ".join(chain_label(name, atoms[t]) for t in matches)
        raise InputError(f"--named {text} is ambiguous ({found}); name the chain too, as in these")
    try:
        torsions = molecule.torsions(quartets[matches[0]])
    except ValueError as exc:
        raise InputError(f"--named {text}: {exc}") from None
    torsions.labels = [labels[matches[0]]]
    return torsions


def _is_residue(residue, text: str) -> bool:
    """Whether `text` names `residue`: ``ALA2`` (name and number) or ``2``."""
    return text.upper() == str(residue).upper() or text == str(residue.resSeq)


def _check_outputs(args) -> None:
    """Refuse, before any work, outputs that could not all be written."""
    from torsionkit.io import check_outputs

    options = {"-o": args.output, "--csv": args.csv, "--json": args.json, "--plot": args.plot}
    if not any(options.values()):
        raise InputError("nothing to write: give -o, --csv, --json or --plot")
    check_outputs(inputs={"IN": args.input, "--top": args.top}, outputs=options)
    if args.plot:
        from torsionkit.plot import check_image_path

        check_image_path(args.plot)
    _check_table_endings(args)


def _check_table_endings(args) -> None:
    """--csv and --json write their own formats: a name ending in another's is refused."""
    for option, name, ending in (("--csv", args.csv, ".csv"), ("--json", args.json, ".json")):
        suffix = Path(name).suffix.lower() if name else ""
        if suffix and suffix != ending:
            raise InputError(f"{option} {name!r} writes {ending[1:].upper()}: end it in {ending}")


def run(args) -> int | None:
    if is_batch(args):
        _check_table_endings(args)  # the patterns, once, not in every task
        return run_batch(args, single=run)
    from torsionkit.io import Transaction
    from torsionkit.scan import scan
    from torsionkit.topology import Molecule

    if not args.torsions:
        raise InputError("give the torsions to scan with --torsion or --named")
    _check_outputs(args)
    frame, molecule = load_structure(args.input, args.top, args.frame, args.record)
    if molecule is None:
        molecule = Molecule.from_trajectory(frame)
    torsions = [
        parse_quartet(value) if kind == "quartet" else _named(molecule, value)
        for kind, value in args.torsions
    ]
    n = len(torsions)
    if args.plot and n > 2:
        raise InputError(
            f"--plot draws a 1-D profile or a 2-D heat map; this scan has {n} torsions "
            f"(write --csv or --json instead)"
        )
    has_box = frame.unitcell_vectors is not None
    to_sdf = bool(args.output) and check_structure_output(args.output, "-o", has_box=has_box)
    if to_sdf:  # bond orders for the SDF: fail now, not after the scan
        from torsionkit import to_rdkit

        to_rdkit(frame, molecule)
    spacing = args.spacing[0] if len(args.spacing) == 1 else args.spacing
    ranges = None
    if args.ranges:
        if len(args.ranges) not in (1, n):
            raise InputError(f"give --range once for all torsions or once per torsion ({n})")
        ranges = [tuple(r) for r in args.ranges] * (n if len(args.ranges) == 1 else 1)
    forcefield = make_forcefield(args.forcefield, frame, molecule)
    result = scan(
        frame,
        torsions,
        spacing,
        ranges=ranges,
        forcefield=forcefield,
        relax=args.relax,
        energy_upper_limit=args.energy_upper_limit,
        seed=args.seed,
        molecule=molecule,
        allow_large_grid=args.allow_large_grid,
    )
    # All outputs or none: renamed into place together once every one is written
    # (the SD file last, after the others are in place).
    with Transaction() as transaction:
        if to_sdf:
            tmp = transaction.add(args.output, "-o")
            properties = {
                f"{label} (deg)": result.angles[:, t].tolist()
                for t, label in enumerate(result.labels)
            }
            properties["grid_point"] = range(result.n_points)
            write_structures(str(tmp), result.trajectory, molecule, result.energies, properties)
        result.write(
            output=None if to_sdf else args.output, csv=args.csv, json=args.json, plot=args.plot
        )
    low = result.minimum
    where = ", ".join(
        f"{label}={angle:g}" for label, angle in zip(result.labels, result.angles[low], strict=True)
    )
    kind = "relaxed" if result.relaxed else "rigid"
    print(
        f"{kind} scan, {result.n_points} points; lowest {_kj(result.energies[low])} kJ/mol "
        f"at {where}; highest {_kj(result.relative_energies.max())} kJ/mol above it"
    )


def _kj(energy: float) -> str:
    """An energy for the summary line: 3 decimals, or 4 significant digits once a clash is huge."""
    return f"{energy:.3f}" if abs(energy) < 1e7 else f"{energy:.4g}"
