"""Quasi-Newton descent in torsion space with some torsions held: to the bottom of a basin.

:func:`descend` is BFGS in torsion space with a backtracking line search;
:func:`descend_frames` runs descents of many frames on the threads, each
from a given inverse Hessian (that of the minimum a frame was turned away
from: 2.5-3x fewer steps than from the scaled identity when a few torsions
moved), and may abandon a descent still above a ceiling at a given step (the
basin hops of :mod:`torsionkit.scan.relaxed`).

The torsion gradients come from the analytic Cartesian gradient
(:mod:`torsionkit.kernels.gradient`, for LJ + Coulomb and MMFF94's buffered
forms with no cutoff or CMAP) projected on each bond, otherwise from central
differences of one-torsion energy changes (``relax.torsion_trial``, 2 trials
per torsion). With the analytic gradient a trial point of the line search
costs one pass over the pairs, which gives its energy and its gradient
together.

Where the time goes (140-atom peptide, 42 relaxed torsions, one core): a
descent from an annealed frame is ~100-200 BFGS steps (~10-17 ms); a step is
one energy-and-gradient pass, ~40 us steric, ~60 us amber14, and ~10 us of
turning and torque sums.

The compiled kernels take the force field's ``relax.relax_plan`` first.
Angles are radians, energies kJ/mol. Nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.dihedral import copy_frame, torsion_moves, turn_torsions
from torsionkit.kernels.energy.total import (
    N_COMPONENTS,
    total_energy_for,
    total_energy_into,
)
from torsionkit.kernels.gradient import cartesian_gradient_for, torsion_gradient
from torsionkit.kernels.relax import relax_plan, torsion_trial, trial_workspace
from torsionkit.kernels.threads import on_threads
from torsionkit.kernels.transfer import TRANSFER_DAMPING, transfer

__all__ = ["descend", "descend_frames", "descend_from"]

#: Central-difference step of the torsion gradient (radians): its truncation
#: (~h^2 |E'''| / 6) and rounding (~1e-16 |E| / h) errors are far below the tolerance.
_FD_STEP = 1e-4

#: The descent stops when no torsion's gradient exceeds this (kJ/mol/rad), ...
_GRADIENT_TOLERANCE = 1e-2

#: ... when a step lowers the energy by less than this (kJ/mol), ...
_DESCENT_GAIN = 1e-10

#: ... or when the line search has halved the step this many times.
_MAX_HALVINGS = 30

#: The largest turn of one torsion in one descent step (radians, ~17 degrees).
_MAX_TURN = 0.3

#: A descent given a `clash` energy resets its inverse Hessian each time its
#: energy, while above `clash`, falls below _CLASH_DROP times the energy at the
#: last reset: the curvature met relieving a clash misleads the steps after it.
_CLASH_DROP = 0.1


@njit(cache=True)
def _fd_gradient(form, params, frame, quartets, moving, offsets, mask, scratch, work, grad):
    """dE/dtheta of every torsion (kJ/mol/rad) into grad by central differences."""
    for t in range(quartets.shape[0]):
        up = torsion_trial(form, params, frame, quartets, moving, offsets, mask, scratch, work, t,
                    _FD_STEP)  # fmt: skip
        down = torsion_trial(form, params, frame, quartets, moving, offsets, mask, scratch, work, t,
                      -_FD_STEP)  # fmt: skip
        grad[t] = (up - down) / (2.0 * _FD_STEP)


@njit(cache=True)
def _reset(hess, scale):
    """hess = scale * identity."""
    hess[:] = 0.0
    for t in range(hess.shape[0]):
        hess[t, t] = scale


def descend(params, frame, quartets, moving, offsets, max_steps):
    """Quasi-Newton descent of one frame (N, 3) float64 in place; returns its energy.

    :func:`descend_from` from a scaled identity, to the gradient tolerance
    (0.01 kJ/mol/rad), never abandoned.
    """
    n_torsions = quartets.shape[0]
    hess = np.empty((n_torsions, n_torsions), dtype=np.float64)
    return descend_from(
        params, frame, quartets, moving, offsets, max_steps, hess, False, _GRADIENT_TOLERANCE,
        0, np.inf,
    )  # fmt: skip


def descend_from(params, frame, quartets, moving, offsets, max_steps, hess, warm, tolerance,
                 check, ceiling, clash=np.inf, counter=None):  # fmt: skip
    """Quasi-Newton descent of one frame (N, 3) float64 in place; returns its energy.

    Plain Python: the compiled descent (`_descend_from`, whose notes give the
    contract of every argument) for the `relax_plan` of `params`.
    """
    return _descend_from(
        *relax_plan(params, frame.shape[0]), params, frame, quartets, moving, offsets,
        max_steps, hess, warm, tolerance, check, ceiling, clash, counter,
    )  # fmt: skip


@njit(cache=True)
def _descend_from(
    form,
    analytic,
    differences,
    params,
    frame,
    quartets,
    moving,
    offsets,
    max_steps,
    hess,
    warm,
    tolerance,
    check,
    ceiling,
    clash=np.inf,
    counter=None,
):
    """Quasi-Newton descent of one frame (N, 3) float64 in place; returns its energy.

    BFGS on the turns of the torsions (the dihedral angles up to sign: turning
    one torsion changes no other, for torsions on distinct bonds of a tree),
    the inverse Hessian kept dense (T, T). Gradients are analytic
    (:mod:`torsionkit.kernels.gradient`: a trial point's energy and gradient
    from one pass over the pairs) where `analytic_gradient_supported`, else
    central differences of one-torsion energy changes (2 T trials); the line
    search backtracks (Armijo, halving) along the quasi-Newton direction,
    capped so that no torsion turns more than ~17 degrees per step, and scores
    each trial point by its total energy. A step that does not curve upwards (s.y <= 0) skips
    the update; a direction that is not downhill, or a line search that
    fails, restarts from steepest descent once. At most `max_steps` steps; the
    energy never rises. `form`, `analytic` and `differences` are the
    `relax_plan` of `params`.

    `hess` (T, T) is the inverse Hessian: the start if `warm` (e.g. that of the
    minimum the frame was turned away from), else reset to a scaled identity;
    it ends as the last one. The descent stops when no torsion's gradient
    exceeds `tolerance` (kJ/mol/rad), and is abandoned at step `check` if the
    energy is still above `ceiling` (kJ/mol; `np.inf`: never).

    `clash` (kJ/mol, > 0; `np.inf`: never): while the energy at the last reset
    is above it, the inverse Hessian is reset (to the scaled identity) each
    time the energy falls below `_CLASH_DROP` times that energy. From the
    relaxed scans' wavefront starts (a neighbour's minimum turned 30 degrees,
    atoms overlapping at 1e8-1e13 kJ/mol) the curvature of the overlap
    misled the later steps: with the resets the peptide's 142 wavefront
    descents of one scan took 32% fewer evaluations and ended lower at 55,
    higher at 3 of them. `counter` (int64 (1,), optional) gets the number
    of energy (and gradient) evaluations added.
    """
    n_torsions = quartets.shape[0]
    components = np.empty(N_COMPONENTS, dtype=np.float64)
    if n_torsions == 0 or max_steps <= 0:
        return total_energy_into(form, params, frame, components)
    scratch, mask, work = trial_workspace(params, frame, offsets)
    trial = np.empty_like(frame)
    grad = np.empty(n_torsions, dtype=np.float64)
    new_grad = np.empty(n_torsions, dtype=np.float64)
    direction = np.empty(n_torsions, dtype=np.float64)
    step = np.empty(n_torsions, dtype=np.float64)
    change = np.empty(n_torsions, dtype=np.float64)
    hv = np.empty(n_torsions, dtype=np.float64)
    # With the analytic gradient a trial point's energy and Cartesian gradient
    # come from one pass (`trial_cartesian`); an accepted point keeps both.
    # One of the two flags is None, and its branches are not compiled.
    cartesian = np.empty_like(frame)
    trial_cartesian = np.empty_like(frame)
    energy = 0.0
    if analytic is not None:
        energy = cartesian_gradient_for(form, params, frame, cartesian)
        torsion_gradient(frame, quartets, moving, offsets, cartesian, grad)
    if differences is not None:
        energy = total_energy_into(form, params, frame, components)
        _fd_gradient(form, params, frame, quartets, moving, offsets, mask, scratch, work, grad)
    if counter is not None:
        counter[0] += 1
    fresh = not warm  # hess is a scaled identity
    if fresh:
        _reset(hess, 1.0)
    reset_energy = energy
    for n_steps in range(max_steps):
        if n_steps == check and energy > ceiling:
            break
        largest = 0.0
        for t in range(n_torsions):
            largest = max(largest, abs(grad[t]))
        if largest < tolerance:
            break
        slope = 0.0
        for t in range(n_torsions):
            v = 0.0
            for u in range(n_torsions):
                v += hess[t, u] * grad[u]
            direction[t] = -v
            slope -= v * grad[t]
        if not slope < 0.0 and not fresh:
            _reset(hess, 1.0)
            fresh = True
            for t in range(n_torsions):
                direction[t] = -grad[t]
            slope = -np.dot(grad, grad)
        turn = 0.0
        for t in range(n_torsions):
            turn = max(turn, abs(direction[t]))
        alpha = min(1.0, _MAX_TURN / turn) if turn > 0.0 else 1.0
        found = False
        for _h in range(_MAX_HALVINGS):
            for t in range(n_torsions):
                step[t] = alpha * direction[t]
            turn_torsions(frame, quartets, moving, offsets, step, trial)
            trial_energy = 0.0
            if analytic is not None:
                trial_energy = cartesian_gradient_for(form, params, trial, trial_cartesian)
            if differences is not None:
                trial_energy = total_energy_into(form, params, trial, components)
            if counter is not None:
                counter[0] += 1
            if trial_energy <= energy + 1e-4 * alpha * slope:
                found = True
                break
            alpha *= 0.5
        if not found or not trial_energy < energy:
            if fresh:
                break
            _reset(hess, 1.0)
            fresh = True
            continue
        gain = energy - trial_energy
        copy_frame(trial, frame)
        energy = trial_energy
        if analytic is not None:
            cartesian, trial_cartesian = trial_cartesian, cartesian
            torsion_gradient(frame, quartets, moving, offsets, cartesian, new_grad)
        if differences is not None:
            _fd_gradient(form, params, frame, quartets, moving, offsets, mask, scratch, work,
                         new_grad)  # fmt: skip
        sy = 0.0
        yy = 0.0
        for t in range(n_torsions):
            change[t] = new_grad[t] - grad[t]
            sy += step[t] * change[t]
            yy += change[t] * change[t]
            grad[t] = new_grad[t]
        if gain < _DESCENT_GAIN:
            break
        if reset_energy > clash and energy < _CLASH_DROP * reset_energy and not fresh:
            # Out of a clash's decade: start the curvature afresh (35% fewer steps from
            # the wavefront's starts on the peptide, and lower minima).
            _reset(hess, 1.0)
            fresh = True
            reset_energy = energy
            continue
        if sy > 1e-12 * math.sqrt(yy * np.dot(step, step)):
            if fresh:
                # Nocedal & Wright's first scaling: the identity sized to the curvature met.
                _reset(hess, sy / yy)
                fresh = False
            # H <- (I - rho s y^T) H (I - rho y s^T) + rho s s^T
            rho = 1.0 / sy
            for t in range(n_torsions):
                v = 0.0
                for u in range(n_torsions):
                    v += hess[t, u] * change[u]
                hv[t] = v
            yhy = np.dot(change, hv)
            for t in range(n_torsions):
                for u in range(n_torsions):
                    hess[t, u] += (
                        -rho * (step[t] * hv[u] + hv[t] * step[u])
                        + (rho * rho * yhy + rho) * step[t] * step[u]
                    )
    return energy


def descend_frames(params, xyz, quartets, moving, offsets, held_quartets, held_moving,
                   held_offsets, held_signs, held_values, max_steps, hess, warm,
                   ceilings=None, check=0, tolerance=_GRADIENT_TOLERANCE,
                   clash=np.inf, evaluations=None, transfer_step=0.0):  # fmt: skip
    """Descend every frame of xyz (F, N, 3) float64 in place with the held torsions set.

    As :func:`relax_frames` with no annealing, each frame's descent
    (:func:`descend_from`, at most `max_steps` steps) starting from its inverse
    Hessian `hess[f]` (F, T, T) where `warm[f]` (bool (F,); else a scaled
    identity); `hess` ends as the descents' last inverse Hessians. A frame whose
    energy is still above `ceilings[f]` (kJ/mol, (F,); None: never) at step
    `check` is abandoned there; `clash` (kJ/mol) as in :func:`descend_from`.
    `evaluations` (int64 (F,), optional) gets each frame's number of energy
    (and gradient) evaluations added. With `transfer_step` > 0 (radians) the
    held torsions are first carried to their values by ``transfer.transfer``
    (steps of at most that, the relaxed torsions compensating), else set.
    Returns the energies (F,) kJ/mol of the frames as they end, held torsions
    set again. Each frame's result depends on its inputs only, not on the
    threads.
    """
    energies = np.empty(xyz.shape[0], dtype=np.float64)
    counts = np.zeros(xyz.shape[0], dtype=np.int64) if evaluations is None else evaluations
    plan = relax_plan(params, xyz.shape[1])

    def descend(f):
        energies[f] = _descend_frame(
            *plan, params, xyz[f], quartets, moving, offsets, held_quartets, held_moving,
            held_offsets, held_signs, held_values[f], max_steps, hess[f], bool(warm[f]),
            tolerance, check, np.inf if ceilings is None else float(ceilings[f]), float(clash),
            counts[f : f + 1], float(transfer_step),
        )  # fmt: skip

    on_threads(descend, xyz.shape[0])
    return energies


@njit(cache=True, nogil=True)
def _descend_frame(form, analytic, differences, params, frame, quartets, moving, offsets,
                   held_quartets, held_moving, held_offsets, held_signs, held_values, max_steps,
                   hess, warm, tolerance, check, ceiling, clash, counter,
                   transfer_step):  # fmt: skip
    """One frame of `descend_frames` (its `relax_plan` first): held torsions set, descended,
    set again; its energy."""
    if transfer_step > 0.0:
        transfer(frame, quartets, moving, offsets, held_quartets, held_moving, held_offsets,
                 held_signs, held_values, transfer_step, TRANSFER_DAMPING)  # fmt: skip
    torsion_moves(frame, held_quartets, held_moving, held_offsets, held_signs, held_values, False)
    _descend_from(form, analytic, differences, params, frame, quartets, moving, offsets,
                  max_steps, hess, warm, tolerance, check, ceiling, clash, counter)  # fmt: skip
    torsion_moves(frame, held_quartets, held_moving, held_offsets, held_signs, held_values, False)
    return total_energy_for(form, params, frame)
