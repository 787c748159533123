"""Rigid scans scored by term groups: each energy term on the sub-grid it depends on.

Setting the scanned torsions turns rigid bodies of atoms about the scanned
bonds. Give atom a the bit mask m(a) of the scanned torsions that move it;
the distance of atoms a and b then depends only on the torsions in
``m(a) ^ m(b)``, and a torsion or CMAP term only on the torsions that move
some but not all of its atoms. A group of terms with dependency set S is so
scored on the grid over the axes in S alone: in a 24 x 24 phi/psi scan the
pairs inside one body are scored once, the pairs across one bond on 24
points, and only the pairs across both bonds on all 576.

The caller sorts the terms into groups (``torsionkit._scanterms``):

- group g depends on the torsions ``group_tors[group_tor_off[g]:group_tor_off[g + 1]]``;
- its sub-grid points are the flat indices ``group_rep_off[g]`` up to
  ``group_rep_off[g + 1]``; sub-grid point s is scored on the conformation of
  the full grid point ``group_reps[s]`` with only the torsions of g set, and
  ``sub_group[s]`` is g;
- full grid point f adds ``sub_energy[proj[g, f]]`` for every group g except
  `full_group`, the one group (if any, else -1) that depends on every torsion:
  it is scored on the full conformation itself, which is built anyway;
- the terms of group g are the slices ``[off[g]:off[g + 1]]`` of the term
  lists in `rigid_grid`'s ``terms`` tuple.

The terms and their formulas are those of :mod:`torsionkit.kernels.energy`
(exceptions by ``exception_energy``'s formula with the per-pair constants
folded in, torsion terms by the trigonometry-free recurrence of
:func:`~torsionkit.kernels.bonded.periodic`); only the order of the sum and
fused multiply-adds differ, so the energies agree with ``energy_components``
of the float64 conformations to rounding. Coordinates nm, angles radians,
energies kJ/mol; nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from torsionkit.kernels.bonded import cmap_energy, cos_sin_dihedral, periodic
from torsionkit.kernels.dihedral import dihedral_one, torsion_moves
from torsionkit.kernels.nonbonded import R2_FLOOR, lj_coulomb
from torsionkit.kernels.rotation import apply_rt_indexed, axis_rt_into

__all__ = ["rigid_grid", "rigid_grid_serial"]


# Element-wise, so no reassoc is needed to vectorise: a reassociated reduction
# in a shared compiled function may be ordered differently in the copies
# linked into different kernels (fresh or from numba's cache), so the sum is
# taken apart, in a fixed order.
_FAST = {"nsz", "arcp", "contract"}


@njit(cache=True, fastmath=_FAST)
def _pair_energies(r2, par, lo):
    """r2 (P,) squared distances -> LJ + plain Coulomb of each, constants par[:, lo:lo + P]."""
    for p in range(r2.shape[0]):
        inv_r2 = 1.0 / max(r2[p], R2_FLOOR)
        s6 = par[0, lo + p] * inv_r2
        s6 = s6 * s6 * s6
        r2[p] = par[1, lo + p] * (s6 * s6 - s6) + par[2, lo + p] * math.sqrt(inv_r2)


@njit(cache=True, inline="always")
def _sum(values, n):
    """values[:n] summed in a fixed order, four running sums for speed."""
    s0 = s1 = s2 = s3 = 0.0
    p = 0
    while p + 4 <= n:
        s0 += values[p]
        s1 += values[p + 1]
        s2 += values[p + 2]
        s3 += values[p + 3]
        p += 4
    total = (s0 + s1) + (s2 + s3)
    while p < n:
        total += values[p]
        p += 1
    return total


@njit(cache=True, inline="always")
def _plain_pairs(frame, pairs, par, lo, hi, scratch):
    """Sum over pairs[lo:hi] of LJ + plain Coulomb, per-pair constants par[:, p].

    par rows: sigma^2, 4 eps, coulomb qq. The squared distances are gathered
    into scratch (at least hi - lo long) first, so the divisions and square
    roots run in a contiguous loop that LLVM vectorises.
    """
    n = hi - lo
    for p in range(lo, hi):
        a = pairs[p, 0]
        b = pairs[p, 1]
        dx = frame[a, 0] - frame[b, 0]
        dy = frame[a, 1] - frame[b, 1]
        dz = frame[a, 2] - frame[b, 2]
        scratch[p - lo] = dx * dx + dy * dy + dz * dz
    _pair_energies(scratch[:n], par, lo)
    return _sum(scratch, n)


# Not inlined: each array passed into an inlined function costs reference
# counts on every call, more than the few terms most groups have here.
@njit(cache=True)
def _other_terms(frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                 tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, cut, cut_off, tors,
                 tor_off, cmaps, cmap_off):  # fmt: skip
    """Energy (kJ/mol) of group g's terms other than its plain pairs, in one frame (N, 3).

    The force field's arrays and scalars are those of ``params``; the term
    lists are `rigid_grid`'s: `cut`, ordinary pairs under a cutoff (scored by
    ``lj_coulomb``), torsion terms `tors`, CMAP terms `cmaps`.
    """
    total = 0.0
    for p in range(cut_off[g], cut_off[g + 1]):
        a = cut[p, 0]
        b = cut[p, 1]
        dx = frame[a, 0] - frame[b, 0]
        dy = frame[a, 1] - frame[b, 1]
        dz = frame[a, 2] - frame[b, 2]
        lj, el = lj_coulomb(
            hs[a], hs[b], se[a], se[b], q[a], q[b],
            dx * dx + dy * dy + dz * dz, coulomb, cutoff, switch, krf, crf,
        )  # fmt: skip
        total += lj + el
    for y in range(tor_off[g], tor_off[g + 1]):
        t = tors[y]
        i, j, k, l = tor_atoms[t, 0], tor_atoms[t, 1], tor_atoms[t, 2], tor_atoms[t, 3]  # noqa: E741
        c, s = cos_sin_dihedral(
            frame[i, 0], frame[i, 1], frame[i, 2], frame[j, 0], frame[j, 1], frame[j, 2],
            frame[k, 0], frame[k, 1], frame[k, 2], frame[l, 0], frame[l, 1], frame[l, 2],
        )  # fmt: skip
        total += tor_k[t] * (1.0 + periodic(c, s, tor_n[t], tor_phase[t]))
    if cmap_off[g + 1] > cmap_off[g]:
        p_phi = np.empty((4, 3), dtype=np.float64)
        p_psi = np.empty((4, 3), dtype=np.float64)
        for z in range(cmap_off[g], cmap_off[g + 1]):
            c = cmaps[z]
            for r in range(4):
                for d in range(3):
                    p_phi[r, d] = frame[cmap_atoms[c, r], d]
                    p_psi[r, d] = frame[cmap_atoms[c, 4 + r], d]
            m = cmap_map[c]
            total += cmap_energy(coeff, m, cmap_size[m], p_phi, p_psi)
    return total


@njit(cache=True, inline="always")
def _set(frame, quartets, moving, offsets, signs, row, ids):
    """Set the torsions ids of one frame to their targets in row (T,) radians, in order."""
    for t in ids:
        torsion_moves(
            frame, quartets[t : t + 1], moving, offsets[t : t + 2], signs[t : t + 1],
            row[t : t + 1], False,
        )  # fmt: skip


# Grid points in C order share everything but the last torsion in runs of the
# last axis' length; a unit is a run of up to this many of them, set from one
# prefix frame (the other torsions set once), so each point costs one rotation.
_RUN = 8


# The body of both kernels: prange runs in parallel only when inlined into a
# function compiled with parallel=True. Every point is scored on its own, in
# the same order, so both kernels give the same bits.
@njit(cache=True, inline="always")
def _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    group_tors, group_tor_off, group_reps, sub_group, proj, full_group, n_last = groups
    plain, plain_par, plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off = terms
    hs, se, q, coulomb, cutoff = params[0], params[1], params[2], params[22], params[23]
    switch, krf, crf = params[24], params[25], params[26]
    tor_atoms, tor_n, tor_phase, tor_k = params[10], params[11], params[12], params[13]
    cmap_atoms, cmap_map, coeff, cmap_size = params[16], params[17], params[18], params[19]
    n_sub = group_reps.shape[0]
    n_points = values.shape[0]
    last = quartets.shape[0] - 1
    runs_per_prefix = (n_last + _RUN - 1) // _RUN
    n_runs = n_points // n_last * runs_per_prefix
    sub_energy = np.empty(n_sub, dtype=np.float64)
    energies = np.zeros(n_points, dtype=np.float64)
    longest = 0
    n_groups = plain_off.shape[0] - 1
    others = np.zeros(n_groups, dtype=np.bool_)
    for g in range(n_groups):
        longest = max(longest, plain_off[g + 1] - plain_off[g])
        others[g] = cut_off[g + 1] > cut_off[g] or tor_off[g + 1] > tor_off[g]
        others[g] = others[g] or cmap_off[g + 1] > cmap_off[g]
    for unit in prange(n_sub + n_runs):
        scratch = np.empty(longest, dtype=np.float64)
        if unit < n_sub:
            s = unit
            g = sub_group[s]
            frame = base.copy()
            ids = group_tors[group_tor_off[g] : group_tor_off[g + 1]]
            _set(frame, quartets, moving, offsets, signs, values[group_reps[s]], ids)
            energy = _plain_pairs(frame, plain, plain_par, plain_off[g], plain_off[g + 1], scratch)
            if others[g]:
                energy += _other_terms(
                    frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                    tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, cut, cut_off,
                    tors, tor_off, cmaps, cmap_off,
                )  # fmt: skip
            sub_energy[s] = energy
            continue
        run = unit - n_sub
        first = run // runs_per_prefix * n_last + run % runs_per_prefix * _RUN
        stop = min(first + _RUN, (run // runs_per_prefix + 1) * n_last)
        prefix = base.copy()
        torsion_moves(
            prefix, quartets[:last], moving, offsets[: last + 1], signs[:last],
            values[first, :last], False,
        )  # fmt: skip
        frame = prefix.copy()
        rt = np.empty(12, dtype=np.float64)
        j, k = quartets[last, 1], quartets[last, 2]
        current = dihedral_one(prefix, quartets[last, 0], j, k, quartets[last, 3])
        d0 = prefix[k, 0] - prefix[j, 0]
        d1 = prefix[k, 1] - prefix[j, 1]
        d2 = prefix[k, 2] - prefix[j, 2]
        # As torsion_moves: an undefined torsion or a zero-length bond is left alone.
        turns = not math.isnan(current) and not (d0 == 0.0 and d1 == 0.0 and d2 == 0.0)
        atoms = moving[offsets[last] : offsets[last + 1]]
        for f in range(first, stop):
            if turns:
                axis_rt_into(
                    prefix[j, 0], prefix[j, 1], prefix[j, 2], d0, d1, d2,
                    signs[last] * (values[f, last] - current), rt,
                )  # fmt: skip
                apply_rt_indexed(prefix, atoms, rt[:9].reshape((3, 3)), rt[9:], frame)
            for a in range(frame.shape[0]):
                for d in range(3):
                    out[f, a, d] = np.float32(frame[a, d])
            if full_group < 0:
                continue
            g = full_group
            energy = _plain_pairs(frame, plain, plain_par, plain_off[g], plain_off[g + 1], scratch)
            if others[g]:
                energy += _other_terms(
                    frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                    tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, cut, cut_off,
                    tors, tor_off, cmaps, cmap_off,
                )  # fmt: skip
            energies[f] = energy
    for f in range(n_points):
        for g in range(proj.shape[0]):
            if g != full_group:
                energies[f] += sub_energy[proj[g, f]]
    return energies


@njit(cache=True, parallel=True)
def rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    """Rigid scan of every grid point, scored by term groups (layout in the module notes).

    base (N, 3) float64 is the input conformation; `values` (G, T) the target
    dihedrals (radians) of the scanned torsions at each grid point; `groups`
    the tuple (group_tors, group_tor_off, group_reps, sub_group, proj,
    full_group, n_last: the points on the last axis) and `terms` (plain,
    plain_par, plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off) of
    the module notes and `group_energy`. Grid
    point f, set, goes to out[f] (G, N, 3) float32. Returns the energies (G,)
    kJ/mol of the float64 conformations.
    """
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)


@njit(cache=True)
def rigid_grid_serial(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    """`rigid_grid` on the calling thread: the same bits, no parallel launch."""
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)
