"""Conformer ensembles: search in torsion space, minimise, prune by symmetric RMSD.

:func:`conformers` finds distinct low-energy conformers of one molecule:

1. **starts**: the input frame, any `starts` given, and, for a molecule
   with a flexible ring when RDKit is there (``ring_starts="auto"``), two
   ETKDGv3 conformers with the input's stereo
   (:mod:`torsionkit.conformers.rings`), so that other ring conformations
   (chair or boat, axial or equatorial substituents) are searched too;
2. **search**: a Metropolis Monte Carlo chain (:class:`torsionkit.MonteCarlo`)
   over the rotatable torsions from each start structure, at a high
   temperature (2000 K by default) with moves uniform over the whole circle
   (`step` 180 degrees) so that consecutive candidates lie in other basins; a
   frame every `stride` steps is a candidate, and so is each start itself.
   With several `temperatures` the chain is replica exchange
   (:class:`torsionkit.ReplicaExchange`) and candidates come from the lowest;
3. **minimise, coarse**: each candidate is annealed briefly (300 K down to
   10 K) and minimised by a greedy descent in torsion space
   (:func:`torsionkit.conformers.minimise.minimise_torsions`, the relaxed
   scan's compiled loop) down to steps of :data:`COARSE_STEP` degrees;
4. **minimise, fine**: in ascending energy, candidates more than 0.75 `rmsd`
   from each other are refined down to :data:`FINE_STEP`, in batches, until
   `n` refined ones are distinct; near duplicates are not refined (most of a
   minimisation's time goes into its fine steps, and they would end in a
   minimum already found);
5. **prune**: refined candidates in order of energy are kept unless their
   heavy-atom RMSD after optimal superposition, least over the automorphisms
   of the heavy-atom bond graph (:mod:`torsionkit.conformers.symmetry`), to
   one already kept is at most `rmsd` (nm); those more than `energy_window`
   above the lowest are dropped, and at most `n` are kept. A cheap lower
   bound (distances to the centroid) rules out most pairs; the rest are
   scored in a few vectorised calls per chunk of candidates.

Only torsions turn: bond lengths, bond angles and ring conformations
(puckers, chair or boat) are those of the start structures. Other ring
conformations come from the ETKDG ring starts (above) or from `starts`.
Conformers from different starts keep their start's bond lengths and angles,
which the energies (torsion and non-bonded terms only) leave out.
"""

from __future__ import annotations

import math
import numbers
import warnings

import mdtraj as md
import numpy as np

from torsionkit import config
from torsionkit._validation import as_count, as_finite_scalar, describe, ensure_finite
from torsionkit.conformers.minimise import minimise_torsions
from torsionkit.conformers.result import ConformerSet
from torsionkit.conformers.rings import AUTO_RING_STARTS
from torsionkit.conformers.rings import ring_starts as ring_starts_of
from torsionkit.conformers.rmsd import atom_classes, class_radii, pair_rmsd
from torsionkit.conformers.symmetry import MAX_AUTOMORPHISMS, automorphisms
from torsionkit.errors import InputError, InputTypeError
from torsionkit.seeding import as_seed_sequence

__all__ = ["DEFAULT_TEMPERATURES", "check_molecule_size", "check_options", "conformers"]

#: Temperature of the search chain, kelvin: hot, so that it crosses torsion
#: barriers and each candidate starts in another basin.
DEFAULT_TEMPERATURES = (2000.0,)

# Candidates per conformer asked for, by default, and their floor.
_OVERSAMPLE, _MIN_CANDIDATES = 1.5, 30

#: Last greedy step (degrees) of the minimisation every candidate gets, and
#: of the refinement that only candidates distinct at that stage get.
COARSE_STEP, FINE_STEP = 10.0, 2.0

# Monte Carlo steps between candidates, per torsion.
_STRIDE = 2

# Annealing sweeps before the coarse descent.
_ANNEAL_SWEEPS = 2

# Refined at least (when there are): the lowest after refinement need not be
# the lowest before it, so a small n still refines a few.
_MIN_REFINED = 10

# Coarse near duplicates are within this fraction of rmsd: coarse minima are
# a few degrees off, so two a little more than rmsd apart after refinement may
# be within rmsd before it.
_COARSE_RMSD = 0.75

# Candidates pruned per vectorised round (pairs within a chunk cost chunk**2).
_CHUNK = 64


def check_molecule_size(frame: md.Trajectory) -> None:
    """Refuse a system above ``config.CONFORMER_MAX_ATOMS`` (a solvated box, not a molecule).

    Raises
    ------
    InputError
        Naming the atom and residue counts.
    """
    if frame.n_atoms > config.CONFORMER_MAX_ATOMS:
        raise InputError(
            f"conformers searches one molecule of at most {config.CONFORMER_MAX_ATOMS} atoms; "
            f"the input has {frame.n_atoms} atoms in {frame.topology.n_residues} residues "
            "(strip solvent and ions first, e.g. torsionkit prep --strip-solvent)"
        )


def conformers(
    frame,
    n: int = 50,
    molecule=None,
    forcefield=None,
    rmsd: float = 0.05,
    energy_window=None,
    seed=0,
    *,
    starts=None,
    ring_starts="auto",
    n_candidates=None,
    stride=None,
    temperatures=DEFAULT_TEMPERATURES,
    step: float = 180.0,
    max_automorphisms: int = MAX_AUTOMORPHISMS,
    progress: bool = False,
) -> ConformerSet:
    """Distinct low-energy conformers of one molecule, by search in torsion space.

    Parameters
    ----------
    frame : mdtraj.Trajectory
        One frame: the start structure (``traj[0]``), nm. Not modified. Its
        bond lengths, angles and ring conformations are kept (conformers
        grown from `ring_starts` carry those of their ETKDG start).
    n : int
        At most this many conformers are returned.
    molecule : torsionkit.Molecule, optional
        The bond graph of `frame`; built from it by default.
    forcefield : torsionkit.ForceField, optional
        The energy; default ``ForceField.steric(molecule)``.
    rmsd : float
        Pruning threshold in **nm** (0.05 nm = 0.5 Angstrom): every two
        conformers returned differ by more than this heavy-atom RMSD after
        optimal superposition, least over the molecule's symmetries.
    energy_window : float, optional
        kJ/mol: drop conformers more than this above the lowest found.
    seed : int, numpy.random.SeedSequence, numpy.random.Generator or None
        All randomness derives from it (one ``SeedSequence``, spawned per
        start and for the minimisation; see :mod:`torsionkit.seeding`): the
        same int seed gives the same conformers, bit for bit; None is fresh
        entropy.
    starts : mdtraj.Trajectory, optional
        Further start structures of the same atoms, e.g. ETKDG conformers with
        other ring conformations; the search runs from `frame` and from each
        of these, sharing the candidates.
    ring_starts : "auto" or int
        ETKDGv3 start structures added for other ring conformations
        (:func:`torsionkit.conformers.rings.ring_starts`). "auto" (default):
        2 when RDKit is installed, `molecule` came from RDKit
        (:func:`torsionkit.from_rdkit`, an SDF) and it has a flexible ring
        (non-aromatic, 4 or more atoms, a single bond between two sp3 ring
        atoms), else none. An int: that many, for any molecule (RDKit needed;
        bond orders as :func:`torsionkit.to_rdkit` assigns them). 0: none.
    n_candidates : int, optional
        Candidates minimised in all, starts included (default
        ``max(ceil(1.5 n), 30)``); only those distinct after a coarse
        minimisation are refined (``info["n_refined"]``).
    stride : int, optional
        Monte Carlo steps (per replica) between candidates (default 2 per
        torsion).
    temperatures : sequence of float
        Kelvin. One temperature (default 2000 K, :data:`DEFAULT_TEMPERATURES`):
        a Metropolis chain; several: replica exchange, candidates from the
        lowest.
    step : float
        Half-width of a Monte Carlo torsion move, degrees (default 180: a
        uniform new angle, so that candidates decorrelate within `stride`).
    max_automorphisms : int
        Cap on the symmetries enumerated (default 1000). If a molecule has
        more, a warning says so and the RMSD is least over the first ones
        only, so a few symmetry-equivalent conformers may both be kept.
    progress : bool
        Show the sampler's progress bar.

    Returns
    -------
    ConformerSet
        ``trajectory`` (lowest energy first), ``energies`` (ascending, kJ/mol,
        equal to ``forcefield.energy(trajectory)``), ``info``.

    Raises
    ------
    TypeError
        If `frame` is not a Trajectory, `starts` not a Trajectory, `seed`
        not a seed (see :mod:`torsionkit.seeding`), `forcefield` not a
        ForceField, `ring_starts` neither "auto" nor an int, or `n`,
        `n_candidates`, `stride` or `max_automorphisms` not an integer.
    MissingExtraError
        If `ring_starts` is a positive int and RDKit is not installed.
    ValueError
        If `frame` holds more than one frame or non-finite coordinates; `seed`
        is a negative int; `n`, `n_candidates`, `stride` or
        `max_automorphisms` is below 1; `ring_starts` is negative; `rmsd` or
        `energy_window` is negative; `temperatures` is empty, not positive or
        repeats a value; the molecule, force field or `starts` are for
        another number of atoms.

    Notes
    -----
    Amide C-N bonds are not turned (as in :class:`torsionkit.MonteCarlo`):
    their cis or trans form is that of the starts. Hydrogen rotors
    (methyl, hydroxyl) are turned, but hydrogens do not count in the RMSD.
    """
    from torsionkit.forcefield.forcefield import model_of
    from torsionkit.sampling import MonteCarlo, ReplicaExchange

    frame = _one_frame(frame)
    check_molecule_size(frame)
    n, rmsd, energy_window, n_ring, n_candidates, stride, temps, step, max_automorphisms = (
        check_options(
            n=n, rmsd=rmsd, energy_window=energy_window, ring_starts=ring_starts,
            n_candidates=n_candidates, stride=stride, temperatures=temperatures, step=step,
            max_automorphisms=max_automorphisms,
        ).values()
    )  # fmt: skip
    root = as_seed_sequence(seed)
    molecule, forcefield = model_of(frame, molecule, forcefield)
    _warn_fragments(molecule)
    start_xyz = _starts(frame, starts)
    etkdg = ring_starts_of(frame, molecule, n_ring, root.spawn(1)[0], auto=ring_starts == "auto")
    start_xyz = np.ascontiguousarray(np.concatenate([start_xyz, etkdg]))
    if n_candidates is None:
        n_candidates = max(math.ceil(_OVERSAMPLE * n), _MIN_CANDIDATES)
    torsions = molecule.rotatable_torsions(exclude_amides=True, move="smaller")
    n_torsions = len(torsions)
    if stride is None:
        stride = max(1, _STRIDE * n_torsions)

    # One child sequence per start's sampler, one for the minimisation.
    children = root.spawn(len(start_xyz) + 1)
    candidates = [start_xyz]
    if n_torsions:
        per_start = math.ceil(max(n_candidates - len(start_xyz), 0) / len(start_xyz))
        for start, child in zip(start_xyz, children, strict=False):
            if per_start == 0:
                break
            rng = np.random.default_rng(child)
            common = dict(torsions=torsions, step=step, seed=rng)
            if len(temps) == 1:
                sampler = MonteCarlo(molecule, forcefield, temperature=temps[0], **common)
            else:
                sampler = ReplicaExchange(
                    molecule, forcefield, temperatures=temps, exchange_every=stride, **common
                )
            run = sampler.run(start, n_steps=per_start * stride, stride=stride, progress=progress)
            candidates.append(run.trajectory.xyz.astype(np.float64))
    xyz = np.ascontiguousarray(np.concatenate(candidates), dtype=np.float64)
    symmetry = automorphisms(molecule, max_automorphisms)
    if symmetry.capped:
        warnings.warn(
            f"the molecule has more than {max_automorphisms} heavy-atom symmetries; the "
            f"RMSD is least over the first {max_automorphisms} only, so some "
            "symmetry-equivalent conformers may be kept (raise max_automorphisms)",
            stacklevel=2,
        )
    n_candidates = xyz.shape[0]
    if n_torsions:
        seeds = np.random.default_rng(children[-1]).integers(
            0, np.iinfo(np.int64).max, size=xyz.shape[0], dtype=np.int64
        )
        refined, energies, keep = _minimise(
            forcefield, xyz, torsions, seeds.astype(np.uint64), symmetry, rmsd, n
        )
        xyz = xyz[refined]
    n_refined = xyz.shape[0]
    xyz32 = xyz.astype(np.float32)
    if not n_torsions:
        # The energies of the coordinates returned, as forcefield.energy gives them.
        energies = forcefield.energy(xyz32)
    if energy_window is not None or not n_torsions:
        keep = _prune(xyz32, energies, symmetry, rmsd, energy_window, n)
    traj = md.Trajectory(xyz32[keep], frame.topology, time=np.arange(len(keep), dtype=np.float64))
    info = {
        "n_candidates": int(n_candidates),
        "n_refined": int(n_refined),
        "n_starts": len(start_xyz),
        "n_ring_starts": len(etkdg),
        "n_torsions": n_torsions,
        "n_automorphisms": len(symmetry),
        "automorphisms_capped": symmetry.capped,
        "seed": seed if isinstance(seed, numbers.Integral) else None,
    }
    return ConformerSet(traj, energies[keep].copy(), molecule, rmsd, info)


def _minimise(forcefield, xyz, torsions, seeds, symmetry, rmsd, n) -> np.ndarray:
    """Minimise candidates (in place) coarsely, then finely only those pruning may keep.

    Every candidate is annealed and descended down to a coarse step
    (:data:`COARSE_STEP`); in ascending coarse energy, those more than 0.75
    `rmsd` from each other are refined down to :data:`FINE_STEP`, in batches, until
    `n` of the refined ones are distinct (at least :data:`_MIN_REFINED` are
    refined) or none is left. A near duplicate
    at the coarse stage is not refined: refining it would cost most of a
    minimisation and end in a minimum already found. Returns the indices of
    the refined candidates (ascending), the energies of their float32
    coordinates (as ``forcefield.energy`` gives them) and the indices into
    those that pruning with no energy window keeps.
    """
    minimise_torsions(
        forcefield, xyz, torsions, seeds, n_sweeps=_ANNEAL_SWEEPS, min_step=COARSE_STEP
    )
    threshold = _COARSE_RMSD * rmsd
    coarse = _prune(
        xyz.astype(np.float32), forcefield.energy(xyz), symmetry, threshold, None, len(xyz)
    )
    pending = coarse.tolist()
    refined: list[int] = []
    distinct = 0
    while pending and distinct < n:
        size = max(n - distinct, _MIN_REFINED - len(refined))
        batch, pending = pending[:size], pending[size:]
        part = np.ascontiguousarray(xyz[batch])
        minimise_torsions(
            forcefield, part, torsions, seeds[batch], n_sweeps=0,
            greedy_step=COARSE_STEP / 2.0, min_step=FINE_STEP,
        )  # fmt: skip
        xyz[batch] = part
        refined = sorted(refined + batch)
        sub = xyz[refined].astype(np.float32)
        energies = forcefield.energy(sub)
        keep = _prune(sub, energies, symmetry, rmsd, None, n)
        distinct = len(keep)
    return np.asarray(refined, dtype=np.int64), energies, keep


def _prune(xyz32, energies, symmetry, rmsd, energy_window, n) -> np.ndarray:
    """Indices kept: ascending energy, within the window, > rmsd from each other, at most n.

    Greedy: a candidate is kept unless it is within `rmsd` of one kept before
    it. Candidates go in chunks of :data:`_CHUNK`: first against those kept
    in earlier chunks, then against each other, each time in one vectorised
    call for all the pairs a cheap lower bound of the symmetric RMSD
    (distances to the centroid, sorted within symmetry classes) does not
    rule out.
    """
    order = np.lexsort((np.arange(energies.size), energies))
    limit = np.inf if energy_window is None else energies[order[0]] + energy_window
    order = order[energies[order] <= limit]
    heavy = xyz32[:, symmetry.atoms].astype(np.float64)
    heavy -= heavy.mean(axis=1, keepdims=True)
    perms = symmetry.permutations
    radii = class_radii(heavy, atom_classes(perms))
    n_atoms = max(heavy.shape[1], 1)
    cut = rmsd * rmsd * (1.0 + 1e-9) + 1e-18  # rounding must not rule out a near one
    kept: list[int] = []
    for start in range(0, order.size, _CHUNK):
        if len(kept) >= n:
            break
        chunk = order[start : start + _CHUNK]
        if kept:
            old = np.asarray(kept)
            bound = np.sum((radii[chunk][:, None] - radii[old][None]) ** 2, axis=2) / n_atoms
            c, k = np.nonzero(bound <= cut)
            near = pair_rmsd(heavy, chunk[c], old[k], perms) <= rmsd
            chunk = chunk[~np.isin(np.arange(chunk.size), c[near])]
        bound = np.sum((radii[chunk][:, None] - radii[chunk][None]) ** 2, axis=2) / n_atoms
        a, b = np.nonzero(np.triu(bound <= cut, k=1))
        near = pair_rmsd(heavy, chunk[b], chunk[a], perms) <= rmsd
        duplicate = np.zeros((chunk.size, chunk.size), dtype=bool)
        duplicate[a[near], b[near]] = True
        taken: list[int] = []
        for j in range(chunk.size):
            if len(kept) >= n:
                break
            if not duplicate[taken, j].any():
                taken.append(j)
                kept.append(int(chunk[j]))
    return np.asarray(kept, dtype=np.int64)


def _one_frame(frame) -> md.Trajectory:
    if not isinstance(frame, md.Trajectory):
        raise InputTypeError(
            f"frame must be an mdtraj.Trajectory of one frame, got {describe(frame)}"
        )
    if frame.n_frames != 1:
        raise InputError(
            f"frame must hold exactly one frame, got {frame.n_frames}; pass traj[i] to pick "
            "one, and the others as starts="
        )
    ensure_finite(frame.xyz, "frame.xyz")
    return frame


def _starts(frame, starts) -> np.ndarray:
    """Start coordinates (S, N, 3) float64: frame, then each frame of starts."""
    xyz = [frame.xyz[:1].astype(np.float64)]
    if starts is not None:
        if not isinstance(starts, md.Trajectory):
            raise InputTypeError(f"starts must be an mdtraj.Trajectory, got {describe(starts)}")
        if starts.n_atoms != frame.n_atoms:
            raise InputError(f"starts has {starts.n_atoms} atoms but frame has {frame.n_atoms}")
        ensure_finite(starts.xyz, "starts.xyz")
        xyz.append(starts.xyz.astype(np.float64))
    return np.ascontiguousarray(np.concatenate(xyz))


def _warn_fragments(molecule) -> None:
    """Warn if the molecule is several fragments: no torsion moves one against another."""
    count = molecule.n_fragments
    if count > 1:
        warnings.warn(
            f"the molecule is {count} fragments (a salt, a counterion?): no torsion moves one "
            "fragment against another, so their contacts stay as in the input and count in "
            "every energy; strip counterions first (RDKit: rdMolStandardize.FragmentParent)",
            stacklevel=3,
        )


def check_options(**options) -> dict:
    """Check search options of :func:`conformers` given by name (those of no one molecule).

    A batch checks the options it was given once, before any record is
    searched; :func:`conformers` checks all of them. Returns them checked, in
    the order given: ``ring_starts`` as a count ("auto": the count a molecule
    with a flexible ring gets), ``temperatures`` as a list.

    Raises
    ------
    TypeError
        For a name that is not an option; else as :func:`conformers`.
    ValueError
        As :func:`conformers`, for these arguments.
    """
    unknown = [name for name in options if name not in _OPTION_CHECKS]
    if unknown:
        raise InputTypeError(
            f"unknown option {unknown[0]}=; the search takes " + ", ".join(_OPTION_CHECKS)
        )
    return {name: _OPTION_CHECKS[name](value, name) for name, value in options.items()}


def _non_negative(value, name: str, unit: str) -> float:
    value = as_finite_scalar(value, name)
    if value < 0:
        raise InputError(f"{name} must not be negative ({unit}), got {value}")
    return value


def _optional_count(value, name: str):
    return None if value is None else as_count(value, name, 1)


def _temperatures(value, name: str) -> list[float]:
    """Kelvin: one (a Metropolis chain) or several distinct ones (replica exchange)."""
    temps = [as_finite_scalar(t, f"{name}[{n}]") for n, t in enumerate(np.atleast_1d(value))]
    if not temps:
        raise InputError(f"{name} must hold at least one temperature (kelvin)")
    for n, t in enumerate(temps):
        if t <= 0:
            raise InputError(f"{name}[{n}] must be a positive number of kelvin, got {t}")
    if len(set(temps)) < len(temps):
        raise InputError(f"{name} must differ, got {temps}")
    return temps


def _check_step(value, name: str) -> float:
    from torsionkit.sampling.montecarlo import check_step

    return check_step(value, name)


# The options of `conformers` that do not depend on the molecule, in its order.
_OPTION_CHECKS = {
    "n": lambda v, name: as_count(v, name, 1),
    "rmsd": lambda v, name: _non_negative(v, name, "nm"),
    "energy_window": lambda v, name: None if v is None else _non_negative(v, name, "kJ/mol"),
    "ring_starts": lambda v, name: _ring_count(v),
    "n_candidates": _optional_count,
    "stride": _optional_count,
    "temperatures": lambda v, name: _temperatures(v, name),
    "step": _check_step,
    "max_automorphisms": lambda v, name: as_count(v, name, 1),
}


def _ring_count(ring_starts) -> int:
    if isinstance(ring_starts, str) and ring_starts == "auto":
        return AUTO_RING_STARTS
    if isinstance(ring_starts, bool) or not isinstance(ring_starts, numbers.Integral):
        raise InputTypeError(
            f"ring_starts must be 'auto' or a non-negative integer, got {describe(ring_starts)}"
        )
    if ring_starts < 0:
        raise InputError(f"ring_starts must be 'auto' or a non-negative integer, got {ring_starts}")
    return int(ring_starts)
