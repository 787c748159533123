"""The search of a relaxed scan: relaxations of every grid point and wavefront propagation.

Every grid point holds its scanned torsions at the grid values; the other
torsions are optimised (annealing: :mod:`torsionkit.kernels.relax`; descents:
:mod:`torsionkit.kernels.descent`). Two searches, by the force field:

- With analytic gradients (LJ + Coulomb or MMFF94's forms, no cutoff, no
  CMAP: the descent is cheap), a **basin-hopping wavefront**
  (:func:`hopping_wavefront`). Each point is annealed from its rigid
  conformation (`n_sweeps`) and descended (quasi-Newton), and descended once
  from the rigid conformation itself, keeping the lower. The wavefront then
  propagates by descents only: each point descends from its neighbours'
  minima, each carried to the point's angles with the relaxed torsions
  compensating (:mod:`torsionkit.kernels.transfer`, as a constrained
  optimiser such as TorsionDrive's moves a geometry to its new grid angle)
  instead of swung there by the held torsion alone, until no point gets
  lower. Then `HOP_ROUNDS` rounds of basin hopping: every point hops from
  its own minimum and descends, a lower minimum replacing the point's and
  propagating to its neighbours. Half the hops (`HOP_CROSS`) are crossovers:
  a block of up to `HOP_CROSS_BLOCK` consecutive relaxed torsions takes
  the angles of another point's minimum, a fragment of that conformation
  put in this one; the others turn `HOP_TORSIONS` random relaxed torsions,
  each by a uniform angle in (-180, 180) degrees. A hop's descent still
  `ABANDON_MARGIN` above its point after `ABANDON_STEP` steps is abandoned
  (it would rarely end lower; that halves the hops' cost on the peptide).
  Each descent starts from the inverse Hessian of the minimum it leaves (its
  own for a hop, the neighbour's in the wavefront): from one or two turned
  torsions that took 2.5-3x fewer steps than the scaled identity (peptide,
  steric 3-5 against 10-11 ms, amber14 7-8 against 22-37 ms a descent).
  The wavefront's descents, which mostly start with atoms overlapping, reset
  that inverse Hessian each time their energy falls tenfold above
  `CLASH_ENERGY`. The search's descents (from the rigid and annealed
  starts, the wavefront's, the hops') stop at `SEARCH_TOLERANCE`, and a
  point seeds its neighbours again only once `PROPAGATE_MARGIN` lower than
  when it last did; at the end every point descends to `POLISH_TOLERANCE`
  and the wavefront runs once more at that tolerance with no margin, so the
  guarantees below hold.
  That settle also runs before the hops, so they start from the result of a
  scan without them and, lowering points only, end at or below it.
  The annealed wavefront below restarts the search from hot at every
  neighbour; hopping keeps what a minimum got right and changes a few
  torsions, which found lower minima per CPU second on the peptide, and the
  crossovers lower points by what other points found (docs/algorithms.md).
- Otherwise (gradients by differences: cutoffs, CMAP), the annealed
  wavefront of TorsionDrive (:func:`annealed_wavefront`): each point is
  annealed and searched (pattern search), neighbours' relaxed conformations
  seed it again (annealed) until none gets lower, then once more without
  annealing.

Either way a point only ever takes a lower conformation (by more than
WAVEFRONT_TOLERANCE), so it ends at or below its rigid start and at or below
the local minimum from each neighbour's final conformation brought to its
angles (carried, in the basin-hopping wavefront; set, in the annealed one).
The randomness (annealing streams, hop turns) comes from the caller's
Generator in a fixed order, so the result does not depend on the threads. Angles in radians,
energies kJ/mol; nothing is validated here.
"""

from __future__ import annotations

import numpy as np

from torsionkit.constants import MOLAR_GAS_CONSTANT
from torsionkit.kernels import descent as _descent
from torsionkit.kernels import dihedral as _dihedral
from torsionkit.kernels import gradient as _gradient
from torsionkit.kernels import relax as _relax

__all__ = [
    "HOP_CROSS",
    "HOP_CROSS_BLOCK",
    "HOP_ROUNDS",
    "HOP_TORSIONS",
    "RELAX_DESCENT_STEPS",
    "WAVEFRONT_TOLERANCE",
    "annealed_wavefront",
    "hopping_wavefront",
    "wavefront",
]

#: A wavefront relaxation replaces a grid point only if it is lower by more than this (kJ/mol).
WAVEFRONT_TOLERANCE = 1e-3

# The cap on quasi-Newton steps per descent: the 140-atom peptide's 42
# torsions converge in ~150-300 steps from a rigid or annealed start.
RELAX_DESCENT_STEPS = 500

#: Rounds of basin hopping (one hop per grid point each, then propagation).
HOP_ROUNDS = 30

#: Torsions a hop turns (at most all the relaxed ones).
HOP_TORSIONS = 3

#: The share of hops that copy a block of 1..HOP_CROSS_BLOCK consecutive
#: relaxed torsions (in the molecule's torsion order) from another grid
#: point's minimum instead of turning HOP_TORSIONS at random.
HOP_CROSS = 0.5
HOP_CROSS_BLOCK = 12

#: A hop's descent still more than ABANDON_MARGIN (kJ/mol) above its point's
#: minimum after ABANDON_STEP steps is abandoned (the wavefront's descents are not).
ABANDON_STEP = 50
ABANDON_MARGIN = 20.0

#: Gradient tolerance (kJ/mol/rad) of the wavefront's and the hops' descents;
#: the cold descents and a last one of every point go to POLISH_TOLERANCE.
SEARCH_TOLERANCE = 0.5
POLISH_TOLERANCE = 1e-2

#: A point seeds its neighbours again only once it is this much (kJ/mol) lower
#: than when it last did.
PROPAGATE_MARGIN = 1.0

#: The wavefront's descents start from a neighbour's minimum turned 30 degrees
#: or so, often with atoms overlapping (1e8-1e13 kJ/mol on the peptide): above
#: this energy (kJ/mol) they forget their curvature each time the energy falls
#: tenfold (``kernels.descent.descend_from``'s `clash`).
CLASH_ENERGY = 1e3

#: A neighbour's minimum is carried to a point's angles in steps of at most
#: this (radians), the relaxed torsions compensating (``kernels.transfer``):
#: its descent takes ~20 evaluations, not ~100-200.
TRANSFER_STEP = np.deg2rad(10.0)

_KT_HOT = MOLAR_GAS_CONSTANT * 600.0
_KT_COLD = MOLAR_GAS_CONSTANT * 10.0
_STEP_HOT, _STEP_COLD = np.deg2rad(60.0), np.deg2rad(5.0)


def _seeds(rng: np.random.Generator, n: int) -> np.ndarray:
    return rng.integers(0, np.iinfo(np.int64).max, size=n, dtype=np.int64).astype(np.uint64)


def wavefront(
    params, rigid, radians, scanned, relaxed, neighbors, rng, n_sweeps, max_iterations, limit, info
):
    """Relax every grid point of `rigid` (G, N, 3) float64; returns the relaxed copy.

    `radians` (G, H) the scanned angles, `scanned`/`relaxed` TorsionSets,
    `neighbors` (G, K) grid neighbours (-1: none), `limit` the energy upper
    limit or None. Fills ``info`` (n_relaxations, n_iterations, converged).
    """
    search = (
        hopping_wavefront if _gradient.analytic_gradient_supported(params) else annealed_wavefront
    )
    return search(
        params, rigid, radians, scanned, relaxed, neighbors, rng, n_sweeps, max_iterations,
        limit, info,
    )  # fmt: skip


def _sources(active, neighbors, energies, limit):
    """(sources, targets) of one wavefront round from the `active` points."""
    if limit is not None:
        active = active[energies[active] - energies.min() <= limit]
    sources, targets = [], []
    for q in active:
        for p in neighbors[q]:
            if p >= 0:
                sources.append(q)
                targets.append(p)
    return np.asarray(sources, dtype=np.int64), np.asarray(targets, dtype=np.int64)


def _take_lower(xyz, energies, trial, trial_energies, targets, hess=None, trial_hess=None):
    """Points of `targets` whose trial is lower by WAVEFRONT_TOLERANCE take it (lowest first).

    Returns the improved points, sorted (int64).
    """
    improved = set()
    for n in np.argsort(trial_energies, kind="stable"):
        p = targets[n]
        if trial_energies[n] < energies[p] - WAVEFRONT_TOLERANCE:
            energies[p] = trial_energies[n]
            xyz[p] = trial[n]
            if hess is not None:
                hess[p] = trial_hess[n]
            improved.add(int(p))
    return np.asarray(sorted(improved), dtype=np.int64)


def hopping_wavefront(
    params, rigid, radians, scanned, relaxed, neighbors, rng, n_sweeps, max_iterations, limit, info
):
    """The basin-hopping wavefront (module notes); same arguments as :func:`wavefront`."""
    n_points = rigid.shape[0]
    n_torsions = len(relaxed)
    held = (scanned.quartets, scanned.moving, scanned.offsets, scanned.signs)
    xyz = rigid.copy()
    if n_torsions == 0:
        info["n_relaxations"] = n_points
        return xyz
    torsions = (relaxed.quartets, relaxed.moving, relaxed.offsets)

    def descend(frames, values, hess, warm, targets=None, clash=np.inf, tolerance=None,
                transfer_step=0.0):  # fmt: skip
        """Descents of frames; with `targets`, each abandoned if still far above its point."""
        info["n_relaxations"] += frames.shape[0]
        evaluations = np.zeros(frames.shape[0], dtype=np.int64)
        ceilings = None
        if targets is not None and ABANDON_STEP > 0:
            ceilings = energies[targets] + ABANDON_MARGIN
        out = _descent.descend_frames(
            params, frames, *torsions, *held, np.ascontiguousarray(values),
            RELAX_DESCENT_STEPS, hess, warm, ceilings, ABANDON_STEP,
            SEARCH_TOLERANCE if tolerance is None else tolerance, clash=clash,
            evaluations=evaluations, transfer_step=transfer_step,
        )  # fmt: skip
        info["n_evaluations"] = info.get("n_evaluations", 0) + int(evaluations.sum())
        return out

    hess = np.zeros((n_points, n_torsions, n_torsions))
    cold = np.zeros(n_points, dtype=np.bool_)
    # Each point: annealed from its rigid conformation, then descended; and
    # descended from the rigid conformation itself (so, after the settle's
    # polish, it ends no higher than a local minimisation from there). The
    # lower of the two is kept.
    if n_sweeps > 0:
        _relax.relax_frames(
            params, xyz, *torsions, *held, radians, n_sweeps, _KT_HOT, _KT_COLD, _STEP_HOT,
            _STEP_COLD, 0.0, 1.0, _seeds(rng, n_points),
        )  # fmt: skip
        info["n_relaxations"] += n_points
    energies = descend(xyz, radians, hess, cold, tolerance=SEARCH_TOLERANCE)
    if n_sweeps > 0:
        local = rigid.copy()
        local_hess = np.zeros_like(hess)
        local_energies = descend(local, radians, local_hess, cold, tolerance=SEARCH_TOLERANCE)
        lower = local_energies < energies
        xyz[lower] = local[lower]
        hess[lower] = local_hess[lower]
        energies[lower] = local_energies[lower]

    sent = np.full(n_points, np.inf)  # each point's energy when it last seeded its neighbours

    def propagate(active, margin=PROPAGATE_MARGIN, tolerance=None, carry=False):
        """Descents from the active points' minima into their neighbours, until none improves.

        A point seeds its neighbours only if `margin` lower than when it last
        did; with `carry` the seeds are carried (``TRANSFER_STEP``), else
        their held torsions set. Returns False if `max_iterations` rounds did
        not settle it.
        """
        for _ in range(max_iterations):
            active = active[energies[active] < sent[active] - margin]
            sent[active] = energies[active]
            sources, targets = _sources(active, neighbors, energies, limit)
            if targets.size == 0:
                return True
            info["n_iterations"] += 1
            trial = xyz[sources].copy()
            trial_hess = hess[sources].copy()
            trial_energies = descend(
                trial,
                radians[targets],
                trial_hess,
                np.ones(targets.size, dtype=np.bool_),
                clash=CLASH_ENERGY,
                tolerance=tolerance,
                transfer_step=TRANSFER_STEP if carry else 0.0,
            )
            active = _take_lower(xyz, energies, trial, trial_energies, targets, hess, trial_hess)
        return active.size == 0

    def settle():
        """Every point to POLISH_TOLERANCE, then carried seeds with no margin until none improves.

        The search's descents stopped at SEARCH_TOLERANCE and skipped small
        gains; after this each point is at or below the local minimum from
        each neighbour's seed. Returns False if it did not settle.
        """
        if SEARCH_TOLERANCE <= POLISH_TOLERANCE and PROPAGATE_MARGIN <= 0.0:
            return True
        energies[:] = descend(xyz, radians, hess, np.ones(n_points, dtype=np.bool_),
                              tolerance=POLISH_TOLERANCE)  # fmt: skip
        return propagate(np.arange(n_points), 0.0, POLISH_TOLERANCE, carry=True)

    # Settled before the hops too: the hops then start from the result of a
    # scan without them, and only ever lower a point, so a scan with hops is
    # at or below one without at every point.
    converged = propagate(np.arange(n_points), carry=True)
    converged = settle() and converged
    turns = np.zeros(n_torsions)
    for _ in range(HOP_ROUNDS):
        # Every point (within the energy limit) hops from its own minimum.
        hoppers = np.arange(n_points)
        if limit is not None:
            hoppers = hoppers[energies - energies.min() <= limit]
        trial = np.empty((hoppers.size, *xyz.shape[1:]))
        for n, g in enumerate(hoppers):
            _hop_turns(rng, xyz, g, relaxed, turns)
            _dihedral.turn_torsions(xyz[g], *torsions, turns, trial[n])
        trial_hess = hess[hoppers]
        trial_energies = descend(
            trial,
            radians[hoppers],
            trial_hess,
            np.ones(hoppers.size, dtype=np.bool_),
            hoppers,
        )
        improved = _take_lower(xyz, energies, trial, trial_energies, hoppers, hess, trial_hess)
        converged = propagate(improved, carry=True) and converged
    if HOP_ROUNDS > 0:
        converged = settle() and converged
    info["converged"] = converged
    return xyz


def _hop_turns(rng, xyz, g, relaxed, turns) -> None:
    """The turns (radians) of point `g`'s next hop, into `turns`.

    With probability HOP_CROSS a crossover: a block of 1 to HOP_CROSS_BLOCK
    consecutive relaxed torsions (the order runs along the molecule) takes
    the angles of another point's minimum, as a fragment of that conformation
    put in this one. Otherwise HOP_TORSIONS distinct torsions, each turned by
    a uniform angle in (-pi, pi).
    """
    n_points, n_torsions = xyz.shape[0], turns.shape[0]
    turns[:] = 0.0
    if n_points > 1 and rng.uniform() < HOP_CROSS:
        donor = int(rng.integers(n_points - 1))
        donor += donor >= g
        block = int(rng.integers(1, HOP_CROSS_BLOCK + 1))
        picked = (int(rng.integers(n_torsions)) + np.arange(block)) % n_torsions
        both = _dihedral.dihedrals_serial(xyz[[donor, g]], relaxed.quartets)
        # a turn moves the dihedral by +turn (l's side moves) or -turn (i's)
        change = np.angle(np.exp(1j * (both[0, picked] - both[1, picked])))
        turns[picked] = relaxed.signs[picked] * change
    else:
        n_turned = min(HOP_TORSIONS, n_torsions)
        picked = rng.choice(n_torsions, n_turned, replace=False)
        turns[picked] = rng.uniform(-np.pi, np.pi, n_turned)


def _propagate(run, radians, xyz, energies, active, neighbors, sweeps, limit, max_iterations, info):
    """Re-relax the neighbours of the `active` points from their conformations.

    A point takes a neighbour's relaxation (``run`` with `sweeps` annealing
    sweeps) if it is lower by WAVEFRONT_TOLERANCE; the points that improved are
    the next round's sources. `xyz` and `energies` are updated in place.
    Returns whether it converged within `max_iterations`.
    """
    for _ in range(max_iterations):
        sources, targets = _sources(active, neighbors, energies, limit)
        if targets.size == 0:
            return True
        trial = xyz[sources].copy()
        trial_energies = run(trial, np.ascontiguousarray(radians[targets]), sweeps)
        info["n_relaxations"] += len(targets)
        info["n_iterations"] += 1
        active = _take_lower(xyz, energies, trial, trial_energies, targets)
        if active.size == 0:
            return True
    return False


def annealed_wavefront(
    params, rigid, radians, scanned, relaxed, neighbors, rng, n_sweeps, max_iterations, limit, info
):
    """TorsionDrive's annealed wavefront (module notes); same arguments as :func:`wavefront`."""
    # Gradients by differences (cutoffs, CMAP) cost 2 trials per torsion and
    # step: there the pattern search to 0.1 degree is cheaper than the descent
    # (measured on MMFF94 before its analytic gradient: 0.56 s against 0.75 s CPU).
    greedy_step, greedy_min = np.deg2rad(10.0), np.deg2rad(0.1)

    def run(xyz, values, sweeps=n_sweeps):
        return _relax.relax_frames(
            params, xyz, relaxed.quartets, relaxed.moving, relaxed.offsets,
            scanned.quartets, scanned.moving, scanned.offsets, scanned.signs, values,
            sweeps, _KT_HOT, _KT_COLD, _STEP_HOT, _STEP_COLD, greedy_step, greedy_min,
            _seeds(rng, xyz.shape[0]),
        )  # fmt: skip

    xyz = rigid.copy()
    energies = run(xyz, radians)
    info["n_relaxations"] = xyz.shape[0]
    if len(relaxed) == 0:
        return xyz
    # The annealing may leave the basin of the rigid start for a higher one: each
    # point also gets the bottom of its own basin (no annealing).
    local = rigid.copy()
    local_energies = run(local, radians, 0)
    info["n_relaxations"] += local.shape[0]
    lower = local_energies < energies
    xyz[lower] = local[lower]
    energies[lower] = local_energies[lower]
    everything = np.arange(xyz.shape[0])
    annealed = _propagate(
        run, radians, xyz, energies, everything, neighbors, n_sweeps, limit, max_iterations, info
    )
    # Warm starts: each point also searches (no annealing) from its neighbours'
    # relaxed conformations, until nothing improves.
    warm = _propagate(
        run, radians, xyz, energies, everything, neighbors, 0, limit, max_iterations, info
    )
    info["converged"] = annealed and warm
    return xyz
