"""``dihedrals`` and ``prep`` of one molecule file (.sdf, .mol, .mol2): conformers are frames.

The streamed jobs read trajectories through mdtraj, chunk by chunk; a
molecule file is one record (a batch task's, or a file of one molecule) read
whole through RDKit, with its own bonds and bond orders. The same options
apply, in the same order: the frame range and stride over the conformers, the
superposition, the atom selection; the rotatable torsions are those of the
molecule's own bonds (:func:`torsionkit.from_rdkit`).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from torsionkit._validation import plural
from torsionkit.cli import CommandError
from torsionkit.cli._common import is_molecule_file, load_structure, parse_quartet
from torsionkit.errors import InputError

__all__ = ["molecule_input", "molecule_prep", "molecule_table"]


def molecule_input(args) -> str | None:
    """The one molecule file of ``args.inputs``, or None when they are trajectories.

    Raises
    ------
    CommandError
        For a molecule file among several inputs (molecules are not concatenated).
    """
    paths = [str(p) for p in args.inputs]
    if not any(is_molecule_file(p) for p in paths):
        return None
    if len(paths) > 1:
        raise CommandError(
            "a molecule file (.sdf, .mol, .mol2) is not concatenated with other inputs: "
            "give one, or --each for one task per file"
        )
    if args.top is not None:
        raise CommandError(f"--top is for trajectories; {paths[0]} carries its own atoms")
    return paths[0]


def _frames(args, traj):
    """The conformers that ``--frames`` and ``--stride`` keep."""
    from torsionkit.prep import parse_frames

    start, stop = parse_frames(args.frames)
    index = np.arange(traj.n_frames, dtype=np.int64)[start:stop][:: args.stride]
    if index.size == 0:
        raise InputError(
            f"no frame selected: frames={args.frames!r}, stride={args.stride} of "
            f"{plural(traj.n_frames, 'conformer')}"
        )
    return index


def _columns(args, traj, molecule):
    """(quartets, labels) that --rotatable, --named or --torsion ask for."""
    from torsionkit.dihedrals import named_quartets

    if args.rotatable:
        ts = molecule.rotatable_torsions()
        if len(ts) == 0:
            raise InputError("the molecule has no rotatable torsion")
        return np.asarray(ts.quartets, dtype=np.int64), list(ts.labels)
    if args.named is not None:
        return named_quartets(traj.topology, args.named)
    quartets = [
        parse_quartet(part) for text in args.torsion for part in text.split(",") if part.strip()
    ]
    for q in quartets:
        if max(q) >= traj.n_atoms:
            raise InputError(f"--torsion {q}: the molecule has {traj.n_atoms} atoms")
    labels = [f"torsion:{'-'.join(str(a) for a in q)}" for q in quartets]
    return np.asarray(quartets, dtype=np.int64).reshape(-1, 4), labels


def molecule_table(args, path: str):
    """The DihedralTable of one molecule's conformers (frames numbered in the file)."""
    import torsionkit as tk

    traj, molecule = load_structure(path, None, frame=None, record=args.record)
    index = _frames(args, traj)
    quartets, labels = _columns(args, traj, molecule)
    angles = tk.compute_dihedrals(traj[index], quartets)
    return tk.DihedralTable(
        labels=labels, quartets=quartets, frames=index, angles=np.asarray(angles, np.float64)
    )


def molecule_prep(args, path: str) -> str:
    """``prep`` of one molecule: write the kept conformers and atoms; returns a summary line.

    An .sdf output keeps the bonds (with their orders) between the kept atoms;
    any other format is written by mdtraj.
    """
    from torsionkit.cli._common import write_structures
    from torsionkit.prep import select_atoms

    if args.make_whole:
        raise InputError("make_whole needs a periodic box; the input has none")
    traj, molecule = load_structure(path, None, frame=None, record=args.record)
    n_in = traj.n_frames
    traj = traj[_frames(args, traj)]
    keep = select_atoms(traj.topology, args.select, args.strip_solvent, args.strip_hydrogens, path)
    steps = []
    if args.superpose is not None:
        fit = select_atoms(traj.topology, args.superpose, source=path, name="superpose")
        ref, ref_fit = traj[0], fit
        if args.reference is not None:
            ref, _ = load_structure(args.reference, None, frame=0)
            ref_fit = select_atoms(
                ref.topology, args.superpose, source=args.reference, name="superpose"
            )
            if ref_fit.size != fit.size:
                raise InputError(
                    f"superpose {args.superpose!r} picks {fit.size} atoms of {path} but "
                    f"{ref_fit.size} of the reference {args.reference}"
                )
        traj.superpose(ref, 0, atom_indices=fit, ref_atom_indices=ref_fit)
        steps.append(f"superpose {args.superpose!r}")
    if Path(args.output).suffix.lower() == ".sdf":
        _write_subset_sdf(args.output, traj, molecule, keep)
    else:
        write_structures(args.output, traj.atom_slice(keep), None)
    if keep.size < traj.n_atoms:
        steps.append(f"kept {keep.size} atoms")
    done = f" ({', '.join(steps)})" if steps else ""
    return (
        f"{plural(n_in, 'conformer')} of {traj.n_atoms} atoms -> "
        f"{plural(traj.n_frames, 'frame')} of "
        f"{keep.size} atoms{done}; wrote {args.output}"
    )


def _write_subset_sdf(path: str, traj, molecule, keep) -> None:
    """The kept atoms of every frame as SD records, bonds between them as they were."""
    from torsionkit import to_rdkit
    from torsionkit.io.molfiles import require_rdkit, write_sdf

    Chem = require_rdkit(f"writing {path!r}")
    rdmol = to_rdkit(traj, molecule)
    if keep.size < traj.n_atoms:
        hydrogens = [a.index for a in traj.topology.atoms if a.element and a.element.symbol == "H"]
        dropped = sorted(set(range(traj.n_atoms)) - set(keep.tolist()))
        stripped = None
        if dropped == hydrogens:
            # hydrogens go as RDKit removes them: their heavy atoms keep the valence
            stripped = Chem.RemoveHs(rdmol)
        if stripped is not None and stripped.GetNumAtoms() == keep.size:
            rdmol = stripped
        else:
            editable = Chem.RWMol(rdmol)
            # Kekulé bonds: a ring the selection cuts is no longer aromatic
            Chem.Kekulize(editable, clearAromaticFlags=True)
            for atom in reversed(dropped):
                editable.RemoveAtom(atom)
            rdmol = editable.GetMol()
    write_sdf(path, rdmol)
