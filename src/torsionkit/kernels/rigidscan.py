"""Rigid scans: scored by term groups (each energy term on the sub-grid it depends on), or in full.

Setting the scanned torsions turns rigid bodies of atoms about the scanned
bonds. Give atom a the bit mask m(a) of the scanned torsions that move it;
the distance of atoms a and b then depends only on the torsions in
``m(a) ^ m(b)`` (an atom on a torsion's axis counts as either side), and a
torsion or CMAP term only on the torsions that move some but not all of its
atoms. A group of terms with dependency set S is so scored on the grid over
the axes in S alone: in a 24 x 24 phi/psi scan the pairs inside one body are
scored once, the pairs across one bond on 24 points, and only the pairs
across both bonds on all 576.

Each group's sub-grid is walked in runs along its last torsion: the other
torsions of the group are set once per run (the run's prefix frame), and as
the last one turns by an angle a, every pair's squared distance is c0 + c1
cos a + c2 sin a with coefficients from the prefix (`_circle_coefficients`),
so a pair costs two multiply-adds per point before its energy.

The caller sorts the terms into groups (``torsionkit.scan.terms``); in the
``groups`` tuple of `rigid_grid`:

- group g depends on the torsions ``group_tors[group_tor_off[g]:group_tor_off[g + 1]]``
  (ascending);
- its sub-grid points have consecutive flat indices, in C order over its
  torsions; sub-grid point s is scored on the conformation of the full grid
  point ``reps[s]`` with only g's torsions set;
- a unit of work is the run ``unit_first[u]`` to ``unit_stop[u]`` of group
  ``unit_group[u]``: sub-grid points that differ in g's last torsion only;
- `full_group` depends on every torsion (it may hold no terms); its sub-grid
  is the grid, so it also writes the output frames;
- full grid point f sums ``sub_energy[proj[g, f]]`` over the groups g in order;
- ``moved`` (N,) int64 holds each atom's bit mask m(a);
- the terms of group g are the slices ``[off[g]:off[g + 1]]`` of the term
  lists in the ``terms`` tuple (see `_other_terms`).

The terms and their formulas are those of :mod:`torsionkit.kernels.energy.total`
(the pairs of both pair forms, LJ 12-6 + Coulomb and MMFF's buffered 14-7 +
buffered Coulomb, by `_folded_pair` with each pair's constants folded in:
``params.pair_form`` picks the formula, one loop per form; torsion terms by
the trigonometry-free recurrence of
:func:`~torsionkit.kernels.energy.bonded.periodic`); only the order of the sums,
fused multiply-adds and the distances' algebra differ, so the energies agree
with ``energy_components`` of the float64 conformations to ~1e-13 relative.
Molecules too large for the list of all pairs are scanned by `rigid_frames`,
which sets every grid point in full and scores it with ``energy_components``.
Coordinates nm, angles radians, energies kJ/mol; nothing is validated here.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit, prange

from torsionkit.kernels.dihedral import dihedral_one, torsion_moves
from torsionkit.kernels.energy.bonded import cmap_energy, cos_sin_dihedral, periodic
from torsionkit.kernels.energy.buffered import buffered_pair
from torsionkit.kernels.energy.nonbonded import R2_FLOOR, lj_coulomb
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7, PAIR_LJ_COULOMB
from torsionkit.kernels.energy.total import energy_components
from torsionkit.kernels.rotation import apply_rt_indexed, axis_rt_into

__all__ = ["RUN_LENGTH", "rigid_frames", "rigid_frames_serial", "rigid_grid", "rigid_grid_serial"]


@njit(cache=True, inline="always")
def _folded_pair(form, c0, c1, c2, r2, buffer, power):
    """Pair energy at squared distance r2 from the pair's folded constants (kJ/mol).

    LJ 12-6 + plain Coulomb: c0 sigma^2, c1 4 eps, c2 coulomb qq. Buffered 14-7
    + buffered Coulomb (``buffered.buffered_pair``): c0 R*, c1 eps, c2 coulomb qq.
    """
    if form == PAIR_BUFFERED_14_7:
        vdw, el = buffered_pair(c0, c1, c2, r2, buffer, power)
        return vdw + el
    inv_r2 = 1.0 / max(r2, R2_FLOOR)
    s6 = c0 * inv_r2
    s6 = s6 * s6 * s6
    return c1 * (s6 * s6 - s6) + c2 * math.sqrt(inv_r2)


@njit(cache=True, inline="always")
def _pair_loop(r2, par, lo, form, buffer, power):
    # Unsigned indices: numba wraps a negative signed one, and with the start
    # `lo` of unknown sign LLVM gathered the constants instead of loading them.
    start = np.uint64(lo)
    for p in range(np.uint64(r2.shape[0])):
        c = start + p
        r2[p] = _folded_pair(form, par[0, c], par[1, c], par[2, c], r2[p], buffer, power)


# Plain IEEE arithmetic, no fastmath flag: a compiled callee exists in several
# copies (its own, and one linked into each kernel and cached with it), and a
# flag such as reassoc or contract may let LLVM round the copies differently
# (see kernels.nonbonded). The loop is element-wise, so it vectorises anyway,
# and the sum is taken apart, in a fixed order. It is inlined with `form` a
# constant, one loop per form (as paircache._row: with `form` a variable LLVM
# may hoist one form's work into the other's loop).
@njit(cache=True)
def _pair_energies(r2, par, lo, form, buffer, power):
    """r2 (P,) squared distances -> pair energies, folded constants par[:, lo:lo + P]."""
    if form == PAIR_BUFFERED_14_7:
        _pair_loop(r2, par, lo, PAIR_BUFFERED_14_7, buffer, power)
    else:
        _pair_loop(r2, par, lo, PAIR_LJ_COULOMB, buffer, power)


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


# Not inlined: each array passed into an inlined function costs reference
# counts on every call, more than the few terms most groups have here.
@njit(cache=True)
def _other_terms(frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                 tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, cut, cut_off, tors,
                 tor_off, cmaps, cmap_off):  # fmt: skip
    """Energy (kJ/mol) of group g's terms other than its plain pairs, in one frame (N, 3).

    The force field's arrays and scalars are those of ``params``. The term
    lists (the ``terms`` tuple of `rigid_grid`: plain, plain_par, plain_off,
    cut, cut_off, tors, tor_off, cmaps, cmap_off) are: `plain` pairs, scored
    with plain Coulomb and no cutoff (the exceptions, and with no cutoff the
    ordinary pairs too), with their constants `plain_par` (3, P): sigma^2,
    4 eps, coulomb qq; `cut`, ordinary pairs under a cutoff (scored here by
    ``lj_coulomb``); torsion terms `tors`; CMAP terms `cmaps`.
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


#: Grid points per unit of work: a run along a group's last torsion is cut
#: into pieces of at most this many points (the prefix frame is set once per piece).
RUN_LENGTH = 32


@njit(cache=True)
def _circle_coefficients(prefix, pairs, moved, bit, j, d0, d1, d2, turns):
    """(3, P) coefficients of each pair's squared distance as torsion `bit` turns.

    When the atoms whose mask `moved` has `bit` turn by an angle a about the
    axis through prefix[j] along d (Rodrigues: R v = v cos a + (u x v) sin a +
    u (u . v)(1 - cos a)), a pair of one turning atom m and one other atom f,
    taken from the axis point (m', f'), is at squared distance |f' - R m'|^2 =
    c0 + c1 cos a + c2 sin a, with c0 = |f'|^2 + |m'|^2 - 2 (f'.u)(m'.u),
    c1 = -2 (f'.m' - (f'.u)(m'.u)) and c2 = -2 f'.(u x m'). A pair that turns
    together, or not at all, keeps its distance (c1 = c2 = 0), and so does
    every pair when nothing turns (`turns` False).
    """
    n = pairs.shape[0]
    coef = np.zeros((3, n), dtype=np.float64)
    norm = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2) if turns else 1.0
    u0, u1, u2 = d0 / norm, d1 / norm, d2 / norm
    p0, p1, p2 = prefix[j, 0], prefix[j, 1], prefix[j, 2]
    for r in range(n):
        a = pairs[r, 0]
        b = pairs[r, 1]
        turns_a = (moved[a] >> bit) & 1
        if not turns or turns_a == (moved[b] >> bit) & 1:
            dx = prefix[a, 0] - prefix[b, 0]
            dy = prefix[a, 1] - prefix[b, 1]
            dz = prefix[a, 2] - prefix[b, 2]
            coef[0, r] = dx * dx + dy * dy + dz * dz
            continue
        m, f = (a, b) if turns_a else (b, a)
        mx, my, mz = prefix[m, 0] - p0, prefix[m, 1] - p1, prefix[m, 2] - p2
        fx, fy, fz = prefix[f, 0] - p0, prefix[f, 1] - p1, prefix[f, 2] - p2
        fu = fx * u0 + fy * u1 + fz * u2
        mu = mx * u0 + my * u1 + mz * u2
        coef[0, r] = fx * fx + fy * fy + fz * fz + mx * mx + my * my + mz * mz - 2.0 * fu * mu
        coef[1, r] = -2.0 * (fx * mx + fy * my + fz * mz - fu * mu)
        cx = u1 * mz - u2 * my
        cy = u2 * mx - u0 * mz
        cz = u0 * my - u1 * mx
        coef[2, r] = -2.0 * (fx * cx + fy * cy + fz * cz)
    return coef


# The body of both kernels: prange runs in parallel only when inlined into a
# function compiled with parallel=True. Every unit is scored on its own and the
# sums are taken in a fixed order, so both kernels give the same bits.
@njit(cache=True, inline="always")
def _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    (group_tors, group_tor_off, reps, unit_group, unit_first, unit_stop, proj,
     full_group, moved) = groups  # fmt: skip
    plain, plain_par, plain_off, cut, cut_off, tors, tor_off, cmaps, cmap_off = terms
    p = params
    hs, se, q, coulomb, cutoff = p.half_sigma, p.sqrt_eps, p.charge, p.coulomb, p.cutoff
    switch, krf, crf = p.switch, p.krf, p.crf
    form, buffer, power = p.pair_form, p.elec_buffer, p.elec_power
    tor_atoms, tor_n, tor_phase, tor_k = p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k
    cmap_atoms, cmap_map, coeff, cmap_size = p.cmap_atoms, p.cmap_map, p.cmap_coeff, p.cmap_size
    n_groups = plain_off.shape[0] - 1
    longest = 0
    others = np.zeros(n_groups, dtype=np.bool_)
    for g in range(n_groups):
        longest = max(longest, plain_off[g + 1] - plain_off[g])
        others[g] = cut_off[g + 1] > cut_off[g] or tor_off[g + 1] > tor_off[g]
        others[g] = others[g] or cmap_off[g + 1] > cmap_off[g]
    sub_energy = np.empty(reps.shape[0], dtype=np.float64)
    for u in prange(unit_group.shape[0]):
        g = unit_group[u]
        first = unit_first[u]
        torsions = group_tors[group_tor_off[g] : group_tor_off[g + 1]]
        prefix = base.copy()
        for t in torsions[:-1]:
            torsion_moves(
                prefix, quartets[t : t + 1], moving, offsets[t : t + 2], signs[t : t + 1],
                values[reps[first], t : t + 1], False,
            )  # fmt: skip
        last, j, current, turns = 0, 0, 0.0, False
        d0 = d1 = d2 = 0.0
        if torsions.shape[0] > 0:
            last = torsions[-1]
            j, k = quartets[last, 1], quartets[last, 2]
            current = dihedral_one(prefix, quartets[last, 0], j, k, quartets[last, 3])
            d0 = prefix[k, 0] - prefix[j, 0]
            d1 = prefix[k, 1] - prefix[j, 1]
            d2 = prefix[k, 2] - prefix[j, 2]
            # As torsion_moves: an undefined torsion or a zero-length bond is left alone.
            turns = not math.isnan(current) and not (d0 == 0.0 and d1 == 0.0 and d2 == 0.0)
        lo, hi = plain_off[g], plain_off[g + 1]
        coef = _circle_coefficients(prefix, plain[lo:hi], moved, last, j, d0, d1, d2, turns)
        scratch = np.empty(hi - lo, dtype=np.float64)
        needs_frame = g == full_group or others[g]
        frame = prefix.copy()
        rt = np.empty(12, dtype=np.float64)
        atoms = moving[offsets[last] : offsets[last + 1]]
        for s in range(first, unit_stop[u]):
            angle = signs[last] * (values[reps[s], last] - current) if turns else 0.0
            if needs_frame and turns:
                axis_rt_into(prefix[j, 0], prefix[j, 1], prefix[j, 2], d0, d1, d2, angle, rt)
                apply_rt_indexed(prefix, atoms, rt[:9].reshape((3, 3)), rt[9:], frame)
            if g == full_group:
                f = reps[s]
                for a in range(frame.shape[0]):
                    for d in range(3):
                        out[f, a, d] = np.float32(frame[a, d])
            cos_a = math.cos(angle)
            sin_a = math.sin(angle)
            for p in range(hi - lo):
                scratch[p] = coef[0, p] + coef[1, p] * cos_a + coef[2, p] * sin_a
            _pair_energies(scratch, plain_par, lo, form, buffer, power)
            energy = _sum(scratch, hi - lo)
            if others[g]:
                energy += _other_terms(
                    frame, g, hs, se, q, coulomb, cutoff, switch, krf, crf, tor_atoms, tor_n,
                    tor_phase, tor_k, cmap_atoms, cmap_map, coeff, cmap_size, cut, cut_off,
                    tors, tor_off, cmaps, cmap_off,
                )  # fmt: skip
            sub_energy[s] = energy
    n_points = values.shape[0]
    energies = np.zeros(n_points, dtype=np.float64)
    for f in range(n_points):
        for g in range(n_groups):
            energies[f] += sub_energy[proj[g, f]]
    return energies


@njit(cache=True, parallel=True)
def rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    """Rigid scan of every grid point, scored by term groups (layout in the module notes).

    base (N, 3) float64 is the input conformation; `values` (G, T) the target
    dihedrals (radians) of the scanned torsions at each grid point; `groups`
    and `terms` the tuples of the module notes. Grid point f, set, goes to
    out[f] (G, N, 3) float32. Returns the energies (G,) kJ/mol of the float64
    conformations.
    """
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)


@njit(cache=True)
def rigid_grid_serial(params, base, quartets, moving, offsets, signs, values, groups, terms, out):
    """`rigid_grid` on the calling thread: the same bits, no parallel launch."""
    return _rigid_grid(params, base, quartets, moving, offsets, signs, values, groups, terms, out)


# Molecules too large for term groups (``scan.terms.MAX_GROUPED_ATOMS``) are
# scored in full at every grid point. One body for both kernels, as above.
@njit(cache=True, inline="always")
def _rigid_frames(params, base, quartets, moving, offsets, signs, values, out):
    n_frames = out.shape[0]
    energies = np.empty(n_frames, dtype=np.float64)
    for f in prange(n_frames):
        frame = base.copy()
        torsion_moves(frame, quartets, moving, offsets, signs, values[f], False)
        for a in range(frame.shape[0]):
            for d in range(3):
                out[f, a, d] = np.float32(frame[a, d])
        energies[f] = energy_components(params, frame).sum()
    return energies


@njit(cache=True, parallel=True)
def rigid_frames(params, base, quartets, moving, offsets, signs, values, out):
    """Rigid grid points in one pass, each scored in full: set the torsions, score, store.

    For each grid point f: copy `base` (N, 3) float64, set the torsions to
    `values[f]` (radians, (F, T)), store the result in `out[f]` (F, N, 3)
    float32, and return the energy of the float64 conformation, as
    ``energy_components`` sums it. Returns (F,) kJ/mol.
    """
    return _rigid_frames(params, base, quartets, moving, offsets, signs, values, out)


@njit(cache=True)
def rigid_frames_serial(params, base, quartets, moving, offsets, signs, values, out):
    """`rigid_frames` on the calling thread: the same bits, no parallel launch."""
    return _rigid_frames(params, base, quartets, moving, offsets, signs, values, out)
