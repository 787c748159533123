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
  lists in `group_energy`'s ``terms`` tuple.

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
from torsionkit.kernels.dihedral import torsion_moves
from torsionkit.kernels.nonbonded import R2_FLOOR, lj_coulomb

__all__ = ["group_energy", "rigid_grid", "rigid_grid_serial"]


_FAST = {"nsz", "arcp", "contract", "reassoc"}  # as kernels.nonbonded: keeps inf and nan


# Not inlined: inlined code takes its caller's flags, and this loop needs
# reassoc to be vectorised. Arrays only are passed, so the call is cheap.
@njit(cache=True, fastmath=_FAST)
def _plain_sum(r2, par, lo):
    """Sum of LJ + plain Coulomb over squared distances r2 (P,), constants par[:, lo:lo + P]."""
    total = 0.0
    for p in range(r2.shape[0]):
        inv_r2 = 1.0 / max(r2[p], R2_FLOOR)
        s6 = par[0, lo + p] * inv_r2
        s6 = s6 * s6 * s6
        total += par[1, lo + p] * (s6 * s6 - s6) + par[2, lo + p] * math.sqrt(inv_r2)
    return total


@njit(cache=True, inline="always")
def _plain_pairs(frame, pairs, par, lo, hi):
    """Sum over pairs[lo:hi] of LJ + plain Coulomb, per-pair constants par[:, p].

    par rows: sigma^2, 4 eps, coulomb qq. The squared distances are gathered
    first, so the divisions and square roots run in a contiguous loop that
    LLVM vectorises.
    """
    r2 = np.empty(hi - lo, dtype=np.float64)
    for p in range(lo, hi):
        a = pairs[p, 0]
        b = pairs[p, 1]
        dx = frame[a, 0] - frame[b, 0]
        dy = frame[a, 1] - frame[b, 1]
        dz = frame[a, 2] - frame[b, 2]
        r2[p - lo] = dx * dx + dy * dy + dz * dz
    return _plain_sum(r2, par, lo)


@njit(cache=True, inline="always")
def group_energy(frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                 tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, plain, plain_par,
                 plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off):  # fmt: skip
    """Energy (kJ/mol) of the terms of group g in one conformation (N, 3) float64.

    The force field's arrays and scalars are those of ``params`` (taken out
    once by the caller: unpacking a tuple costs a reference count per member);
    the term lists (`rigid_grid`'s ``terms``) are: `plain` pairs, scored with
    plain Coulomb and no cutoff (the exceptions, and with no cutoff the
    ordinary pairs too), with their constants `plain_par` (3, P): sigma^2,
    4 eps, coulomb qq; `cut`, ordinary pairs under a cutoff (scored by
    ``lj_coulomb``); torsion terms `tors`; CMAP terms `cmaps`.
    """
    total = _plain_pairs(frame, plain, plain_par, plain_off[g], plain_off[g + 1])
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


# The body of both kernels: prange runs in parallel only when inlined into a
# function compiled with parallel=True. Every point is scored on its own, in
# the same order, so both kernels give the same bits.
@njit(cache=True, inline="always")
def _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    group_tors, group_tor_off, group_reps, sub_group, proj, full_group = groups
    plain, plain_par, plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off = terms
    hs, se, q, coulomb, cutoff = params[0], params[1], params[2], params[22], params[23]
    switch, krf, crf = params[24], params[25], params[26]
    tor_atoms, tor_n, tor_phase, tor_k = params[10], params[11], params[12], params[13]
    cmap_atoms, cmap_map, coeff, cmap_size = params[16], params[17], params[18], params[19]
    n_sub = group_reps.shape[0]
    n_points = values.shape[0]
    sub_energy = np.empty(n_sub, dtype=np.float64)
    energies = np.empty(n_points, dtype=np.float64)
    for s in prange(n_sub + n_points):
        frame = base.copy()
        if s < n_sub:
            g = sub_group[s]
            ids = group_tors[group_tor_off[g] : group_tor_off[g + 1]]
            _set(frame, quartets, moving, offsets, signs, values[group_reps[s]], ids)
        else:
            g = full_group
            f = s - n_sub
            torsion_moves(frame, quartets, moving, offsets, signs, values[f], False)
            for a in range(frame.shape[0]):
                for d in range(3):
                    out[f, a, d] = np.float32(frame[a, d])
            if g < 0:
                energies[f] = 0.0
                continue
        energy = group_energy(
            frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
            tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, plain, plain_par,
            plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off,
        )  # fmt: skip
        if s < n_sub:
            sub_energy[s] = energy
        else:
            energies[s - n_sub] = energy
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
    full_group) and `terms` (plain, plain_par, plain_off, cut, cut_off, tors,
    tor_off, cmaps, cmap_off) of the module notes and `group_energy`. Grid
    point f, set, goes to out[f] (G, N, 3) float32. Returns the energies (G,)
    kJ/mol of the float64 conformations.
    """
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)


@njit(cache=True)
def rigid_grid_serial(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    """`rigid_grid` on the calling thread: the same bits, no parallel launch."""
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)
