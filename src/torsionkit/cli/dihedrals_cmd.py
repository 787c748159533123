"""``torsionkit dihedrals``: a per-frame table of dihedral angles, streamed."""

from __future__ import annotations

from torsionkit._validation import plural
from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch, run_batch
from torsionkit.cli._common import DefaultsHelpFormatter, add_stream_options

__all__ = ["register"]


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "dihedrals",
        help="table of dihedral angles per frame (CSV or NPZ), optional plot",
        description="Measure dihedral angles (degrees, -180..180) in every frame, chunk by "
        "chunk, into a table with labelled columns (phi:ALA2; phi:B:ALA2 where chains are "
        "numbered alike). Named torsions use mdtraj's atom definitions. A molecule file "
        "(.sdf, .mol, .mol2) is one molecule whose conformers are the frames, with its own "
        "bonds; an SDF of several molecules is a batch, one task per record, into one table "
        "(a 'file' column names each record) or, with a pattern -o 'out/{index}.csv', one "
        "table each (molecules with different torsions).",
        formatter_class=DefaultsHelpFormatter,
    )
    add_stream_options(parser)
    which = parser.add_mutually_exclusive_group(required=True)
    which.add_argument(
        "--named", metavar="NAMES", help="comma-separated: phi,psi,omega,chi1,chi2,chi3,chi4,chi5"
    )
    which.add_argument(
        "--rotatable", action="store_true", help="every rotatable torsion of the molecule"
    )
    which.add_argument(
        "--torsion",
        action="append",
        metavar='"I J K L"',
        help="zero-based atom quartet (repeat for several)",
    )
    parser.add_argument(
        "-o", "--output", required=True, metavar="OUT", help="table file, .csv or .npz"
    )
    parser.add_argument(
        "--plot", metavar="PNG", help="Ramachandran plot (phi/psi) or histograms; needs matplotlib"
    )
    add_batch_options(
        parser, BatchSpec("dihedrals", inputs="inputs", combined="output", not_in_batch=("plot",))
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    if is_batch(args):
        return run_batch(args, single=run)
    import torsionkit as tk
    from torsionkit.cli._molecules import molecule_input, molecule_table
    from torsionkit.dihedrals import check_plot_path, check_table_path
    from torsionkit.io import Transaction, check_outputs

    check_table_path(args.output)
    if args.plot is not None:
        check_plot_path(args.plot)  # fail before the work, not after it
    check_outputs(
        inputs={"IN": args.inputs, "--top": args.top},
        outputs={"-o": args.output, "--plot": args.plot},
    )
    molecule = molecule_input(args)
    if molecule is not None:
        table = molecule_table(args, molecule)
    else:
        table = tk.dihedral_table(
            args.inputs,
            None,
            top=args.top,
            named=args.named,
            rotatable=args.rotatable,
            torsions=args.torsion,
            stride=args.stride,
            frames=args.frames,
            chunk=args.chunk,
        )
    # Table and plot are renamed into place together, after both are written.
    with Transaction() as transaction:
        tmp = transaction.add(args.output, "-o")
        plot_tmp = None if args.plot is None else transaction.add(args.plot, "--plot")
        table.save(tmp)
        if plot_tmp is not None:
            table.plot(plot_tmp)
    plot = f" and {args.plot}" if args.plot else ""
    print(
        f"torsionkit dihedrals: {plural(len(table.labels), 'torsion')} x "
        f"{plural(len(table), 'frame')} "
        f"to {args.output}{plot}"
    )
    return 0
