"""Trajectory preprocessing, streamed chunk by chunk.

``prep`` reads one or more trajectories (concatenated, after checking that
their topologies agree), keeps a frame range and stride, makes molecules whole,
superposes, keeps a subset of atoms and writes the result in any format mdtraj
writes. Only one chunk of frames is in memory at a time, so memory is bounded
by `chunk` whatever the trajectory's length. The output is written to a
temporary file and renamed at the end: a failed run leaves nothing behind.
"""

from __future__ import annotations

import os
import time
import warnings
from dataclasses import dataclass, field

import mdtraj as md
import numpy as np

from torsionkit._validation import as_count, as_flag, describe, plural
from torsionkit.errors import InputError, InputTypeError
from torsionkit.io import mdtraj_compat as compat
from torsionkit.io.atomic import Transaction
from torsionkit.io.formats import check_output_format
from torsionkit.io.mdtraj_compat import SOLVENT_TYPES
from torsionkit.io.paths import check_outputs
from torsionkit.io.stream import (
    iter_chunks,
    iter_frames,
    load_topology,
    parse_frames,
    resolve_inputs,
)
from torsionkit.io.writer import ChunkWriter

# iter_frames and parse_frames live in torsionkit.io.stream; named here as before.
__all__ = ["PrepSummary", "iter_frames", "parse_frames", "prep", "select_atoms"]


@dataclass
class PrepSummary:
    """What :func:`prep` read and wrote.

    Attributes
    ----------
    inputs : list of str
    output : str
    n_frames_in, n_atoms_in : int
        Frames read (over all inputs; reading stops after the last frame of
        `frames`, by chunks, so not the inputs' length) and atoms per input frame.
    n_frames_out, n_atoms_out : int
        Frames and atoms written.
    n_chunks : int
        Chunks processed.
    seconds : float
        Wall time of the run.
    """

    inputs: list[str]
    output: str
    n_frames_in: int = 0
    n_atoms_in: int = 0
    n_frames_out: int = 0
    n_atoms_out: int = 0
    n_chunks: int = 0
    seconds: float = 0.0
    steps: list[str] = field(default_factory=list)

    def __str__(self) -> str:
        steps = f" [{', '.join(self.steps)}]" if self.steps else ""
        return (
            f"read {plural(self.n_frames_in, 'frame')} x {self.n_atoms_in} atoms -> wrote "
            f"{plural(self.n_frames_out, 'frame')} x {self.n_atoms_out} atoms to {self.output}"
            f"{steps} ({self.seconds:.2f} s)"
        )


def select_atoms(
    topology: md.Topology,
    select: str | None = None,
    strip_solvent: bool = False,
    strip_hydrogens: bool = False,
    source: str = "the input",
    name: str = "select",
) -> np.ndarray:
    """Indices (int64, sorted) of the atoms kept by a selection and the strip options.

    `strip_solvent` drops the residues ``mdtraj.Trajectory.remove_solvent``
    drops (water and common ions); `strip_hydrogens` drops hydrogen and
    deuterium. Messages name the selection `name` (the argument it came from).

    Raises
    ------
    ValueError
        If `select` is not a valid mdtraj selection, or no atom is left.
    """
    keep = np.ones(topology.n_atoms, dtype=bool)
    if select is not None:
        if not isinstance(select, str):
            raise InputTypeError(
                f"{name} must be an mdtraj selection string, got {describe(select)}"
            )
        try:
            chosen = topology.select(select)
        except Exception as exc:  # mdtraj raises assorted parser errors
            first = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
            raise InputError(
                f"{name} {select!r} is not a valid mdtraj selection: {first}"
            ) from None
        if chosen.size == 0:
            raise InputError(
                f"{name} {select!r} matches no atom of {source} ({topology.n_atoms} atoms)"
            )
        mask = np.zeros_like(keep)
        mask[chosen] = True
        keep &= mask
    if strip_solvent:
        keep &= np.array([a.residue.name not in SOLVENT_TYPES for a in topology.atoms])
    if strip_hydrogens:
        keep &= np.array(
            [a.element is None or a.element.symbol not in ("H", "D") for a in topology.atoms]
        )
    if not keep.any():
        what = [f"{name}={select!r}"] if select is not None else []
        what += ["strip_solvent"] * bool(strip_solvent) + ["strip_hydrogens"] * bool(
            strip_hydrogens
        )
        raise InputError(f"no atom of {source} is left after {', '.join(what)}")
    return np.flatnonzero(keep).astype(np.int64)


def _reference(reference, top, topology: md.Topology) -> md.Trajectory:
    """Frame 0 of `reference`: with its own topology if its format has one (it may be of
    other atoms, such as the solute alone: only the superposed selections must match),
    else with the inputs' (`top`, or their `topology`)."""
    path = os.fspath(reference)
    own = compat.extension(path) in compat.topology_extensions()
    ref_top = load_topology(path, None if own else (top if top is not None else topology),
                            "reference")  # fmt: skip
    for traj in iter_chunks(path, ref_top, 1):
        return traj[0]
    raise InputError(f"reference {path!r} holds no frame")


def prep(
    inputs,
    output,
    top=None,
    select: str | None = None,
    strip_solvent: bool = False,
    strip_hydrogens: bool = False,
    make_whole: bool = False,
    superpose: str | None = None,
    reference=None,
    stride: int = 1,
    frames=None,
    chunk: int = 1000,
    *,
    each: bool = False,
    client=None,
    executor=None,
    tasks_per_call: int = 1,
    progress: bool = False,
):
    """Clean and reduce trajectories, streaming, and write the result.

    Per chunk, in this order: keep the frame range and stride; make molecules
    whole across the periodic box; superpose onto the reference; keep the
    selected atoms; append to `output`.

    Parameters
    ----------
    inputs : path or sequence of paths
        Trajectory files in any format mdtraj reads, concatenated in order.
        Their topologies must agree (atom count, atom and residue names).
    output : path
        Any format mdtraj writes, picked by the extension. XTC, TRR, DCD, H5,
        NetCDF, PDB, GRO, XYZ, LAMMPS and MDCRD are written chunk by chunk; other
        formats are collected and written once at the end.
    top : path, mdtraj.Topology or mdtraj.Trajectory, optional
        Topology for inputs without one (XTC, DCD, NetCDF, ...): any file
        ``mdtraj.load_topology`` reads (PSF, prmtop/parm7, PDB, GRO, MOL2,
        mmCIF, ...); files that carry their own (PDB, H5, GRO, ...) use theirs.
    select : str, optional
        mdtraj selection of the atoms to keep (``"protein"``, ``"name CA"``).
    strip_solvent : bool
        Drop solvent and ions, as ``mdtraj.Trajectory.remove_solvent``.
    strip_hydrogens : bool
        Drop hydrogen (and deuterium) atoms.
    make_whole : bool
        ``mdtraj.Trajectory.make_molecules_whole`` on every frame (needs a box).
    superpose : str, optional
        mdtraj selection fitted (least squares, all atoms moved) onto the
        reference.
    reference : path, optional
        Structure to superpose onto (its first frame; the same selection must
        pick as many atoms). A file with a topology of its own (PDB, GRO, ...)
        is read with it, so it may hold other atoms (the solute alone); one
        without (XTC, DCD) takes the inputs' topology. Default: the first
        output frame.
    stride : int
        Keep every `stride`-th frame of the frame range.
    frames : str, slice or (start, stop), optional
        Zero-based range ``START:STOP`` (STOP exclusive) over the concatenated
        inputs, before the stride.
    chunk : int
        Frames in memory at a time.
    each : bool
        Prepare each input on its own, as a batch of tasks (one per file, in
        input order) instead of one concatenated trajectory: `output` is then
        a pattern with ``{stem}``, ``{name}`` or ``{index}`` (of the input),
        e.g. ``"dry/{stem}.xtc"``, and every other option applies to each
        input (`frames` and `reference` included). Each file is written
        atomically by its task; a failed input writes nothing and does not
        stop the others. The files are the same bytes whatever runs the tasks.
    client : dask.distributed.Client, optional
        With `each`: run the tasks on this Dask cluster (inputs and outputs
        on a file system the workers share).
    executor : concurrent.futures.Executor, optional
        With `each`: run the tasks on this executor. Neither: in this process.
    tasks_per_call : int
        With `each`: files sent to a worker in one call (see
        :func:`torsionkit.batch.run_tasks`).
    progress : bool
        With `each`: a progress bar over the files.

    Returns
    -------
    PrepSummary, or BatchSummary with `each`
        Frames and atoms in and out; ``str()`` of it is a one-line summary.
        With `each`, a :class:`torsionkit.batch.BatchSummary`: ``results``
        holds each input's PrepSummary in input order (None for a failed
        one), ``failures`` the inputs that failed, with their reasons.

    Raises
    ------
    FileNotFoundError
        If an input or the output directory does not exist.
    ValueError
        For an unknown format, a truncated or malformed PDB line (the message
        names the file and line), atom counts of topology and trajectory that
        differ, inputs whose topologies disagree, a selection that is invalid
        or empty, `make_whole` without a box, no frame selected, non-finite
        coordinates, values the output format cannot hold (names frame and
        atom), or an output that is one of the inputs; `client` or `executor`
        without `each`, or an `output` pattern that is no pattern for
        several inputs (with `each`, before any task runs).
    TypeError
        For arguments of the wrong type.
    """
    strip_solvent, strip_hydrogens, make_whole, each, progress = (
        as_flag(value, name)
        for value, name in (
            (strip_solvent, "strip_solvent"), (strip_hydrogens, "strip_hydrogens"),
            (make_whole, "make_whole"), (each, "each"), (progress, "progress"),
        )
    )  # fmt: skip
    if each or client is not None or executor is not None:
        from torsionkit.batch.jobs import prep_each

        options = dict(
            top=top,
            select=select,
            strip_solvent=strip_solvent,
            strip_hydrogens=strip_hydrogens,
            make_whole=make_whole,
            superpose=superpose,
            reference=reference,
            stride=stride,
            frames=frames,
            chunk=chunk,
        )
        return prep_each(
            inputs,
            output,
            options,
            each=each,
            client=client,
            executor=executor,
            tasks_per_call=tasks_per_call,
            progress=progress,
        )
    t0 = time.perf_counter()
    output = os.fspath(output)
    check_output_format(output)
    stride = as_count(stride, "stride", 1)
    chunk = as_count(chunk, "chunk", 1)
    parse_frames(frames)
    in_paths = [inputs] if isinstance(inputs, (str, os.PathLike)) else list(inputs)
    check_outputs(
        inputs=[("input", in_paths), ("top", top if isinstance(top, (str, os.PathLike)) else None),
                ("reference", reference)],
        outputs=[("output", output)],
    )  # fmt: skip
    resolved = resolve_inputs(in_paths, top)
    paths, topology = resolved.paths, resolved.topology
    keep = select_atoms(topology, select, strip_solvent, strip_hydrogens, paths[0])
    subset = None if keep.size == topology.n_atoms else keep
    out_topology = topology if subset is None else topology.subset(subset)
    fit = None
    if superpose is not None:
        fit = select_atoms(topology, superpose, source=paths[0], name="superpose")
    ref = ref_fit = None
    if reference is not None:
        if superpose is None:
            raise InputError("reference is only used with superpose: give a selection to fit")
        ref = _reference(reference, top, topology)
        ref_fit = select_atoms(
            ref.topology, superpose, source=os.fspath(reference), name="superpose"
        )
        if ref_fit.size != fit.size:
            raise InputError(
                f"superpose {superpose!r} picks {fit.size} atoms of {paths[0]} but "
                f"{ref_fit.size} of the reference {os.fspath(reference)}"
            )
    # A rigid fit moves every atom alike, so when the fitted atoms are all
    # kept, slicing first and fitting fewer atoms gives the same coordinates.
    late_fit = fit is not None and subset is not None and bool(np.isin(fit, subset).all())
    fit_local = np.searchsorted(subset, fit) if late_fit else fit
    steps = [
        s
        for s, on in (("make whole", make_whole), (f"superpose {superpose!r}", fit is not None))
        if on
    ]
    if subset is not None:
        steps.append(f"kept {keep.size} atoms")
    summary = PrepSummary(inputs=paths, output=output, n_atoms_out=int(keep.size), steps=steps)
    counter: dict = {}
    with Transaction() as transaction:
        writer = ChunkWriter(transaction.add(output), output)
        try:
            for traj, _ in iter_frames(resolved, top, stride, frames, chunk, counter):
                if make_whole:
                    if traj.unitcell_vectors is None:
                        raise InputError("make_whole needs a periodic box; the input has none")
                    traj.make_molecules_whole(inplace=True)
                if fit is not None and not late_fit:
                    if ref is None:
                        ref, ref_fit = traj[0], fit
                    traj.superpose(ref, 0, atom_indices=fit, ref_atom_indices=ref_fit)
                if subset is not None:
                    # Trajectory.atom_slice rebuilds the topology subset per
                    # call; it is the same for every chunk, so build it once.
                    traj = md.Trajectory(
                        traj.xyz[:, subset],
                        out_topology,
                        time=traj.time,
                        unitcell_lengths=traj.unitcell_lengths,
                        unitcell_angles=traj.unitcell_angles,
                    )
                if late_fit:
                    if ref is None:
                        ref, ref_fit = traj[0], fit_local
                    traj.superpose(ref, 0, atom_indices=fit_local, ref_atom_indices=ref_fit)
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    writer.write(traj)
            if counter.get("n_frames_in", 0) == 0:
                raise InputError(f"{', '.join(paths)}: no frame to read")
            writer.close()
        except BaseException:
            writer.abort()
            raise
        if writer.n_frames == 0:
            raise InputError(
                f"no frame selected: frames={frames!r}, stride={stride} of "
                f"{counter['n_frames_in']} frames"
            )
    summary.n_frames_in = counter["n_frames_in"]
    summary.n_atoms_in = counter["n_atoms_in"]
    summary.n_chunks = counter["n_chunks"]
    summary.n_frames_out = writer.n_frames
    summary.seconds = time.perf_counter() - t0
    return summary
