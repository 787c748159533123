"""``torsionkit torsions``: list the rotatable (or named) torsions of a structure."""

from __future__ import annotations

import sys

from torsionkit._validation import plural
from torsionkit.cli._common import DefaultsHelpFormatter, add_input_options, load_structure

__all__ = ["register"]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "torsions",
        help="list the rotatable torsions (index, atoms, value in frame 0)",
        description="List the rotatable torsions of a structure: single, non-ring bonds whose "
        "atoms each have another neighbour and are not linear (RDKit's non-strict "
        "definition), with their atoms and current value in frame 0 (degrees). The index "
        "quartets are what `torsionkit set --torsion` takes. An SDF of several molecules gets "
        "one table per record; a record RDKit cannot read is reported on stderr by its number "
        "and title, and the others are listed (exit status 1).",
        formatter_class=DefaultsHelpFormatter,
    )
    add_input_options(parser, infer_bonds=True)
    parser.add_argument(
        "--named",
        metavar="NAME",
        choices=("phi", "psi", "omega", "chi1", "chi2", "chi3", "chi4", "chi5"),
        help="list this named torsion (mdtraj's definition) instead",
    )
    parser.add_argument(
        "--exclude-hydrogen-rotors",
        action="store_true",
        help="leave out methyl, hydroxyl and amine rotors (only H beyond one end)",
    )
    parser.add_argument(
        "--exclude-amides", action="store_true", help="leave out amide (peptide) C-N bonds"
    )
    parser.add_argument(
        "--move",
        choices=("last", "smaller"),
        default="last",
        help="which side the n_moving column counts",
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    from torsionkit.cli._common import several_molecules

    if not several_molecules(args.input):
        return _list(args, args.input, None)
    from torsionkit.errors import TorsionkitError
    from torsionkit.io.molfiles import iter_records

    failed = 0
    for n, record in enumerate(iter_records(args.input)):
        name = record.label(args.input)
        try:
            if record.error is not None:
                raise record.error
            if n:
                try:
                    print(file=sys.stdout)
                except BrokenPipeError:
                    return _reader_left()
            _list(args, name, record)
        except TorsionkitError as exc:
            failed += 1
            print(f"torsionkit torsions: {name} failed: {exc}", file=sys.stderr)
    return 1 if failed else 0


def _list(args, name: str, record) -> int:
    """The table of one molecule: `args.input`, or `record` of it, titled `name`."""
    import torsionkit as tk

    # the table is of frame 0
    traj, mol = load_structure(args.input, args.top, frame=0, record=record)
    if mol is None:
        mol = tk.Molecule.from_trajectory(traj, infer_bonds=args.infer_bonds)
    if args.named:
        ts = mol.named_torsions(args.named, move=args.move)
        _note_left_out(mol, args.named, ts)
    else:
        ts = mol.rotatable_torsions(
            exclude_hydrogen_rotors=args.exclude_hydrogen_rotors,
            exclude_amides=args.exclude_amides,
            move=args.move,
        )
    values = tk.compute_dihedrals(traj[0], ts.quartets)[0] if len(ts) else []
    try:
        _print_table(name, traj, mol, ts, values, sys.stdout)
    except BrokenPipeError:
        return _reader_left()
    return 0


def _note_left_out(mol, name: str, ts) -> None:
    """Say on stderr which of mdtraj's `name` torsions cannot turn (ring bonds), if any."""
    import numpy as np

    # by the turned bond: a move="smaller" quartet may run the other way
    kept = {frozenset(q[1:3]) for q in np.asarray(ts.quartets).tolist()}
    left = [q for q in mol.named_quartets(name).tolist() if frozenset(q[1:3]) not in kept]
    if left:
        shown = ", ".join(f"{name}:{mol.topology.atom(q[2]).residue}" for q in left[:5])
        more = f" and {len(left) - 5} more" if len(left) > 5 else ""
        print(
            f"torsionkit torsions: note: not listed, {plural(len(left), name + ' torsion')} that "
            f"cannot turn (a ring bond, as proline's phi, or a chain break): {shown}{more}",
            file=sys.stderr,
        )


def _reader_left() -> int:
    """`torsionkit torsions big.pdb | head`: the reader left, which is not an error;
    point stdout at devnull so the exit-time flush stays quiet."""
    import os

    os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
    return 0


def _print_table(name, traj, mol, ts, values, out) -> None:
    atoms = list(traj.topology.atoms)
    print(
        f"# {plural(len(ts), 'torsion')} of {name}: {mol.n_atoms} atoms, {len(mol.bonds)} bonds "
        f"({len(mol.rings)} on rings); value in frame 0, degrees",
        file=out,
    )
    print(
        f"{'index':>5}  {'i j k l':<23}  {'atoms':<40}  {'label':<22}  {'value':>8}  "
        f"{'n_moving':>8}",
        file=out,
    )
    for t in range(len(ts)):
        quartet = ts.quartets[t].tolist()
        names = "-".join(atoms[a].name for a in quartet)
        residue = atoms[quartet[2]].residue
        value = values[t]
        print(
            f"{t:>5}  {' '.join(str(a) for a in quartet):<23}  {names + ' ' + str(residue):<40}  "
            f"{ts.labels[t]:<22}  {value:>8.2f}  {ts.offsets[t + 1] - ts.offsets[t]:>8}",
            file=out,
        )
    out.flush()
