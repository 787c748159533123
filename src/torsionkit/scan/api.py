"""Dihedral scans, rigid and relaxed, over 1-D to N-D grids of torsion angles.

A rigid scan sets the scanned torsions of the input conformation to each grid
point, all at once in one compiled call, and scores each energy term on the
sub-grid of the torsions it depends on. A relaxed scan then holds
the scanned torsions at the grid values and optimises every other rotatable
torsion in torsion space, point by point, and improves the grid by wavefront
propagation as TorsionDrive does (each point is relaxed again from its
neighbours' relaxed conformations, until none gets lower): with analytic
gradients, an annealing and quasi-Newton descents, then basin hopping from
each point's minimum; otherwise annealing and pattern searches
(:mod:`torsionkit.scan.relaxed`, :mod:`torsionkit.kernels.relax`,
:mod:`torsionkit.kernels.descent`).

Grids follow TorsionDrive (see :mod:`torsionkit.scan.grid`). Angles are degrees,
energies kJ/mol.
"""

from __future__ import annotations

import math
import numbers
import weakref

import mdtraj as md
import numba
import numpy as np

from torsionkit._validation import (
    as_count,
    as_finite_scalar,
    as_flag,
    as_quartets,
    describe,
    ensure_finite,
)
from torsionkit.errors import InputError, InputTypeError
from torsionkit.kernels import dihedral as _dihedral
from torsionkit.kernels import rigidscan as _rigidscan
from torsionkit.kernels.threads import MIN_THREADED_WORK
from torsionkit.scan.grid import MAX_GRID_POINTS, grid_neighbors, grid_points, scan_grid
from torsionkit.scan.relaxed import WAVEFRONT_TOLERANCE, wavefront
from torsionkit.scan.result import ScanResult
from torsionkit.scan.terms import MAX_GROUPED_ATOMS, rigid_terms
from torsionkit.seeding import as_generator
from torsionkit.topology import TorsionSet

__all__ = ["MAX_GRID_POINTS", "MAX_GROUPED_ATOMS", "WAVEFRONT_TOLERANCE", "ScanResult", "scan"]


def _as_torsion_set(value) -> TorsionSet:
    """A labelled TorsionSet of a TorsionSet or any object with its four arrays."""
    if not isinstance(value, TorsionSet):
        value = TorsionSet(
            value.quartets, value.moving, value.offsets, value.signs, getattr(value, "labels", None)
        )
    return value.labelled()


def _is_torsion_set(value) -> bool:
    return all(hasattr(value, name) for name in ("quartets", "moving", "offsets", "signs"))


def _is_quartet(value) -> bool:
    return (
        isinstance(value, (list, tuple, np.ndarray))
        and len(value) == 4
        and all(isinstance(a, (numbers.Integral, np.integer)) for a in value)
    )


def _resolve_torsions(torsions, molecule, n_atoms: int) -> TorsionSet:
    """Scanned torsions from a TorsionSet, quartets, or a list mixing both."""
    if _is_torsion_set(torsions) or isinstance(torsions, np.ndarray) or _is_quartet(torsions):
        items = [torsions]
    elif isinstance(torsions, (list, tuple)) and torsions:
        items = list(torsions)
    else:
        raise InputTypeError(
            "torsions must be a TorsionSet, a quartet (i, j, k, l), an (n, 4) array of "
            f"quartets or a list of these, got {describe(torsions)}"
        )
    parts = []
    for position, item in enumerate(items):
        if _is_torsion_set(item):
            part = _as_torsion_set(item)
        else:
            quartets = as_quartets(item, n_atoms, f"torsions[{position}]")
            # Molecule.torsions names ring bonds, unbonded atoms, ... in its errors.
            part = _as_torsion_set(molecule.torsions(quartets, move="last"))
        parts.append(part)
    scanned = TorsionSet.concatenate(parts)
    if len(scanned) == 0:
        raise InputError("torsions is empty: give at least one torsion to scan")
    if scanned.quartets.min() < 0 or scanned.quartets.max() >= n_atoms:
        as_quartets(scanned.quartets, n_atoms, "torsions")  # raises, naming the quartet
    seen: dict[tuple[int, int], int] = {}
    for t, bond in enumerate(scanned.bonds()):
        if bond in seen:
            first = seen[bond]
            raise InputError(
                f"torsions {first} ({scanned.labels[first]}) and {t} ({scanned.labels[t]}) "
                f"turn the same bond {molecule.describe_atom(bond[0])} - "
                f"{molecule.describe_atom(bond[1])}; scan each bond once"
            )
        seen[bond] = t
    return scanned


def _relaxed_torsions(relax_torsions, molecule, scanned: TorsionSet, n_atoms: int) -> TorsionSet:
    """The torsions a relaxed scan optimises: all rotatable ones not on a scanned bond."""
    if relax_torsions is None:
        candidates = _as_torsion_set(
            molecule.rotatable_torsions(exclude_amides=True, move="smaller")
        )
    elif _is_torsion_set(relax_torsions):
        candidates = _as_torsion_set(relax_torsions)
    else:
        quartets = as_quartets(relax_torsions, n_atoms, "relax_torsions")
        candidates = _as_torsion_set(molecule.torsions(quartets, move="smaller"))
    held = set(scanned.bonds())
    keep = [t for t, bond in enumerate(candidates.bonds()) if bond not in held]
    return candidates[np.asarray(keep, dtype=np.int64)]


def _one_frame(frame) -> md.Trajectory:
    if not isinstance(frame, md.Trajectory):
        raise InputTypeError(
            f"frame must be an mdtraj.Trajectory of one frame, got {describe(frame)}"
        )
    if frame.n_frames != 1:
        raise InputError(
            f"frame must hold exactly one frame, got {frame.n_frames}; pass traj[i] to pick one"
        )
    return frame


def _trajectory(template: md.Trajectory, xyz: np.ndarray) -> md.Trajectory:
    n = xyz.shape[0]
    xyz = xyz if xyz.dtype == np.float32 else xyz.astype(np.float32)
    lengths = template.unitcell_lengths
    angles = template.unitcell_angles
    return md.Trajectory(
        xyz,
        template.topology,
        time=np.arange(n, dtype=np.float64),
        unitcell_lengths=None if lengths is None else np.repeat(lengths, n, axis=0),
        unitcell_angles=None if angles is None else np.repeat(angles, n, axis=0),
    )


def scan(
    frame,
    torsions,
    spacing=15.0,
    *,
    grids=None,
    ranges=None,
    forcefield=None,
    relax: bool = False,
    relax_torsions=None,
    energy_upper_limit=None,
    seed=0,
    n_sweeps: int = 40,
    max_iterations: int = 50,
    molecule=None,
    max_grid_points: int = MAX_GRID_POINTS,
    allow_large_grid: bool = False,
    each: bool = False,
    client=None,
    executor=None,
    tasks_per_call: int = 1,
    progress: bool = False,
):
    """Scan torsions over a grid of angles, rigidly or with the rest relaxed.

    Parameters
    ----------
    frame : mdtraj.Trajectory
        One frame: the starting conformation (``traj[0]``). Not modified.
    torsions : TorsionSet, quartet, array of shape (T, 4), or list of these
        The torsions to scan, in the order of the grid axes. Quartets turn the
        side of atom l (``move="last"``); a TorsionSet keeps its own sides.
    spacing : float or sequence of T floats
        Degrees between grid points; must divide 360 (TorsionDrive grids:
        ``-180 + spacing, ..., 180``).
    grids : sequence of T sequences of float, optional
        Explicit angles per torsion instead of `spacing` and `ranges`.
    ranges : (lo, hi) or sequence of T (lo, hi) or None, optional
        Windows of each axis, degrees, ``-180 <= lo <= 180``, ``lo <= hi <
        lo + 360``; a window through 180 has ``hi > 180``, e.g. ``(150, 210)``.
    forcefield : ForceField, optional
        The energy; by default ``ForceField.steric(molecule)``.
    relax : bool
        False: rigid scan. True: hold the scanned torsions and optimise the
        others at each grid point, with wavefront propagation.
    relax_torsions : TorsionSet or array (R, 4), optional
        The torsions a relaxed scan optimises (those on a scanned bond are
        dropped). Default: ``molecule.rotatable_torsions(exclude_amides=True)``,
        so peptide bonds keep their input geometry.
    energy_upper_limit : float, optional
        Relaxed scans only (kJ/mol): points more than this above the current
        lowest point do not seed their neighbours (as in TorsionDrive).
    seed : int or numpy.random.Generator
        Randomness of the relaxation; the same seed gives the same result.
    n_sweeps : int
        Annealing sweeps (each tries every relaxed torsion once on average)
        of each point's first relaxation, before its quasi-Newton descent; for
        force fields without analytic gradients (a cutoff, CMAP), of every
        relaxation of the wavefront. 0: no annealing.
    max_iterations : int
        Cap on the rounds of each wavefront propagation;
        ``result.info["converged"]`` says whether every propagation stopped on
        its own.
    molecule : Molecule, optional
        The bond graph of `frame`, if already built.
    max_grid_points : int
        The largest grid run without `allow_large_grid` (default
        :data:`MAX_GRID_POINTS` = 10 000).
    allow_large_grid : bool
        Run a grid larger than `max_grid_points`.
    each : bool
        Scan every frame of `frame` (a Trajectory of one or more frames:
        conformers of one molecule), each as a task of a batch, with the same
        torsions and options; frame `i` relaxes with child `i` of
        ``numpy.random.SeedSequence(seed)``, so its result is bit for bit
        ``scan(frame[i], ..., seed=SeedSequence(seed).spawn(n)[i])`` whatever
        runs it. Without `molecule` and `forcefield`, each frame gets its
        own, as a single scan of it would. The topology, torsions and options
        are sent to each worker once. The arguments are checked once, before
        any task (a bad one raises as for a single scan); a frame's own
        coordinates (not finite, a torsion undefined) fail its task only.
    client : dask.distributed.Client, optional
        With `each`: run the scans on this Dask cluster.
    executor : concurrent.futures.Executor, optional
        With `each`: run the scans on this executor. Neither: in this process.
    tasks_per_call : int
        With `each`: frames sent to a worker in one call.
    progress : bool
        With `each`: a progress bar over the frames.

    Returns
    -------
    ScanResult, or BatchSummary with `each`
        With `each`, a :class:`torsionkit.batch.BatchSummary` whose
        ``results`` are each frame's ScanResult in frame order (None for a
        frame whose scan failed; ``failures`` say why). Otherwise a ScanResult:
        ``trajectory`` (one frame per grid point, C order over the axes),
        ``angles`` (G, T) degrees, ``energies`` (G,) kJ/mol. The energies are
        those of the conformations as computed, in float64;
        ``result.trajectory`` holds them rounded to float32, as every mdtraj
        trajectory does, so ``forcefield.energy(result.trajectory)`` agrees to
        the precision of float32 coordinates (moves of ~1e-7 nm: about 1e-5
        relative, 1e-3 kJ/mol on a 100 kJ/mol LJ wall).

    Notes
    -----
    A rigid scan of up to ``MAX_GROUPED_ATOMS`` (2000) atoms scores each
    energy term only on the grid of the scanned torsions it depends on: pairs
    within one rigid body once, pairs across one scanned bond once per angle
    of that bond, and so on (:mod:`torsionkit.kernels.rigidscan`). Larger
    systems are scored point by point (with the cell list under a cutoff).

    Raises
    ------
    TypeError
        If `frame` is not a Trajectory, or an argument has the wrong type.
    ValueError
        If `frame` has several frames or non-finite coordinates; a torsion is
        not rotatable (in a ring, not bonded, ...), repeats a bond, or is
        undefined (collinear atoms);
        `spacing` does not divide 360; a range is reversed or holds no grid
        point; the grid is larger than `max_grid_points` without
        `allow_large_grid`; `energy_upper_limit` is given for a rigid scan;
        or the force field is for a different number of atoms; `client` or
        `executor` without `each`.
    """
    relax, allow_large_grid, each, progress = (
        as_flag(value, name)
        for value, name in (
            (relax, "relax"), (allow_large_grid, "allow_large_grid"), (each, "each"),
            (progress, "progress"),
        )
    )  # fmt: skip
    if each or client is not None or executor is not None:
        from torsionkit.batch.jobs import scan_each

        if isinstance(frame, md.Trajectory) and frame.n_frames > 0:
            # What does not depend on a frame's coordinates is checked once, here:
            # bad arguments are one error, not one failure per frame.
            _checked_arguments(
                frame[0], torsions, spacing, grids, ranges, molecule, forcefield, relax,
                relax_torsions, energy_upper_limit, n_sweeps, max_iterations, max_grid_points,
                allow_large_grid,
            )  # fmt: skip
        options = dict(
            grids=grids,
            ranges=ranges,
            forcefield=forcefield,
            relax=relax,
            relax_torsions=relax_torsions,
            energy_upper_limit=energy_upper_limit,
            n_sweeps=n_sweeps,
            max_iterations=max_iterations,
            molecule=molecule,
            max_grid_points=max_grid_points,
            allow_large_grid=allow_large_grid,
        )
        return scan_each(
            frame,
            torsions,
            spacing,
            options,
            each=each,
            seed=seed,
            client=client,
            executor=executor,
            tasks_per_call=tasks_per_call,
            progress=progress,
        )

    frame = _one_frame(frame)
    molecule, forcefield, scanned, axes, relaxed, energy_upper_limit = _checked_arguments(
        frame, torsions, spacing, grids, ranges, molecule, forcefield, relax, relax_torsions,
        energy_upper_limit, n_sweeps, max_iterations, max_grid_points, allow_large_grid,
    )  # fmt: skip
    rng = as_generator(seed)
    ensure_finite(frame.xyz[0], "frame.xyz[0]")
    # On this thread: a parallel launch for a handful of angles can wait
    # milliseconds for a core when the machine is busy.
    start = _dihedral.dihedrals_serial(frame.xyz[:1], scanned.quartets)[0]
    undefined = np.flatnonzero(np.isnan(start))
    if undefined.size:
        t = int(undefined[0])
        atoms = ", ".join(molecule.describe_atom(int(a)) for a in scanned.quartets[t])
        raise InputError(
            f"torsion {t} ({scanned.labels[t]}) is undefined in frame: three of its atoms "
            f"({atoms}) are collinear"
        )
    n_points = math.prod(len(a) for a in axes)
    angles = grid_points(axes)
    radians = np.ascontiguousarray(np.deg2rad(angles))

    base = frame.xyz[0].astype(np.float64)
    info = {"n_relaxations": 0, "n_iterations": 0, "converged": True, "relaxed_torsions": []}
    if not relax or len(relaxed) == 0:  # nothing to relax: the rigid scan, bit for bit
        rigid32 = np.empty((n_points, frame.n_atoms, 3), dtype=np.float32)
        rigid_energies = _rigid(forcefield, base, scanned, radians, axes, rigid32)
        traj = _trajectory(frame, rigid32)
        return ScanResult(
            traj, angles, rigid_energies, axes, scanned.quartets, scanned.labels, relax, info
        )

    info["relaxed_torsions"] = relaxed.labels
    rigid = np.repeat(base[None], n_points, axis=0)
    # Frame by frame with the kernel the relaxations set their held torsions
    # with (no parallel loop to compile for a few dozen frames), and scored as
    # the relaxed points are: the rigid scan's kernels are not compiled.
    for f in range(n_points):
        _dihedral.torsion_moves(
            rigid[f], scanned.quartets, scanned.moving, scanned.offsets, scanned.signs,
            radians[f], False,
        )  # fmt: skip
    rigid_energies = forcefield.energy(rigid)
    xyz = wavefront(
        forcefield.kernel_params(),
        rigid,
        radians,
        scanned,
        relaxed,
        grid_neighbors(axes),
        rng,
        n_sweeps,
        max_iterations,
        energy_upper_limit,
        info,
    )
    energies = forcefield.energy(xyz)
    # Setting the held torsions again after a relaxation could, in principle, lift a
    # barely relaxed point above its rigid start; such a point keeps the rigid one.
    worse = energies > rigid_energies
    xyz[worse] = rigid[worse]
    energies[worse] = rigid_energies[worse]
    traj = _trajectory(frame, xyz)
    return ScanResult(traj, angles, energies, axes, scanned.quartets, scanned.labels, True, info)


def _checked_arguments(frame, torsions, spacing, grids, ranges, molecule, forcefield, relax,
                       relax_torsions, energy_upper_limit, n_sweeps, max_iterations,
                       max_grid_points, allow_large_grid):  # fmt: skip
    """`scan`'s arguments checked and resolved, all but the frame's coordinates.

    Returns ``(molecule, forcefield, scanned, axes, relaxed, energy_upper_limit)``
    (`relaxed` None for a rigid scan). Raises as `scan` does.
    """
    from torsionkit.forcefield.forcefield import model_of

    molecule, forcefield = model_of(frame, molecule, forcefield)
    if energy_upper_limit is not None:
        if not relax:
            raise InputError("energy_upper_limit applies to relaxed scans only (relax=True)")
        energy_upper_limit = as_finite_scalar(energy_upper_limit, "energy_upper_limit")
        if energy_upper_limit <= 0.0:
            raise InputError(f"energy_upper_limit must be positive, got {energy_upper_limit}")
    n_sweeps = as_count(n_sweeps, "n_sweeps")
    max_iterations = as_count(max_iterations, "max_iterations")
    scanned = _resolve_torsions(torsions, molecule, frame.n_atoms)
    axes = scan_grid(len(scanned), spacing, ranges, grids)
    n_points = math.prod(len(a) for a in axes)
    if n_points > max_grid_points and not allow_large_grid:
        raise InputError(
            f"the grid has {n_points} points, more than max_grid_points={max_grid_points}; "
            "pass allow_large_grid=True (--allow-large-grid on the command line) to run it "
            "anyway, or use a coarser spacing or ranges"
        )
    relaxed = None
    if relax:
        relaxed = _relaxed_torsions(relax_torsions, molecule, scanned, frame.n_atoms)
    return molecule, forcefield, scanned, axes, relaxed, energy_upper_limit


# The term groups of recent rigid scans, per force field. Building them costs
# ~0.2 ms, most of a small scan; scanning the same torsions again (another
# grid, another start) reuses them, as an RDKit user builds a force field once
# and scores many conformers with it.
_GROUPED_TERMS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_GROUPED_TERMS_PER_FORCEFIELD = 8


def _grouped_terms(forcefield, scanned, sizes):
    """``rigid_terms`` for this force field and these scanned torsions, cached."""
    key = (
        scanned.quartets.tobytes(), scanned.moving.tobytes(), scanned.offsets.tobytes(),
        tuple(sizes),
    )  # fmt: skip
    cache = _GROUPED_TERMS.setdefault(forcefield, {})
    if key not in cache:
        if len(cache) >= _GROUPED_TERMS_PER_FORCEFIELD:
            del cache[next(iter(cache))]
        cache[key] = rigid_terms(
            forcefield.kernel_params(), scanned.quartets, scanned.moving, scanned.offsets, sizes
        )
    return cache[key]


def _rigid(forcefield, base, scanned, radians, axes, out):
    """Set every grid point into out (G, N, 3) float32; return the energies (G,) kJ/mol.

    Up to MAX_GROUPED_ATOMS atoms the terms are scored by groups, each on the
    sub-grid of the torsions it depends on (kernels.rigidscan); larger systems
    are scored point by point (with the cell list under a cutoff).
    """
    params = forcefield.kernel_params()
    grouped = _grouped_terms(forcefield, scanned, [len(a) for a in axes])
    threads = numba.get_num_threads() > 1
    if grouped is None:
        parallel = threads and radians.shape[0] * base.shape[0] ** 2 >= MIN_THREADED_WORK
        kernel = _rigidscan.rigid_frames if parallel else _rigidscan.rigid_frames_serial
        return kernel(
            params, base, scanned.quartets, scanned.moving, scanned.offsets, scanned.signs,
            radians, out,
        )  # fmt: skip
    kernel = (
        _rigidscan.rigid_grid
        if threads and grouped.work >= MIN_THREADED_WORK
        else _rigidscan.rigid_grid_serial
    )
    return kernel(
        params, base, scanned.quartets, scanned.moving, scanned.offsets, scanned.signs, radians,
        grouped.groups, grouped.terms, out,
    )  # fmt: skip
