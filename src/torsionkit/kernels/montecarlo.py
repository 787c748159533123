"""The inner Metropolis loop of torsion-space Monte Carlo, compiled with numba.

Many steps run in one compiled call; Python sees only chunks. The random
numbers of a chunk are drawn by the caller from its own generator and passed
in as ``randoms`` (n_steps, 3) float64 in [0, 1): column 0 picks the move,
column 1 its angle, column 2 the Metropolis test. Because a chunk of n steps
consumes exactly 3 n doubles in step order, splitting a run into chunks of any
size consumes the generator identically, which is what makes a restart from a
checkpoint continue bit for bit.

A *move* is a list of components (torsion t, coefficient c): it turns the
dihedral of each torsion t by c θ, in turn, with one θ drawn uniformly in
[-step, step]. A single-torsion move has one component (t, 1); the backbone
shear has two, (phi_i, +1) and (psi_{i-1}, -1). Moves are flattened to

- ``comp_torsion`` int64, ``comp_coef`` float64 and ``comp_offsets`` (n_moves + 1,)
  int64: the components of move m are ``[comp_offsets[m], comp_offsets[m + 1])``;
- ``move_cdf`` (n_moves,) float64: cumulative selection probabilities, last = 1;
- ``move_steps`` (n_moves,) float64: the half-width of θ in radians.

Torsions are given as in :mod:`torsionkit.kernels.dihedral` (quartets, moving,
offsets, signs). The energy change of a component is ``delta_energy`` of the
rigid motion of its moving side, so components of one move add up exactly even
when their moving sides overlap. State is float64 (N, 3); kernels validate
nothing. The energy is that of :mod:`torsionkit.kernels.energy.total`, whose
``params`` layout is shared by the built-in and OpenMM-imported force fields,
so one compiled loop serves both.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from torsionkit.kernels.dihedral import copy_frame
from torsionkit.kernels.energy.bonded import delta_cmap_into
from torsionkit.kernels.energy.crossing import (
    NO_STEP_TERMS,
    delta_axis_torsions,
    delta_crossing_exceptions,
    delta_crossing_torsions,
    step_terms,
)
from torsionkit.kernels.energy.nonbonded import delta_pairs_all
from torsionkit.kernels.energy.paircache import (
    accept_pairs,
    cache_pays,
    delta_pairs_cached,
    pair_cache,
    refresh_rows,
)
from torsionkit.kernels.energy.total import (
    N_COMPONENTS,
    Buffered,
    LJCutoff,
    LJScalar,
    LJVector,
    delta_energy_for,
    form_of,
    total_energy_into,
    workspace_shape,
)
from torsionkit.kernels.rotation import axis_rt_into, gather_rt

__all__ = [
    "choose_move",
    "chunk_workspace",
    "draw_rows",
    "metropolis_accept",
    "plan",
    "run_chunk",
    "run_replicas",
    "sync",
    "try_move",
]


@njit(cache=True, inline="always")
def choose_move(move_cdf, u):
    """Index of the move picked by the uniform `u` in [0, 1): binary search of the CDF."""
    lo = 0
    hi = move_cdf.shape[0] - 1
    while lo < hi:
        mid = (lo + hi) // 2
        if u < move_cdf[mid]:
            hi = mid
        else:
            lo = mid + 1
    return lo


@njit(cache=True, parallel=True)
def draw_rows(generators, out):
    """Fill row i of `out` (R, n, 3) from ``generators[i]``, the rows in parallel threads.

    `generators` is a tuple of R ``numpy.random.Generator``. Each row gets the
    numbers of ``generators[i].random(out=out[i])``, in order, and each
    Generator advances as that call would: independent chains then draw, and
    first touch their rows' pages, on their own cores.
    """
    n = out.shape[1]
    for r in prange(out.shape[0]):
        g = generators[r]
        row = out[r]
        for s in range(n):
            for c in range(3):
                row[s, c] = g.random()


@njit(cache=True, inline="always")
def metropolis_accept(delta, beta, u):
    """Metropolis test: accept with probability min(1, exp(-beta delta))."""
    if delta <= 0.0:
        return True
    # exp underflows to 0 for huge barriers, and u >= 0 then rejects.
    return u < math.exp(-beta * delta)


@njit(cache=True, inline="always")
def _rotate_side(xyz, buffer, mask, rt, quartets, moving, offsets, signs, t, angle):
    """Moving side of torsion t of `xyz` turned by `angle` into `buffer`, masked.

    Returns (M, cos, sin): the number of moving atoms and the cosine and sine
    of the turn about ``quartets[t, 1] -> quartets[t, 2]`` (``signs[t] angle``).
    """
    j = quartets[t, 1]
    k = quartets[t, 2]
    cos_turn, sin_turn = axis_rt_into(
        xyz[j, 0], xyz[j, 1], xyz[j, 2],
        xyz[k, 0] - xyz[j, 0], xyz[k, 1] - xyz[j, 1], xyz[k, 2] - xyz[j, 2],
        signs[t] * angle, rt,
    )  # fmt: skip
    lo = offsets[t]
    n = offsets[t + 1] - lo
    atoms = moving[lo : lo + n]
    # Only the moving atoms are rotated, straight into the buffer delta_energy reads.
    gather_rt(xyz, atoms, rt, buffer)
    for a in range(n):
        mask[atoms[a]] = 1
    return n, cos_turn, sin_turn


# Inlined into the loop: each compiled call that passes the force field's
# `params` tuple on costs about 0.1 us, a few per cent of a small molecule's step.
@njit(cache=True, inline="always")
def try_move(
    form,
    params,
    trial,
    buffer,
    mask,
    rt,
    quartets,
    moving,
    offsets,
    signs,
    comp_torsion,
    comp_coef,
    comp_offsets,
    move,
    theta,
    work,
):
    """Apply move `move` by angle `theta` to `trial` (N, 3) in place; return E(after) - E(before).

    `form` is the pair form's marker (``energy.total.form_of``). `buffer`
    (>= M, 3) float64, `rt` (12,) float64 and `work`
    (``energy.delta_workspace(params, N)``) are work space, `mask` (N,) uint8
    must be all zero on entry and is all zero on return. Nothing is allocated
    (with no cutoff): the loop calls this once per step.
    """
    # Components are applied one after another to `trial`; each one's
    # energy change is that of a rigid motion of its own moving side from
    # the state the previous components left.
    delta = 0.0
    for c in range(comp_offsets[move], comp_offsets[move + 1]):
        t = comp_torsion[c]
        n, _, _ = _rotate_side(trial, buffer, mask, rt, quartets, moving, offsets, signs, t,
                               comp_coef[c] * theta)  # fmt: skip
        atoms = moving[offsets[t] : offsets[t] + n]
        delta += delta_energy_for(form, params, trial, atoms, mask, buffer[:n], work)
        for a in range(n):
            i = atoms[a]
            mask[i] = 0
            trial[i, 0] = buffer[a, 0]
            trial[i, 1] = buffer[a, 1]
            trial[i, 2] = buffer[a, 2]
    return delta


@njit(cache=True)
def sync(source, target, moving, offsets, comp_torsion, comp_offsets, move):
    """Copy the atoms that move `move` touches from `source` to `target` (accept or undo)."""
    for c in range(comp_offsets[move], comp_offsets[move + 1]):
        t = comp_torsion[c]
        for a in range(offsets[t], offsets[t + 1]):
            i = moving[a]
            target[i, 0] = source[i, 0]
            target[i, 1] = source[i, 1]
            target[i, 2] = source[i, 2]


def plan(params, n_atoms, comp_offsets):
    """The paths of the loop a run takes: the last arguments of `_run_chunk`, `_run_replicas`.

    ``(form, fast, cached, uncached, general, torsions, cmap, charged, buffered)``, in plain
    Python from the force field and the moves only. `form` is the pair form's
    marker (``energy.total.form_of``); each other member is True if the path
    is taken, else None. Numba prunes the branches under ``if x is not None``
    when x is None (None is a type of its own) before typing them, so a job
    compiles only the paths it can take, one specialisation per plan (a True
    flag is an ordinary bool: its branches stay, so every path is guarded by
    its own flag):

    - `fast`: the one-torsion step that reads the energy change from the
      turned side (no cutoff), with the pair energies of the current frame
      kept (`cached`: ``paircache.cache_pays``, either pair form) or summed
      afresh (`uncached`, LJ 12-6 only);
    - `general`: the generic step (`try_move`), for moves of several
      torsions or pair forms without the fast step;
    - `torsions`, `cmap`: the force field has periodic torsions, CMAP terms
      (``form.torsions``, ``form.cmap``, repeated for the fast step's pruning);
    - `charged`: some atom has a charge: else the uncached fast step compiles
      no Coulomb pair loop;
    - `buffered`: the pair form is MMFF's buffered 14-7 (``Buffered``): else
      the fast step compiles the LJ exceptions only.

    A pair form with a fast step of its own adds its marker to `fast` and its
    pair change under a flag of its own beside `cached`/`uncached`.
    """
    form = form_of(params, n_atoms)
    # Either pair form with no cutoff keeps the pair cache where it pays; uncached,
    # the fast step sums LJ pairs only.
    cached = not isinstance(form, LJCutoff) and bool(cache_pays(params.pair_form, n_atoms))
    fast = cached or isinstance(form, (LJScalar, LJVector))
    multi = comp_offsets.shape[0] > 1 and int(np.max(np.diff(comp_offsets))) > 1
    charged = bool(np.any(params.charge != 0.0))
    buffered = isinstance(form, Buffered)
    flags = (fast, cached, fast and not cached, not fast or multi, form.torsions, form.cmap,
             charged, buffered)  # fmt: skip
    return (form, *(True if flag else None for flag in flags))


# The crossing terms of the last call and what they were listed for: a run
# calls the loop chunk after chunk with the same arrays. One tuple, replaced
# whole, so threads running other samplers never see a key with another's terms.
_last_crossing: tuple = ((), NO_STEP_TERMS)


def _crossing(params, quartets, moving, offsets, fast):
    """`step_terms` for the fast step (`NO_STEP_TERMS` without it), listed once per run."""
    global _last_crossing
    if fast is None:
        return NO_STEP_TERMS
    key = (params, quartets, moving, offsets)
    last_key, terms = _last_crossing
    if len(last_key) == len(key) and all(a is b for a, b in zip(last_key, key, strict=True)):
        return terms
    terms = step_terms(params, quartets, moving, offsets)
    _last_crossing = (key, terms)
    return terms


def run_chunk(
    params,
    frame,
    beta,
    quartets,
    moving,
    offsets,
    signs,
    comp_torsion,
    comp_coef,
    comp_offsets,
    move_cdf,
    move_steps,
    randoms,
    stride,
    phase,
    out_xyz,
    out_energy,
    move_attempts,
    move_accepts,
):
    """Run ``randoms.shape[0]`` Metropolis steps on `frame` (N, 3) float64, in place.

    After step s (counted from 1 in this chunk), if ``(phase + s) % stride == 0``
    the frame and its total energy are stored in the next row of `out_xyz`
    (F, N, 3) and `out_energy` (F,). `phase` is the number of steps run
    before this chunk, so frames fall on the same global steps whatever the
    chunking. Counts of attempts and acceptances per move are added to
    `move_attempts` and `move_accepts` (n_moves,) int64. Returns the number
    of frames stored.

    Plain Python: picks the loop's specialisation (`plan`), allocates its
    work space (`chunk_workspace`) and calls the compiled `_run_chunk`.
    """
    paths = plan(params, frame.shape[0], comp_offsets)
    return _run_chunk(
        params, frame, beta, quartets, moving, offsets, signs, comp_torsion, comp_coef,
        comp_offsets, move_cdf, move_steps, randoms, stride, phase, out_xyz, out_energy,
        move_attempts, move_accepts, _crossing(params, quartets, moving, offsets, paths[1]),
        chunk_workspace(params, frame, offsets, paths[2]), *paths,
    )  # fmt: skip


def chunk_workspace(params, frame, offsets, cached):
    """The work space of one chain's chunk, allocated by numpy: a tuple for `_run_chunk`.

    ``(trial, rt, buffer, mask, work, terms, matrix, cols, ordinary, after,
    cmap_scratch)``: `trial` a copy of `frame` (N, 3), `mask` (N,) uint8
    zeros, the pair cache of `frame` (``paircache.pair_cache``) if `cached`
    is not None (else empty arrays), the rest uninitialised. Allocated here,
    in Python, because each allocation compiled into the loop is one more
    numpy overload compiled on a first run (about 1 s of the main job's).
    """
    n_atoms = frame.shape[0]
    max_moving = max(1, int(np.max(np.diff(offsets)))) if offsets.shape[0] > 1 else 1
    # With no cutoff, the pair energies of the current frame are kept
    # (kernels.paircache, either pair form): a step then computes only the
    # pairs' new energies. Without the cache the one-torsion fast path sums
    # LJ pairs only; the buffered form uncached, and cutoffs, go through try_move.
    if cached is not None:
        matrix, cols, ordinary = pair_cache(params, frame)
        after = np.empty((max_moving, cols.shape[1]), dtype=np.float64)
    else:
        matrix = cols = after = np.zeros((0, 0), dtype=np.float64)
        ordinary = np.zeros((0, 0), dtype=np.uint8)
    return (
        frame.copy(),
        np.empty(12, dtype=np.float64),
        np.empty((max_moving, 3), dtype=np.float64),
        np.zeros(n_atoms, dtype=np.uint8),
        np.empty(workspace_shape(params.cutoff, n_atoms), dtype=np.float64),
        np.empty(N_COMPONENTS, dtype=np.float64),
        matrix,
        cols,
        ordinary,
        after,
        np.empty((4, 4, 3), dtype=np.float64),
    )


# The one-torsion steps run in a kernel of their own, compiled without numba's
# reference counting (_nrt=False: it allocates nothing). Each array view a step
# takes (the moving atoms, the listed terms) otherwise costs an atomic incref and
# decref; with the pair cache's two kernels they took ~20% of an MMFF94 step.
# Called from compiled code only: no Python wrapper for its 52 arguments is compiled.
@njit(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)
def _fast_steps(
    s, n_steps, stride, phase, beta, frame, trial, buffer, mask, rt, work, cmap_scratch,
    quartets, moving, offsets, signs, comp_torsion, comp_coef, comp_offsets, move_cdf,
    move_steps, randoms, move_attempts, move_accepts, hs, se, q, e_pairs, e_qq, e_sig, e_eps,
    e_off, e_par, t_at, t_n, t_ph, t_k, c_at, c_map, c_co, c_sz, c_off, c_id, coulomb, p_form,
    e_buf, e_pow, crossing, matrix, cols, ordinary, after, cached, uncached, general, torsions,
    cmap, charged, buffered,
):  # fmt: skip
    """Run steps s, s + 1, ... while each turns one torsion; return the first step not run.

    It stops before a step of several torsions (left to `_run_chunk`'s general
    path), after a step that ends a stride (a frame to store), or at `n_steps`.
    """
    x_tor, x_tor_off, x_exc, x_exc_off, ax_atoms, ax_sign, ax_coef, ax_off = crossing
    while s < n_steps:
        move = choose_move(move_cdf, randoms[s, 0])
        theta = move_steps[move] * (2.0 * randoms[s, 1] - 1.0)
        c = comp_offsets[move]
        if general is not None and comp_offsets[move + 1] != c + 1:
            return s
        # One component (the common case): the energy change is read from
        # the turned side in `buffer`, which is written back only on
        # acceptance, so a rejection copies nothing.
        t = comp_torsion[c]
        n, cos_turn, sin_turn = _rotate_side(
            frame, buffer, mask, rt, quartets, moving, offsets, signs, t, comp_coef[c] * theta
        )
        lo = offsets[t]
        atoms = moving[lo : lo + n]
        new = buffer[:n]
        # The one place these terms are put together for one torsion's turn
        # (tested step by step: tests/test_paircache.py).
        slot = work[7]
        for a in range(n):
            slot[atoms[a]] = a
        # The bonded terms crossing torsion t, listed once per chunk.
        delta = delta_crossing_exceptions(
            p_form, buffered, e_buf, e_pow, e_pairs, e_qq, e_sig, e_eps,
            x_exc[x_exc_off[t] : x_exc_off[t + 1]], frame, mask, new, slot,
        )  # fmt: skip
        if torsions is not None and t_at.shape[0] > 0:
            delta += delta_axis_torsions(ax_atoms, ax_sign, ax_coef, ax_off[t], ax_off[t + 1],
                                         frame, cos_turn, sin_turn)  # fmt: skip
            delta += delta_crossing_torsions(
                t_at, t_n, t_ph, t_k, x_tor[x_tor_off[t] : x_tor_off[t + 1]],
                frame, mask, new, slot,
            )  # fmt: skip
        if cmap is not None and c_at.shape[0] > 0:
            delta += delta_cmap_into(c_at, c_map, c_co, c_sz, c_off, c_id,
                                     frame, atoms, mask, new, slot, cmap_scratch)  # fmt: skip
        if cached is not None:
            delta += delta_pairs_cached(p_form, coulomb, e_buf, e_pow, frame, atoms, new,
                                        matrix, cols, ordinary, after)  # fmt: skip
        elif uncached is not None:
            lj, el = delta_pairs_all(hs, se, q, e_off, e_par, frame, atoms, mask, new, work,
                                     charged)  # fmt: skip
            delta += lj + coulomb * el
        move_attempts[move] += 1
        if metropolis_accept(delta, beta, randoms[s, 2]):
            move_accepts[move] += 1
            if cached is not None:
                accept_pairs(atoms, new, matrix, cols, after)
            for a in range(n):
                i = atoms[a]
                for d in range(3):
                    frame[i, d] = buffer[a, d]
                    trial[i, d] = buffer[a, d]
        for a in range(n):
            mask[atoms[a]] = 0
        s += 1
        if (phase + s) % stride == 0:
            return s
    return s


@njit(cache=True)
def _run_chunk(
    params,
    frame,
    beta,
    quartets,
    moving,
    offsets,
    signs,
    comp_torsion,
    comp_coef,
    comp_offsets,
    move_cdf,
    move_steps,
    randoms,
    stride,
    phase,
    out_xyz,
    out_energy,
    move_attempts,
    move_accepts,
    crossing,
    workspace,
    form,
    fast,
    cached,
    uncached,
    general,
    torsions,
    cmap,
    charged,
    buffered,
):
    """`run_chunk` compiled for one `plan`; `crossing` is `_crossing`'s eight arrays.

    `workspace` is `chunk_workspace`'s tuple for `frame`: the steps allocate nothing.
    Numba prunes the branches of a None flag before typing: keep each path
    under a plain ``flag is not None`` test of its own argument.
    """
    trial, rt, buffer, mask, work, terms, matrix, cols, ordinary, after, cmap_scratch = workspace
    # The members of `params` are taken out once, before the loop: taken out
    # per step, or passed through an inlined wrapper, each costs a reference
    # count, together ~0.5 us of a 38-atom ligand's ~1.4 us step.
    p = params
    hs, se, q = p.half_sigma, p.sqrt_eps, p.charge
    e_pairs, e_qq, e_sig, e_eps, e_off, e_par = (
        p.exc_pairs, p.exc_qq, p.exc_sigma, p.exc_eps, p.exc_offsets, p.exc_partner,
    )  # fmt: skip
    t_at, t_n, t_ph, t_k = p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k
    c_at, c_map, c_co, c_sz, c_off, c_id = (
        p.cmap_atoms, p.cmap_map, p.cmap_coeff, p.cmap_size, p.cmap_offsets, p.cmap_ids,
    )  # fmt: skip
    coulomb = params.coulomb
    p_form, e_buf, e_pow = p.pair_form, p.elec_buffer, p.elec_power
    n_out = 0
    s = np.int64(0)  # not the literal 0: that would compile _fast_steps twice
    n_steps = randoms.shape[0]
    while s < n_steps:
        if fast is not None:
            end = _fast_steps(
                s, n_steps, stride, phase, beta, frame, trial, buffer, mask, rt, work,
                cmap_scratch, quartets, moving, offsets, signs, comp_torsion, comp_coef,
                comp_offsets, move_cdf, move_steps, randoms, move_attempts, move_accepts,
                hs, se, q, e_pairs, e_qq, e_sig, e_eps, e_off, e_par, t_at, t_n, t_ph, t_k,
                c_at, c_map, c_co, c_sz, c_off, c_id, coulomb, p_form, e_buf, e_pow, crossing,
                matrix, cols, ordinary, after, cached, uncached, general, torsions, cmap,
                charged, buffered,
            )  # fmt: skip
        else:
            end = s
        if end == s:
            # Step s moves several torsions at once (or there is no fast path).
            end = s + 1
            if general is not None:
                move = choose_move(move_cdf, randoms[s, 0])
                theta = move_steps[move] * (2.0 * randoms[s, 1] - 1.0)
                delta = try_move(form, params, trial, buffer, mask, rt, quartets, moving,
                                 offsets, signs, comp_torsion, comp_coef, comp_offsets, move,
                                 theta, work)  # fmt: skip
                move_attempts[move] += 1
                if metropolis_accept(delta, beta, randoms[s, 2]):
                    move_accepts[move] += 1
                    sync(trial, frame, moving, offsets, comp_torsion, comp_offsets, move)
                    if cached is not None:
                        for k in range(comp_offsets[move], comp_offsets[move + 1]):
                            t = comp_torsion[k]
                            atoms = moving[offsets[t] : offsets[t + 1]]
                            refresh_rows(p_form, coulomb, e_buf, e_pow, frame, atoms,
                                         matrix, cols, ordinary)  # fmt: skip
                else:
                    sync(frame, trial, moving, offsets, comp_torsion, comp_offsets, move)
        s = end
        if (phase + s) % stride == 0:
            # Element by element: a slice assignment would compile numba's
            # shape-mismatch message (string formatting), seconds on a first run.
            copy_frame(frame, out_xyz[n_out])
            out_energy[n_out] = total_energy_into(form, params, frame, terms)
            n_out += 1
    return n_out


def run_replicas(
    params,
    frames,
    betas,
    quartets,
    moving,
    offsets,
    signs,
    comp_torsion,
    comp_coef,
    comp_offsets,
    move_cdf,
    move_steps,
    randoms,
    stride,
    phase,
    out_xyz,
    out_energy,
    move_attempts,
    move_accepts,
    energies,
):
    """`run_chunk` for R replicas (or independent chains) at once, in parallel threads.

    frames (R, N, 3), betas (R,), move_steps (R, n_moves) (each replica's or
    chain's step sizes), randoms (R, n, 3), out_xyz (R, F, N, 3), out_energy
    (R, F), move_attempts/accepts (R, n_moves). The final total energy of
    each replica is written to `energies` (R,). Returns the number of frames
    stored per replica. Each replica runs run_chunk's body on its own rows
    only, so replica r gives the bits of ``run_chunk`` called on its rows alone.
    Plain Python: picks the `plan` and calls the compiled `_run_replicas`.
    """
    paths = plan(params, frames.shape[1], comp_offsets)
    return _run_replicas(
        params, frames, betas, quartets, moving, offsets, signs, comp_torsion, comp_coef,
        comp_offsets, move_cdf, move_steps, randoms, stride, phase, out_xyz, out_energy,
        move_attempts, move_accepts, energies,
        _crossing(params, quartets, moving, offsets, paths[1]),
        chunk_workspace(params, frames[0], offsets, None), *paths,
    )  # fmt: skip


# Not a twin of run_chunk but its one body spread over threads; one chain calls
# run_chunk itself, which saves a parallel launch (up to ms on a busy machine) per chunk.
@njit(cache=True, parallel=True)
def _run_replicas(
    params,
    frames,
    betas,
    quartets,
    moving,
    offsets,
    signs,
    comp_torsion,
    comp_coef,
    comp_offsets,
    move_cdf,
    move_steps,
    randoms,
    stride,
    phase,
    out_xyz,
    out_energy,
    move_attempts,
    move_accepts,
    energies,
    crossing,
    workspace,
    form,
    fast,
    cached,
    uncached,
    general,
    torsions,
    cmap,
    charged,
    buffered,
):
    """`run_replicas` compiled for one `plan` (see `_run_chunk`).

    `workspace` is `chunk_workspace`'s for replica 0 without the pair cache:
    each replica runs on copies of it, with the pair cache of its own frame.
    """
    n_rep = frames.shape[0]
    counts = np.zeros(n_rep, dtype=np.int64)
    for r in prange(n_rep):
        # The thread's own copies: neighbouring rows of move_attempts (and the
        # edges of frames) share cache lines, which every step would bounce.
        frame = frames[r].copy()
        attempts = np.zeros(move_attempts.shape[1], dtype=np.int64)
        accepts = np.zeros(move_accepts.shape[1], dtype=np.int64)
        _, rt, buffer, mask, work, terms, matrix, cols, ordinary, after, scratch = workspace
        if cached is not None:
            matrix, cols, ordinary = pair_cache(params, frame)
            after = np.empty((buffer.shape[0], cols.shape[1]), dtype=np.float64)
        own = (frame.copy(), rt.copy(), buffer.copy(), mask.copy(), work.copy(), terms.copy(),
               matrix, cols, ordinary, after, scratch.copy())  # fmt: skip
        counts[r] = _run_chunk(
            params,
            frame,
            betas[r],
            quartets,
            moving,
            offsets,
            signs,
            comp_torsion,
            comp_coef,
            comp_offsets,
            move_cdf,
            move_steps[r],
            randoms[r],
            stride,
            phase,
            out_xyz[r],
            out_energy[r],
            attempts,
            accepts,
            crossing,
            own,
            form,
            fast,
            cached,
            uncached,
            general,
            torsions,
            cmap,
            charged,
            buffered,
        )
        copy_frame(frame, frames[r])
        for m in range(attempts.shape[0]):
            move_attempts[r, m] += attempts[m]
            move_accepts[r, m] += accepts[m]
        energies[r] = total_energy_into(form, params, frame, own[5])
    return counts[0]
