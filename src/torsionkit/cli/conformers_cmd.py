"""``torsionkit conformers``: distinct low-energy conformers, written to SDF."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from torsionkit._validation import plural
from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch
from torsionkit.cli._common import (
    add_forcefield_option,
    check_structure_output,
    count,
    load_frame,
    make_forcefield,
    molecule_of,
    several_molecules,
)

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  torsionkit conformers data/ligands/imatinib.pdb -o imatinib_confs.sdf -n 30 --seed 1
  torsionkit conformers ligands.sdf -o confs.sdf --rmsd 0.1 --window 20
  torsionkit conformers data/ligands/ibuprofen.pdb -o confs.pdb
  torsionkit conformers library.sdf more.sdf -o confs.sdf -n 10 --workers 8 --failures bad.sdf

The search turns the rotatable torsions only (a hot Metropolis Monte Carlo
chain, then a short anneal and a greedy minimisation of each candidate in
torsion space): bond lengths, angles and ring conformations are those of IN
(or, for a flexible ring read through RDKit, of its ETKDG ring starts too).
Conformers are pruned by heavy-atom RMSD after optimal superposition, least
over the molecule's symmetries; --rmsd is in nm like every length in
torsionkit (0.05 nm = 0.5 Angstrom). Energies in kJ/mol.
Every record of an SDF input is searched; the output holds their conformers
in order, lowest energy first within each, with the energy as a property.
Several records (or several files) are a batch, one task per record, record
i (counted over all files from 0) searched with child i of SeedSequence(S):
each conformer also carries source_file, source_record (from 1) and
source_title. A record that cannot be read or searched is reported on stderr
and written, as it was, to --failures; the others are written (exit 1).
An output that does not end in .sdf is written by mdtraj (one molecule only).
A structure without bond orders (PDB) gets them from RDKit for the SDF
(neutral molecule); an SDF input keeps its own.
The same --seed gives the same file, bit for bit.
"""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "conformers",
        help="distinct low-energy conformers by torsion-space search, pruned by RMSD",
        description="Search the rotatable torsions for low-energy conformers, minimise "
        "them, and keep those that differ by more than --rmsd (nm, symmetry-aware).",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "input", metavar="IN", help="structure: .sdf/.mol/.mol2 or any format mdtraj reads"
    )
    parser.add_argument("--top", metavar="TOP", help="topology for inputs without one (XTC, DCD)")
    parser.add_argument("--frame", type=count(0), default=0, help="frame of IN to start from")
    parser.add_argument(
        "-o",
        "--output",
        required=True,
        metavar="OUT",
        help="conformers to write: .sdf, or any format mdtraj writes",
    )
    parser.add_argument(
        "-n", type=count(1), default=50, metavar="N", help="at most N conformers (default 50)"
    )
    parser.add_argument(
        "--rmsd",
        type=float,
        default=0.05,
        metavar="NM",
        help="prune at this heavy-atom RMSD in nm (default 0.05 nm = 0.5 Angstrom)",
    )
    parser.add_argument(
        "--window",
        type=float,
        default=None,
        metavar="KJ",
        help="keep conformers at most KJ kJ/mol above the lowest",
    )
    add_forcefield_option(parser)
    parser.add_argument(
        "--seed", type=count(0), default=0, metavar="S", help="random seed (default 0)"
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_batch_options(parser, BatchSpec("conformers", seed="seed"))
    for action in parser._actions:
        if action.dest == "failures":
            action.help = "write the records that failed here, as they were in the input"
    parser.set_defaults(func=run)


def _check_search_options(args) -> None:
    """The search's options, for one molecule and for a batch alike."""
    from torsionkit.batch.patterns import output_fields
    from torsionkit.cli import CommandError

    fields = output_fields(args.output, "-o")
    if fields:
        raise CommandError(
            f"-o {args.output!r}: conformers writes one file, not one per input (no "
            f"{{{sorted(fields)[0]}}}): every input's conformers in order, each record with "
            "its source_file and source_record"
        )
    if not math.isfinite(args.rmsd) or args.rmsd < 0:
        raise CommandError(f"--rmsd must be a non-negative length in nm, got {args.rmsd}")
    if args.window is not None and (not math.isfinite(args.window) or args.window < 0):
        raise CommandError(f"--window must be a non-negative energy in kJ/mol, got {args.window}")


def _check_options(args) -> None:
    from torsionkit.cli import CommandError

    _check_search_options(args)
    if not Path(args.input).exists():
        raise CommandError(f"input {args.input!r} does not exist")
    if Path(args.output).resolve() == Path(args.input).resolve():
        raise CommandError("output must not be the input file")


def _molecules(args):
    """(frame, molecule or None) for each molecule of the input."""
    from torsionkit.cli import CommandError
    from torsionkit.io.molfiles import MOLECULE_EXTS, read_molecules

    if Path(args.input).suffix.lower() not in MOLECULE_EXTS:
        yield load_frame(args.input, args.top, args.frame), None
        return
    for rdmol in read_molecules(args.input):
        traj, molecule = molecule_of(rdmol, args.input)
        if args.frame >= traj.n_frames:
            raise CommandError(
                f"{args.input}: a record has {plural(traj.n_frames, 'conformer')}: there is no "
                f"--frame {args.frame}"
            )
        yield traj[args.frame], molecule


def run(args) -> int:
    from torsionkit import Molecule, conformers, to_rdkit
    from torsionkit.cli import CommandError
    from torsionkit.conformers import check_molecule_size
    from torsionkit.conformers.result import write_sdf
    from torsionkit.io import atomic_output, check_outputs, write_trajectory

    batch = isinstance(args.input, list) and is_batch(args)  # one plain input: a path again
    if batch or several_molecules(args.input):
        return run_batch(args, args.input if batch else [args.input])
    _check_options(args)
    to_sdf = check_structure_output(args.output, "output")
    check_outputs(inputs={"IN": args.input, "--top": args.top}, outputs={"-o": args.output})
    results = []
    for frame, molecule in _molecules(args):
        check_molecule_size(frame)  # before the bond graph and bond orders of a whole box
        if molecule is None:
            molecule = Molecule.from_trajectory(frame)
        if to_sdf:  # bond orders for the SDF: fail now, not after the search
            to_rdkit(frame, molecule)
        forcefield = make_forcefield(args.forcefield, frame, molecule)
        results.append(
            conformers(
                frame,
                n=args.n,
                molecule=molecule,
                forcefield=forcefield,
                rmsd=args.rmsd,
                energy_window=args.window,
                seed=args.seed,
                progress=not args.no_progress,
            )
        )
    if not results:
        raise CommandError(f"{args.input}: no molecule")
    if to_sdf:
        write_sdf(args.output, results)
    elif len(results) > 1:
        raise CommandError(f"{args.input} holds {len(results)} molecules: write them to an .sdf")
    else:
        with atomic_output(args.output, "-o") as tmp:
            write_trajectory(results[0].trajectory, tmp, args.output)
    for n, res in enumerate(results):
        where = f"molecule {n + 1}: " if len(results) > 1 else ""
        print(f"{where}{_summary(res)}", file=sys.stdout)
    print(f"wrote {plural(sum(len(r) for r in results), 'conformer')} to {args.output}")
    return 0


def _check_batch(args, inputs: list[str]) -> None:
    from torsionkit.cli import CommandError
    from torsionkit.io import check_outputs
    from torsionkit.io.formats import check_uncompressed
    from torsionkit.io.molfiles import MOLECULE_EXTS, require_rdkit

    _check_search_options(args)
    if args.top is not None:
        raise CommandError("--top is for one trajectory input; a batch reads molecule files")
    for path in inputs:
        check_uncompressed(path)
        if Path(path).suffix.lower() not in MOLECULE_EXTS:
            raise CommandError(
                f"input {path!r}: a batch of conformer searches reads molecule files "
                f"({', '.join(MOLECULE_EXTS)}), one task per record"
            )
        if not Path(path).is_file():
            raise CommandError(f"input {path!r} does not exist")
    if Path(args.output).suffix.lower() != ".sdf":
        raise CommandError(f"-o {args.output!r}: the conformers of many molecules go to one .sdf")
    check_outputs(inputs={"IN": inputs}, outputs={"-o": args.output, "--failures": args.failures})
    require_rdkit(f"writing {args.output!r}")


def _record_sdf(path: Path, result) -> bytes:
    """The SD records of one molecule's conformers, with energy, rank and source."""
    from torsionkit.io.molfiles import write_sdf

    n = len(result)
    info = result.info
    write_sdf(
        path,
        [result.to_rdkit()],
        result.energies,
        properties={
            "rank": range(n),
            "source_file": [info["source_file"]] * n,
            "source_record": [info["source_record"]] * n,
            "source_title": [info["source_title"]] * n,
        },
    )
    return path.read_bytes()


def run_batch(args, inputs: list[str]) -> int:
    """Every record of `inputs` as one task; one SDF of all their conformers, in record order.

    Finished records are kept in ``.OUT.torsionkit-work/`` beside the output,
    so the same command after an interruption continues; the output appears
    at the end (atomically). Exit status 0 when every record succeeded, 1
    when some failed (on stderr, and their records in ``--failures``).
    """
    import functools

    from torsionkit.batch import WorkDir, conformers_batch, work_folder_for
    from torsionkit.cli import EXIT_OK, EXIT_SOME_FAILED, CommandError
    from torsionkit.cli._batch import batch_client
    from torsionkit.io.atomic import atomic_output

    inputs = [str(p) for p in inputs]
    _check_batch(args, inputs)
    forcefield = (
        None if args.forcefield == "steric" else functools.partial(make_forcefield, args.forcefield)
    )
    failed_blocks: list[str] = []
    counts = {"conformers": 0}

    def on_failure(task, failure) -> None:
        print(f"torsionkit conformers: {task.title} failed: {failure.reason}", file=sys.stderr)
        failed_blocks.append(task.payload.block)

    with batch_client(args) as client, WorkDir(work_folder_for(args.output)) as workdir:
        scratch = workdir.path / "record.sdf"
        with atomic_output(args.output, "-o") as tmp, open(tmp, "wb") as handle:

            def on_result(task, result) -> None:
                handle.write(_record_sdf(scratch, result))
                counts["conformers"] += len(result)
                print(f"molecule {task.index + 1}: {task.title}: {_summary(result)}")

            summary = conformers_batch(
                inputs,
                seed=args.seed,
                client=client,
                frame=args.frame,
                forcefield=forcefield,
                on_result=on_result,
                on_failure=on_failure,
                workdir=workdir,
                progress=not args.no_progress,
                n=args.n,
                rmsd=args.rmsd,
                energy_window=args.window,
            )
            if summary.n_tasks == 0:
                raise CommandError(f"{', '.join(inputs)}: no molecule records")
        if args.failures:
            with atomic_output(args.failures, "--failures") as tmp, open(tmp, "w", newline="") as h:
                h.writelines(failed_blocks)
    if summary.ok:
        workdir.remove()
    line = (
        f"torsionkit conformers: {summary}; wrote {plural(counts['conformers'], 'conformer')} "
        f"of {plural(summary.n_done, 'molecule')} to {args.output}"
    )
    if not summary.ok:
        line += (
            f"; the same command again retries the "
            f"{plural(summary.n_failed, 'failed record')} only "
            f"(finished ones are kept in {workdir.path})"
        )
    print(line)
    return EXIT_OK if summary.ok else EXIT_SOME_FAILED


def _summary(result) -> str:
    """One line on a molecule's conformers: how many, of how many candidates, their energies."""
    info = result.info
    head = (
        f"{plural(len(result), 'conformer')} from {plural(info['n_candidates'], 'candidate')} "
        f"({plural(info['n_torsions'], 'torsion')})"
    )
    if not len(result):
        return head
    if len(result) == 1:
        return f"{head}, energy {result.energies[0]:.2f} kJ/mol"
    return (
        f"{head}, lowest energy {result.energies[0]:.2f} kJ/mol, the others up to "
        f"{result.relative_energies[-1]:.2f} kJ/mol above it"
    )
