"""``torsionkit prep``: clean and reduce trajectories, streamed chunk by chunk."""

from __future__ import annotations

from torsionkit.cli import CommandError
from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch, run_batch
from torsionkit.cli._common import DefaultsHelpFormatter, add_stream_options, check_structure_output

__all__ = ["register"]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "prep",
        help="clean, reduce and convert trajectories (streamed)",
        description="Concatenate trajectories (topologies must agree), keep a frame range and "
        "stride, make molecules whole, superpose, keep an atom selection, and write any format "
        "mdtraj writes. Memory is bounded by --chunk; the output appears only when the run "
        "succeeds. A molecule file (.sdf, .mol, .mol2) is one molecule whose conformers are the "
        "frames; it can also be written as .sdf (bonds between the kept atoms as they were). An "
        "SDF of several molecules is a batch, one task per record: -o 'out/{index}.sdf'. "
        "An .xtc or .dcd output has no topology: the same command with -o OUT.pdb "
        "--frames 0:1 writes the kept atoms' topology.",
        formatter_class=DefaultsHelpFormatter,
    )
    add_stream_options(parser)
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="output trajectory; the format follows the extension (.sdf for molecule inputs)",
    )
    parser.add_argument(
        "--select",
        metavar="SELECTION",
        help='mdtraj selection of the atoms to keep, e.g. "protein"',
    )
    parser.add_argument(
        "--strip-solvent",
        action="store_true",
        help="drop water and ions (as mdtraj's remove_solvent)",
    )
    parser.add_argument("--strip-hydrogens", action="store_true", help="drop hydrogen atoms")
    parser.add_argument(
        "--make-whole", action="store_true", help="make molecules whole across the periodic box"
    )
    parser.add_argument(
        "--superpose",
        metavar="SELECTION",
        help="superpose every frame on these atoms of the reference",
    )
    parser.add_argument(
        "--reference",
        metavar="REF",
        help="structure to superpose onto (default: the first output frame); a PDB of "
        "the solute alone is fine, --superpose picks the same atoms in both",
    )
    add_batch_options(
        parser,
        BatchSpec(
            "prep", inputs="inputs", per_input={"output": "trajectory"}, sdf_of_molecules_only=True
        ),
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    if is_batch(args):
        return run_batch(args, single=run)
    import torsionkit as tk
    from torsionkit.cli._molecules import molecule_input, molecule_prep
    from torsionkit.io import check_outputs

    molecule = molecule_input(args)
    check_structure_output(args.output, "-o", sdf=molecule is not None)
    check_outputs(
        inputs={"IN": args.inputs, "--top": args.top, "--reference": args.reference},
        outputs={"-o": args.output},
    )
    if molecule is not None:
        if args.reference is not None and args.superpose is None:
            raise CommandError("--reference is only used with --superpose: give a selection")
        print(f"torsionkit prep: {molecule_prep(args, molecule)}")
        return 0
    summary = tk.prep(
        args.inputs,
        args.output,
        top=args.top,
        select=args.select,
        strip_solvent=args.strip_solvent,
        strip_hydrogens=args.strip_hydrogens,
        make_whole=args.make_whole,
        superpose=args.superpose,
        reference=args.reference,
        stride=args.stride,
        frames=args.frames,
        chunk=args.chunk,
    )
    print(f"torsionkit prep: {summary}")
    return 0
