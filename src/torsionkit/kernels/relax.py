"""Annealing in torsion space with some torsions held: relaxed scans' and conformers' first phase.

Each frame is relaxed on its own (:func:`relax_frames`): simulated annealing
(Metropolis moves of one torsion at a time, temperature and step size
shrinking geometrically), then optionally a greedy pattern search (turn each
torsion by +-step while that lowers the energy, halving the step when nothing
does). The lowest conformation seen is kept, so a frame never comes back
higher than it went in. The quasi-Newton descent that takes a frame to the
bottom of its basin is :mod:`torsionkit.kernels.descent`.

A one-torsion trial (annealing, pattern search) is scored by
``delta_energy_for`` (the terms coupling the moving side with the rest), or,
for charged force fields without a cutoff (`trial_terms`), as the Monte Carlo
loop scores a step: the old pair energies read from the pair cache of the
current frame (:mod:`torsionkit.kernels.energy.paircache`) and only the
bonded terms crossing the torsion (:mod:`torsionkit.kernels.energy.crossing`;
those on the turned bond itself by angle addition).

Where the time goes (140-atom peptide, 42 relaxed torsions, one core): 40
annealing sweeps are 1680 trials (steric ~9 ms, ~5 us a trial; amber14
~13 ms cached, 25 ms through ``delta_energy_into``). A pattern search crawls
along the coupled valleys of torsion space: its last halvings (1 to 0.1
degree) took ~85% of a relaxation, thousands of trials, and still stopped
~2 kJ/mol above the bottom a descent reaches.

The compiled kernels take the `relax_plan` of the force field first: its
pair form's marker and which gradient a descent takes, so a job compiles
the energy of its own pair form and one gradient path only.

Randomness is a splitmix64 stream per frame, seeded by the caller, so the
result does not depend on how the threads share out the frames.
Angles are radians, energies kJ/mol. Nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.dihedral import copy_frame, torsion_moves
from torsionkit.kernels.energy.bonded import delta_cmap_into
from torsionkit.kernels.energy.crossing import (
    NO_STEP_TERMS,
    delta_axis_torsions,
    delta_crossing_exceptions,
    delta_crossing_torsions,
    step_terms,
)
from torsionkit.kernels.energy.paircache import (
    accept_pairs,
    cache_pays,
    delta_pairs_cached,
    pair_cache,
)
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7
from torsionkit.kernels.energy.total import (
    N_COMPONENTS,
    Buffered,
    LJAll,
    LJScalar,
    LJVector,
    delta_energy_for,
    delta_workspace,
    energy_components_frames,
    form_of,
    total_energy_into,
)
from torsionkit.kernels.gradient import analytic_gradient_supported
from torsionkit.kernels.rotation import axis_rt, axis_rt_into
from torsionkit.kernels.threads import on_threads

__all__ = [
    "NO_TRIAL_TERMS",
    "relax_frame",
    "relax_frames",
    "relax_plan",
    "splitmix64",
    "torsion_trial",
    "trial_flags",
    "trial_terms",
    "trial_workspace",
    "uniform",
]

_GOLDEN = np.uint64(0x9E3779B97F4A7C15)
_MIX1 = np.uint64(0xBF58476D1CE4E5B9)
_MIX2 = np.uint64(0x94D049BB133111EB)

#: A greedy step is taken only if it lowers the energy by more than this (kJ/mol).
_GREEDY_GAIN = 1e-9


@njit(cache=True)
def splitmix64(state):
    """Next 64-bit output of the splitmix64 generator; `state` is uint64 (1,), advanced."""
    state[0] += _GOLDEN
    z = state[0]
    z = (z ^ (z >> np.uint64(30))) * _MIX1
    z = (z ^ (z >> np.uint64(27))) * _MIX2
    return z ^ (z >> np.uint64(31))


@njit(cache=True)
def uniform(state):
    """A float64 uniform on [0, 1) with 53 random bits."""
    return np.float64(splitmix64(state) >> np.uint64(11)) * (1.0 / 9007199254740992.0)


def relax_plan(params, n_atoms):
    """``(form, analytic, differences)``: the first arguments of the compiled relaxations.

    `form` is the pair form's marker (``energy.total.form_of``, with
    `LJScalar` and `LJVector` as one `LJAll`: one specialisation for small
    and large systems), so a job compiles its own pair form's energy only,
    and the torsion and CMAP code only if its force field has those terms
    (the steric model has neither: ~5 s less of a relaxed scan's first
    run). `analytic` is
    True if the descents take the analytic gradient
    (``gradient.analytic_gradient_supported``), else None; `differences` the
    other way round: numba prunes the branch of a None flag before typing
    it (as ``montecarlo.plan``). Plain Python.
    """
    form = form_of(params, n_atoms)
    marker = LJAll if isinstance(form, (LJScalar, LJVector)) else type(form)
    analytic = bool(analytic_gradient_supported(params))
    return (
        marker(form.torsions, form.cmap),
        (True if analytic else None),
        (None if analytic else True),
    )


@njit(cache=True, inline="always")
def trial_workspace(params, frame, offsets):
    """``(scratch, mask, work)`` of `torsion_trial` for the torsions of `offsets`: room for
    the longest moving side (at least 1 row), a zeroed atom mask, the energy's workspace."""
    longest = 1
    for t in range(offsets.shape[0] - 1):
        longest = max(longest, offsets[t + 1] - offsets[t])
    scratch = np.empty((longest, 3), dtype=np.float64)
    mask = np.zeros(frame.shape[0], dtype=np.uint8)
    return scratch, mask, delta_workspace(params, frame.shape[0])


@njit(cache=True)
def torsion_trial(form, params, frame, quartets, moving, offsets, mask, scratch, work, t, theta):
    """Energy change if torsion t turns by theta; the moved coordinates go to scratch."""
    j = quartets[t, 1]
    k = quartets[t, 2]
    point = np.empty(3, dtype=np.float64)
    axis = np.empty(3, dtype=np.float64)
    for d in range(3):
        point[d] = frame[j, d]
        axis[d] = frame[k, d] - frame[j, d]
    rot, trans = axis_rt(point, axis, theta)
    atoms = moving[offsets[t] : offsets[t + 1]]
    n = atoms.shape[0]
    for m in range(n):
        a = atoms[m]
        x, y, z = frame[a, 0], frame[a, 1], frame[a, 2]
        for d in range(3):
            scratch[m, d] = rot[d, 0] * x + rot[d, 1] * y + rot[d, 2] * z + trans[d]
        mask[a] = 1
    change = delta_energy_for(form, params, frame, atoms, mask, scratch[:n], work)
    for m in range(n):
        mask[atoms[m]] = 0
    return change


@njit(cache=True)
def _accept(frame, moving, offsets, scratch, t):
    atoms = moving[offsets[t] : offsets[t + 1]]
    for m in range(atoms.shape[0]):
        for d in range(3):
            frame[atoms[m], d] = scratch[m, d]


#: `trial_terms` of a force field whose trials go through `delta_energy_for`.
NO_TRIAL_TERMS = NO_STEP_TERMS


def trial_terms(params, quartets, moving, offsets, n_atoms):
    """The bonded terms each torsion's turn changes, for the cached one-torsion trial.

    The Monte Carlo loop's ``crossing.step_terms``, where that loop keeps
    the pair cache (no cutoff, ``paircache.cache_pays``) and some
    pair needs a square root (a charge, or the buffered form); else
    `NO_TRIAL_TERMS`, and the trials go through ``delta_energy_for``. Measured on the
    140-atom peptide's 42 torsions (1680 annealing trials): amber14 17 ms
    cached against 25 ms; the steric model (no charges, so no square roots)
    13 ms against 10 ms, the cached row (every column, one pair each) doing
    more per pair than the uncached one (before and after together, fixed
    atoms only). Plain numpy, once per compiled call.
    """
    charged = params.pair_form == PAIR_BUFFERED_14_7 or bool(np.any(params.charge != 0.0))
    if params.cutoff > 0.0 or not charged or not cache_pays(params.pair_form, n_atoms):
        return NO_TRIAL_TERMS
    return step_terms(params, quartets, moving, offsets)


def trial_flags(form, terms, n_torsions):
    """``(cached, uncached, buffered)``: the paths of the one-torsion trial, True or None.

    `cached`: True if `terms` lists the crossing terms of each of the
    `n_torsions` torsions (the cached trial), else None and `uncached` is True
    (`torsion_trial`). `buffered`: True if the cached trial sums MMFF's buffered
    exceptions (`form`, the `relax_plan` marker, is `Buffered`), else None
    and it compiles the LJ ones only. A None path is not compiled (as
    `relax_plan`'s flags). Plain Python.
    """
    cached = terms[1].shape[0] == n_torsions + 1
    buffered = cached and isinstance(form, Buffered)
    return (True if cached else None), (None if cached else True), (True if buffered else None)


# Compiled without numba's reference counting (it allocates nothing: `rt` and
# `cmap_scratch` are the caller's), as the Monte Carlo loop's steps: each array
# view and argument would otherwise cost an atomic incref and decref.
@njit(cache=True, _nrt=False)
def _cached_trial(torsions, cmap, buffered, params, frame, quartets, moving, offsets, mask,
                  scratch, work, t, theta, terms, matrix, cols, ordinary, after, rt,
                  cmap_scratch):  # fmt: skip
    """`torsion_trial` from the pair cache of frame (matrix, cols, ordinary) and crossing `terms`.

    `torsions`, `cmap` (the plan marker's) and `buffered` (`trial_flags`')
    None leave out the torsions' and CMAP's changes and the buffered exceptions.

    The terms the Monte Carlo loop's one-torsion step sums (the crossing
    exceptions and torsions, CMAP, the ordinary pairs' new energies against
    the cached old ones): about half the work of `delta_energy_into`. The
    new pair energies go to `after`, for `_cached_accept`.
    """
    p = params
    j = quartets[t, 1]
    k = quartets[t, 2]
    cos_turn, sin_turn = axis_rt_into(
        frame[j, 0], frame[j, 1], frame[j, 2],
        frame[k, 0] - frame[j, 0], frame[k, 1] - frame[j, 1], frame[k, 2] - frame[j, 2],
        theta, rt,
    )  # fmt: skip
    atoms = moving[offsets[t] : offsets[t + 1]]
    n = atoms.shape[0]
    slot = work[work.shape[0] - 1]
    for m in range(n):
        a = atoms[m]
        x, y, z = frame[a, 0], frame[a, 1], frame[a, 2]
        for d in range(3):
            scratch[m, d] = rt[3 * d] * x + rt[3 * d + 1] * y + rt[3 * d + 2] * z + rt[9 + d]
        mask[a] = 1
        slot[a] = m
    new = scratch[:n]
    rest_ids, rest_off, exc_ids, exc_off, ax_atoms, ax_sign, ax_coef, ax_off = terms
    change = delta_crossing_exceptions(
        p.pair_form, buffered, p.elec_buffer, p.elec_power, p.exc_pairs, p.exc_qq, p.exc_sigma,
        p.exc_eps, exc_ids[exc_off[t] : exc_off[t + 1]], frame, mask, new, slot,
    )  # fmt: skip
    if torsions is not None and p.tor_atoms.shape[0] > 0:
        change += delta_axis_torsions(
            ax_atoms, ax_sign, ax_coef, ax_off[t], ax_off[t + 1], frame, cos_turn, sin_turn
        )
        change += delta_crossing_torsions(
            p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, rest_ids[rest_off[t] : rest_off[t + 1]],
            frame, mask, new, slot,
        )  # fmt: skip
    if cmap is not None and p.cmap_atoms.shape[0] > 0:
        change += delta_cmap_into(
            p.cmap_atoms, p.cmap_map, p.cmap_coeff, p.cmap_size, p.cmap_offsets, p.cmap_ids,
            frame, atoms, mask, new, slot, cmap_scratch,
        )  # fmt: skip
    change += delta_pairs_cached(
        p.pair_form, p.coulomb, p.elec_buffer, p.elec_power, frame, atoms, new, matrix, cols,
        ordinary, after,
    )  # fmt: skip
    for m in range(n):
        mask[atoms[m]] = 0
    return change


@njit(cache=True, inline="always")
def _one_trial(form, params, frame, quartets, moving, offsets, mask, scratch, work, t, theta,
               cached, uncached, buffered, terms, matrix, cols, ordinary, after, rt,
               cmap_scratch):  # fmt: skip
    """The energy change of turning torsion t by theta: cached or through `torsion_trial`.

    One of `cached`, `uncached` is None (`trial_flags`), and its path is not compiled.
    """
    change = 0.0
    if cached is not None:
        change = _cached_trial(form.torsions, form.cmap, buffered, params, frame, quartets,
                               moving, offsets, mask, scratch, work, t, theta, terms, matrix,
                               cols, ordinary, after, rt, cmap_scratch)  # fmt: skip
    if uncached is not None:
        change = torsion_trial(form, params, frame, quartets, moving, offsets, mask, scratch,
                               work, t, theta)  # fmt: skip
    return change


@njit(cache=True, inline="always")
def _one_accept(frame, moving, offsets, scratch, t, cached, matrix, cols, after):
    """Apply the last trial of torsion t (and bring the pair cache up to date)."""
    if cached is not None:
        atoms = moving[offsets[t] : offsets[t + 1]]
        accept_pairs(atoms, scratch[: atoms.shape[0]], matrix, cols, after)
    _accept(frame, moving, offsets, scratch, t)


def relax_frame(params, frame, quartets, moving, offsets, terms, n_sweeps, kt_hot, kt_cold,
                step_hot, step_cold, greedy_step, greedy_min_step, state):  # fmt: skip
    """Anneal then search one frame (N, 3) float64 in place; returns its energy.

    Plain Python: the compiled `_relax_frame` (whose notes give the contract)
    for the `relax_plan` of `params`.
    """
    form = relax_plan(params, frame.shape[0])[0]
    return _relax_frame(
        form, *trial_flags(form, terms, quartets.shape[0]), params,
        frame, quartets, moving, offsets, terms, n_sweeps, kt_hot, kt_cold, step_hot,
        step_cold, greedy_step, greedy_min_step, state,
    )  # fmt: skip


@njit(cache=True, nogil=True)
def _relax_frame(
    form,
    cached,
    uncached,
    buffered,
    params,
    frame,
    quartets,
    moving,
    offsets,
    terms,
    n_sweeps,
    kt_hot,
    kt_cold,
    step_hot,
    step_cold,
    greedy_step,
    greedy_min_step,
    state,
):
    """Anneal then search one frame (N, 3) float64 in place; returns its energy.

    `quartets`, `moving`, `offsets` describe the torsions that may turn (see
    :mod:`torsionkit.kernels.dihedral`); `terms` is their `trial_terms`
    (`NO_TRIAL_TERMS`: every trial through ``delta_energy_for``).
    `n_sweeps` sweeps of T random single
    torsion moves each, uniform in [-step, step], at kT (kJ/mol) from `kt_hot`
    down to `kt_cold` and step (radians) from `step_hot` down to `step_cold`;
    then the greedy search from `greedy_step` down to `greedy_min_step` (none if
    `greedy_step` < `greedy_min_step`). The frame ends as the lowest
    conformation met (the input if none is lower). `form` is the first member
    of the `relax_plan` of `params`; `cached`, `uncached`, `buffered` the
    `trial_flags` of `terms`.
    """
    n_torsions = quartets.shape[0]
    energy = total_energy_into(form, params, frame, np.empty(N_COMPONENTS, dtype=np.float64))
    if n_torsions == 0:
        return energy
    scratch, mask, work = trial_workspace(params, frame, offsets)
    # The one-torsion trials read the old pair energies from the cache of the
    # current frame (built once, ~N^2 pairs, as ~10 trials cost).
    greedy = greedy_step >= greedy_min_step
    matrix = np.zeros((0, 0), dtype=np.float64)
    cols = np.zeros((8, 0), dtype=np.float64)
    ordinary = np.zeros((0, 0), dtype=np.uint8)
    # Numba prunes a bare `if flag is not None` only, not one inside an `and`.
    if cached is not None:  # noqa: SIM102
        if n_sweeps > 0 or greedy:
            matrix, cols, ordinary = pair_cache(params, frame)
    after = np.empty((scratch.shape[0], cols.shape[1]), dtype=np.float64)
    rt = np.empty(12, dtype=np.float64)
    cmap_scratch = np.empty((4, 4, 3), dtype=np.float64)
    best = frame.copy()
    best_energy = energy
    for sweep in range(n_sweeps):
        frac = sweep / max(n_sweeps - 1, 1)
        kt = kt_hot * (kt_cold / kt_hot) ** frac
        step = step_hot * (step_cold / step_hot) ** frac
        for _ in range(n_torsions):
            t = min(int(uniform(state) * n_torsions), n_torsions - 1)
            theta = (2.0 * uniform(state) - 1.0) * step
            change = _one_trial(form, params, frame, quartets, moving, offsets, mask, scratch,
                                work, t, theta, cached, uncached, buffered, terms,
                                matrix, cols,
                                ordinary, after, rt, cmap_scratch)  # fmt: skip
            if change <= 0.0 or uniform(state) < math.exp(-change / kt):
                _one_accept(frame, moving, offsets, scratch, t, cached, matrix, cols, after)
                energy += change
                if energy < best_energy:
                    best_energy = energy
                    copy_frame(frame, best)
    if cached is not None:  # noqa: SIM102
        if n_sweeps > 0 and greedy:
            matrix, cols, ordinary = pair_cache(params, best)
    copy_frame(best, frame)
    energy = best_energy
    step = greedy_step
    rounds = 0
    while step >= greedy_min_step and rounds < 10_000:
        rounds += 1
        moved = False
        for t in range(n_torsions):
            for sign in (1.0, -1.0):
                change = _one_trial(form, params, frame, quartets, moving, offsets, mask, scratch,
                                    work, t, sign * step, cached, uncached, buffered,
                                    terms, matrix, cols, ordinary, after, rt,
                                    cmap_scratch)  # fmt: skip
                if change < -_GREEDY_GAIN:
                    _one_accept(frame, moving, offsets, scratch, t, cached, matrix, cols, after)
                    energy += change
                    moved = True
                    break
        if not moved:
            step *= 0.5
    return energy


def relax_frames(
    params,
    xyz,
    quartets,
    moving,
    offsets,
    held_quartets,
    held_moving,
    held_offsets,
    held_signs,
    held_values,
    n_sweeps,
    kt_hot,
    kt_cold,
    step_hot,
    step_cold,
    greedy_step,
    greedy_min_step,
    seeds,
):
    """Relax every frame of xyz (F, N, 3) float64 in place with the held torsions set.

    Frame f first gets its held torsions set to `held_values[f]` (radians,
    (F, H)); it is then relaxed as by :func:`relax_frame` with the generator seeded
    by `seeds[f]` (uint64), and its held torsions set again (removing rounding
    drift). Returns the energies (F,) kJ/mol of the frames as they end.

    Plain Python: lists the `trial_terms` once, then `numba.get_num_threads()`
    threads take one frame at a time (the frames' costs differ: a descent
    takes 70 to 200 steps) and run the compiled `_relax_frame`, which releases
    the GIL. Python threads rather than a ``prange`` loop: the loop would
    compile the whole relaxation a second time inside numba's parallel
    region (~20 s of a first run). Each frame's result depends only on its
    own seed, so not on the threads.
    """
    terms = trial_terms(params, quartets, moving, offsets, xyz.shape[1])
    form = relax_plan(params, xyz.shape[1])[0]
    flags = trial_flags(form, terms, quartets.shape[0])

    def relax(f):
        frame = xyz[f]
        torsion_moves(
            frame, held_quartets, held_moving, held_offsets, held_signs, held_values[f], False
        )
        state = np.array([seeds[f]], dtype=np.uint64)
        _relax_frame(
            form, *flags, params, frame, quartets, moving, offsets, terms, n_sweeps, kt_hot,
            kt_cold, step_hot, step_cold, greedy_step, greedy_min_step, state,
        )  # fmt: skip
        torsion_moves(
            frame, held_quartets, held_moving, held_offsets, held_signs, held_values[f], False
        )

    on_threads(relax, xyz.shape[0])
    # The frames' energies as `total_energy_for` sums them (components in order
    # from 0.0), from the kernel a scan's energies compile anyway.
    components = energy_components_frames(params, xyz)
    energies = np.zeros(xyz.shape[0], dtype=np.float64)
    for k in range(N_COMPONENTS):
        energies += components[:, k]
    return energies
