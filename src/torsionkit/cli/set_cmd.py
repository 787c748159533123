"""``torsionkit set``: set (or turn) torsions in every frame and write the result."""

from __future__ import annotations

from torsionkit._validation import plural
from torsionkit.cli import CommandError
from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch, run_batch
from torsionkit.cli._common import (
    DefaultsHelpFormatter,
    add_input_options,
    check_structure_output,
    load_structure,
    parse_quartet,
    write_structures,
)

__all__ = ["register"]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "set",
        help="set torsions to given angles in every frame",
        description="Set each --torsion to its --angle (degrees) in every frame and write all "
        "frames to OUT (any format mdtraj writes, or .sdf: one record per frame or conformer). "
        "Only the moving side changes; bond lengths "
        "and angles are kept. Atom indices are zero-based, as `torsionkit torsions` lists them. "
        "The output appears only if the whole run succeeds. An SDF of several molecules is a "
        "batch, one task per record.",
        formatter_class=DefaultsHelpFormatter,
    )
    add_input_options(parser, infer_bonds=True)
    parser.add_argument(
        "--torsion",
        action="append",
        required=True,
        metavar='"I J K L"',
        help="zero-based atom quartet; repeat for several (set in the order given)",
    )
    parser.add_argument(
        "--angle",
        action="append",
        required=True,
        type=float,
        metavar="DEG",
        help="target angle in degrees, one per --torsion",
    )
    parser.add_argument(
        "--rotate", action="store_true", help="turn by --angle instead of setting to it"
    )
    parser.add_argument(
        "--move",
        choices=("last", "smaller"),
        default="last",
        help="which side turns: that of atom l, or the one with fewer atoms",
    )
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help="output file")
    add_batch_options(parser, BatchSpec("set", per_input={"output": "trajectory"}))
    parser.set_defaults(func=run)


def run(args) -> int:
    import numpy as np

    import torsionkit as tk
    from torsionkit.io import check_outputs

    quartets = [parse_quartet(text) for text in args.torsion]
    if len(args.angle) != len(quartets):
        raise CommandError(
            f"give one --angle per --torsion: got {len(quartets)} torsions and "
            f"{len(args.angle)} angles"
        )
    if not all(np.isfinite(args.angle)):
        raise CommandError(f"--angle must be finite, got {args.angle}")
    if is_batch(args):
        return run_batch(args, single=run)
    to_sdf = check_structure_output(args.output, "-o")
    check_outputs(inputs={"IN": args.input, "--top": args.top}, outputs={"-o": args.output})
    traj, mol = load_structure(args.input, args.top, frame=None, record=args.record)
    if not to_sdf:
        check_structure_output(
            args.output, "-o", n_frames=traj.n_frames, has_box=traj.unitcell_vectors is not None
        )
    if mol is None:
        mol = tk.Molecule.from_trajectory(traj, infer_bonds=args.infer_bonds)
    torsions = mol.torsions(np.array(quartets, dtype=np.int64), move=args.move)
    move = tk.rotate_dihedrals if args.rotate else tk.set_dihedrals
    move(traj, torsions, np.array(args.angle), inplace=True, molecule=mol)
    write_structures(args.output, traj, mol)
    verb = "turned" if args.rotate else "set"
    print(
        f"torsionkit set: {verb} {plural(len(torsions), 'torsion')} in "
        f"{plural(traj.n_frames, 'frame')}; "
        f"wrote {args.output}"
    )
    return 0
