"""``torsionkit sample``: Monte Carlo conformer sampling in torsion space."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from torsionkit import config
from torsionkit._validation import plural
from torsionkit.cli._batch import BatchSpec, add_batch_options, is_batch, run_batch
from torsionkit.cli._common import (
    add_forcefield_option,
    add_input_options,
    check_structure_output,
    count,
    load_structure,
    make_forcefield,
    write_structures,
)

__all__ = ["register", "run"]

_EPILOG = """\
examples:
  torsionkit sample data/dipeptide.pdb -o samples.dcd --steps 20000 --seed 0
  torsionkit sample data/peptide.pdb -o pt.xtc --steps 100000 --temperatures 300 350 400 450 \\
      --forcefield amber14 --log pt.csv
  torsionkit sample data/peptide.pdb -o run.dcd --steps 1000000 --checkpoint run.npz
  torsionkit sample data/peptide.pdb -o rest.dcd --steps 1000000 --restart run.npz
  torsionkit sample data/dipeptide.pdb -o 'chain{chain}.xtc' --log 'chain{chain}.csv' \\
      --chains 2 --steps 100000 --seed 1
  torsionkit sample data/ligands/ibuprofen.sdf -o samples.sdf --steps 20000
  torsionkit sample data/cdk2.sdf -o 'out/{index}.sdf' --steps 5000 --workers 2

Frames are written every --stride steps in any format mdtraj writes (by the
extension of -o), or as an SD file (-o ending in .sdf: one record per frame,
with its energy in kJ/mol as the property torsionkit_energy_kj_mol). After
Ctrl-C the output holds the frames written so far and --checkpoint the
matching state; --restart continues that run bit for bit (its output holds
the frames from the checkpoint on). Energies in kJ/mol.
--chains K runs K independent chains at once (threads of one compiled loop):
chain i is bit for bit the run seeded with child i of SeedSequence(--seed),
and writes its own files: -o and --log must contain {chain} (0 .. K-1), and
so must --checkpoint and --restart. With those, the chains run one after
another (the parallel loop keeps no checkpoint), each with its own; --seed
is then needed, and a restart continues every chain from its checkpoint
(one not yet begun starts from its seed, one already done is left alone).
An SDF of several molecules is a batch, one task per record (see below).
"""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "sample",
        help="Metropolis Monte Carlo over torsion angles (optionally replica exchange)",
        description="Sample conformers by Metropolis moves of the rotatable torsions, "
        "at one temperature or by replica exchange over several.",
        epilog=_EPILOG,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_input_options(parser)
    parser.add_argument("-o", "--output", required=True, metavar="OUT", help="trajectory to write")
    parser.add_argument("--frame", type=count(0), default=0, help="frame of IN to start from")
    parser.add_argument(
        "--steps",
        type=count(0, config.MAX_STEPS),
        default=10_000,
        metavar="N",
        help="production steps (default 10000)",
    )
    parser.add_argument(
        "--stride",
        type=count(1),
        default=100,
        metavar="K",
        help="write every K steps (default 100)",
    )
    parser.add_argument(
        "--temperature", type=float, default=300.0, metavar="T", help="kelvin (default 300)"
    )
    parser.add_argument(
        "--temperatures",
        type=float,
        nargs="+",
        metavar="T",
        help="replica exchange over these temperatures (frames of the lowest are written)",
    )
    parser.add_argument(
        "--exchange-every",
        type=count(1),
        default=200,
        metavar="N",
        help="with --temperatures: steps between exchange attempts (default 200)",
    )
    parser.add_argument(
        "--seed",
        type=count(0),
        default=None,
        metavar="S",
        help="random seed (default: fresh entropy)",
    )
    parser.add_argument(
        "--step", type=float, default=30.0, help="max angle per move, degrees (default 30)"
    )
    parser.add_argument(
        "--equilibrate",
        type=count(0),
        default=0,
        metavar="N",
        help="steps tuning --step first (default 0)",
    )
    add_forcefield_option(parser)
    parser.add_argument(
        "--shear", type=float, default=0.0, metavar="W", help="weight of backbone shear moves"
    )
    parser.add_argument("--checkpoint", metavar="F", help="write a restart file (.npz) per chunk")
    parser.add_argument(
        "--restart",
        metavar="F",
        help="continue from this checkpoint, with its random stream (--seed is not used)",
    )
    parser.add_argument(
        "--log",
        metavar="CSV",
        help="CSV log, a row per stored frame: step, energy, acceptance (of all production "
        "steps up to the end of the compiled call, ~1 s, that stored the frame), step size",
    )
    parser.add_argument(
        "--chains",
        type=count(1),
        default=1,
        metavar="K",
        help="K independent chains in parallel; -o and --log then contain {chain} (default 1)",
    )
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_batch_options(
        parser,
        BatchSpec(
            "sample",
            per_input={"output": "trajectory", "log": "file"},
            not_in_batch=("checkpoint", "restart"),
            seed="seed",
            kept_fields={"chain": "chains"},
        ),
    )
    parser.set_defaults(func=run)


def run(args) -> int:
    _check_chains(args)  # before a batch splits the work
    if is_batch(args):
        return run_batch(args, single=run)
    from torsionkit import Molecule
    from torsionkit.cli import CommandError
    from torsionkit.io import check_outputs
    from torsionkit.sampling import BackboneShear, MonteCarlo, ReplicaExchange, SingleTorsion
    from torsionkit.sampling.checkpoint import checkpoint_file, checkpoint_to_read

    restarts = [_chain_path(args.restart, i) for i in range(args.chains)]
    if args.restart is not None and not any(checkpoint_to_read(r).exists() for r in restarts):
        raise CommandError(f"restart file {args.restart!r} does not exist")
    # Sampled frames have no periodic cell: the rules of the one writer, before the work.
    to_sdf = check_structure_output(args.output, "-o", has_box=False)
    checkpoint = None if args.checkpoint is None else str(checkpoint_file(args.checkpoint))
    check_outputs(
        inputs={"IN": args.input, "--top": args.top, "--restart": args.restart},
        outputs={"-o": args.output, "--log": args.log, "--checkpoint": checkpoint},
        # Continuing a run may update its own checkpoint: it is read whole first.
        allow=[("--checkpoint", "--restart")],
    )
    if args.restart is None and args.steps // max(args.stride, 1) == 0:
        raise CommandError(
            f"--steps {args.steps} with --stride {args.stride} stores no frame: "
            "give at least as many steps as the stride"
        )
    frame, mol = load_structure(args.input, args.top, args.frame, args.record)
    if mol is None:
        mol = Molecule.from_trajectory(frame)
    if to_sdf:  # bond orders for the SDF: fail now, not after the run
        from torsionkit import to_rdkit

        to_rdkit(frame, mol)
    forcefield = make_forcefield(args.forcefield, frame, mol)
    moves = [SingleTorsion()]
    if not args.shear >= 0:  # also NaN
        raise CommandError(f"--shear must be a weight >= 0, got {args.shear}")
    if args.shear > 0:
        moves.append(BackboneShear(weight=args.shear))
    common = dict(forcefield=forcefield, step=args.step, seed=args.seed, moves=moves)
    options = dict(
        n_steps=args.steps,
        stride=args.stride,
        progress=not args.no_progress,
        equilibrate=args.equilibrate,
    )
    if args.chains > 1 and (args.checkpoint or args.restart):
        results = _chains_one_by_one(args, mol, frame, common, options, to_sdf)
    else:
        if args.temperatures:
            sampler = ReplicaExchange(
                mol, temperatures=args.temperatures, exchange_every=args.exchange_every, **common
            )
        else:
            sampler = MonteCarlo(mol, temperature=args.temperature, **common)
        results = sampler.run(
            frame,
            output=None if to_sdf else args.output,
            checkpoint=args.checkpoint,
            restart=args.restart,
            log=args.log,
            n_chains=args.chains,
            **options,
        )
    results = results if isinstance(results, list) else [results]
    outputs = [_chain_path(args.output, i) for i in range(len(results))]
    if to_sdf:  # an SD file is written whole, each record with its energy
        from torsionkit.io import Transaction

        with Transaction() as transaction:  # the chains' files all, or none
            for path, result in zip(outputs, results, strict=True):
                if result is not None:
                    tmp = transaction.add(path, "-o")
                    write_structures(str(tmp), result.trajectory, mol, result.energies)
    for path, result in zip(outputs, results, strict=True):
        if result is None:
            continue
        line = (
            f"wrote {plural(len(result.steps), 'frame')} to {path}: {result.n_steps} steps at "
            f"{result.temperature:g} K, acceptance {result.acceptance:.3f}, "
            f"step {result.step:.3g} deg"
        )
        if result.exchange_acceptance is not None:
            rates = " ".join(f"{r:.2f}" for r in result.exchange_acceptance)
            line += f", exchange acceptance {rates}"
        if len(result.energies):
            line += f", mean energy {result.energies.mean():.2f} kJ/mol"
        print(line, file=sys.stdout)
    return 0


def _check_chains(args) -> None:
    """--chains K: a count, one file per chain ({chain} in -o and --log), plain MC only."""
    from torsionkit.cli import CommandError

    k = args.chains
    named = [(o, v) for o, v in (("-o", args.output), ("--log", args.log)) if v is not None]
    if k == 1:
        for option, value in named:
            if "{chain}" in value:
                raise CommandError(f"{option} {value!r} has {{chain}}: it is for --chains K > 1")
        return
    if args.temperatures:
        raise CommandError("--chains is for one temperature: replica exchange runs its replicas")
    if args.checkpoint is not None or args.restart is not None:
        named += [(o, v) for o, v in (("--checkpoint", args.checkpoint),
                                      ("--restart", args.restart)) if v is not None]  # fmt: skip
        if args.seed is None:
            raise CommandError(
                "--chains with --checkpoint or --restart needs --seed: the chains not yet "
                "begun when a run stops start from their own seeds on restart"
            )
    for option, value in named:
        if "{chain}" not in value:
            raise CommandError(
                f"{option} {value!r} would be written by each of the {k} chains: make it a "
                f"pattern such as 'chain{{chain}}{Path(value).suffix}'"
            )


def _chain_path(path, chain: int):
    """`path` with ``{chain}`` filled in (None stays None)."""
    return None if path is None else path.replace("{chain}", str(chain))


def _chains_one_by_one(args, mol, frame, common: dict, options: dict, to_sdf: bool) -> list:
    """--chains K with --checkpoint or --restart: the chains one after another.

    The parallel loop keeps no checkpoint, so each chain runs alone with its
    own checkpoint; chain i is seeded with child i of SeedSequence(--seed),
    which makes it bit for bit chain i of the parallel run. On --restart a
    chain continues from its checkpoint, a chain already done is left as it
    is (None in the list), and one not yet begun starts from its seed.
    """
    import numpy as np

    from torsionkit.cli import CommandError
    from torsionkit.sampling import MonteCarlo, load_checkpoint
    from torsionkit.sampling.checkpoint import checkpoint_to_read

    seeds = np.random.SeedSequence(args.seed).spawn(args.chains)
    restarts, done = [], []
    for i in range(args.chains):
        restart = _chain_path(args.restart, i)
        if restart is not None and not checkpoint_to_read(restart).exists():
            restart = None  # the stopped run never reached this chain
        restarts.append(restart)
        # a damaged checkpoint is refused here, with its reason; the sampler checks the rest
        step = load_checkpoint(restart).get("step") if restart is not None else None
        done.append(isinstance(step, int) and step >= args.steps)
    if all(done):
        raise CommandError(
            f"every chain's checkpoint ({args.restart}) is at step {args.steps} or beyond: "
            "nothing is left to do (ask for more steps)"
        )
    results = []
    for i, (child, restart) in enumerate(zip(seeds, restarts, strict=True)):
        if done[i]:
            print(f"chain {i}: done already ({restart} is at step {args.steps} or beyond)")
            results.append(None)
            continue
        sampler = MonteCarlo(mol, temperature=args.temperature, **{**common, "seed": child})
        results.append(
            sampler.run(
                frame,
                output=None if to_sdf else _chain_path(args.output, i),
                checkpoint=_chain_path(args.checkpoint, i),
                restart=restart,
                log=_chain_path(args.log, i),
                **options,
            )
        )
    return results
