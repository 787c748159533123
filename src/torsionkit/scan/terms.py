"""The energy terms of a rigid scan, sorted into groups by the torsions they depend on.

Prepares the arrays of :mod:`torsionkit.kernels.rigidscan` (the idea and
the layout are in its notes): each scanned torsion t gives bit t to the atoms
it moves; a pair of atoms depends on the XOR of their masks, a torsion or
CMAP term on the bits some but not all of its atoms carry. Terms with the
same dependency set form one group, scored once per point of the sub-grid
over its torsions.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from torsionkit.forcefield.layout import PAIR_BUFFERED_14_7, PAIR_LJ_COULOMB, EnergyParams
from torsionkit.kernels.rigidscan import RUN_LENGTH

__all__ = ["MAX_GROUPED_ATOMS", "RigidTerms", "rigid_terms"]

#: Rigid scans of molecules up to this many atoms are scored by term groups;
#: the list of all atom pairs (N^2 / 2 of them) stays under ~50 MB.
MAX_GROUPED_ATOMS = 2000

# Bits of an int64 mask: one per scanned torsion.
_MAX_TORSIONS = 62


class RigidTerms(NamedTuple):
    """The ``groups`` and ``terms`` tuples of ``kernels.rigidscan.rigid_grid``.

    ``work`` is the number of terms the scan scores in all, for choosing threads.
    """

    groups: tuple
    terms: tuple
    work: int


def _dependence(moved: np.ndarray, on_axis: np.ndarray) -> np.ndarray:
    """The torsions each term depends on, from the bits of its atoms (n_terms, n_atoms).

    Torsion t changes a term when t moves some of its atoms and leaves others
    in place; atoms on t's axis (its j and k) stay put either way, so they
    count for neither.
    """
    off_axis = ~on_axis
    some_moved = np.bitwise_or.reduce(moved & off_axis, axis=1)
    some_fixed = np.bitwise_or.reduce(~moved & off_axis, axis=1)
    return some_moved & some_fixed


def _grouped(keys: np.ndarray, group_keys: np.ndarray, items: np.ndarray):
    """items sorted (stably) by the group of their key, and the (n_groups + 1,) offsets."""
    group = np.searchsorted(group_keys, keys)
    order = np.argsort(group, kind="stable")
    offsets = np.zeros(group_keys.size + 1, dtype=np.int64)
    np.cumsum(np.bincount(group, minlength=group_keys.size), out=offsets[1:])
    return np.ascontiguousarray(items[order], dtype=np.int64), offsets


def rigid_terms(params: EnergyParams, quartets, moving, offsets, sizes) -> RigidTerms | None:
    """Group the terms of ``params`` for a rigid scan; None if too large.

    Both pair forms (LJ 12-6 + Coulomb, MMFF's buffered 14-7 + buffered
    Coulomb) are grouped, with the constants of each pair folded in.

    Parameters
    ----------
    params : EnergyParams
        ``ForceField.kernel_params()``.
    quartets : int64 (T, 4)
        The scanned torsions.
    moving, offsets : int64 arrays
        The atoms each scanned torsion moves (flat, with offsets).
    sizes : sequence of int
        Grid points on each axis (the grid is their C-order product).
    """
    hs, se, q = params.half_sigma, params.sqrt_eps, params.charge
    n = q.shape[0]
    n_torsions = len(sizes)
    form = params.pair_form
    if (
        n > MAX_GROUPED_ATOMS
        or n_torsions > _MAX_TORSIONS
        or form not in (PAIR_LJ_COULOMB, PAIR_BUFFERED_14_7)
    ):
        return None
    moved = np.zeros(n, dtype=np.int64)
    on_axis = np.zeros(n, dtype=np.int64)
    for t in range(n_torsions):
        bit = np.int64(1) << t
        moved[moving[offsets[t] : offsets[t + 1]]] |= bit
        on_axis[quartets[t, 1:3]] |= bit

    coulomb = params.coulomb
    # The buffered forms have no cutoff (kernels.energy.total ignores it for them).
    cutoff = params.cutoff if form == PAIR_LJ_COULOMB else 0.0
    a, b = np.triu_indices(n, 1)
    excluded = np.zeros((n, n), dtype=bool)
    exc_pairs = params.exc_pairs
    excluded[exc_pairs[:, 0], exc_pairs[:, 1]] = True
    if form == PAIR_BUFFERED_14_7:
        vt = params.vdw_type
        pair_eps = params.vdw_eps[vt[a], vt[b]]
    else:
        pair_eps = se[a] * se[b]
    keep = ~excluded[a, b] & ((pair_eps != 0.0) | ((q[a] * q[b]) != 0.0))
    ordinary = np.stack([a[keep], b[keep]], axis=1)
    exc_ids = np.flatnonzero((params.exc_qq != 0.0) | (params.exc_eps != 0.0))
    # Exceptions, and with no cutoff the ordinary pairs too, share one formula
    # with the constants of each pair folded in (kernels.rigidscan._folded_pair):
    # LJ and plain Coulomb (sigma^2, 4 eps, qq), or buffered 14-7 and buffered
    # Coulomb (R*, eps, qq; MMFF's 1-4 pairs carry their own, the 0.75 in qq).
    sig = params.exc_sigma[exc_ids]
    if form == PAIR_BUFFERED_14_7:
        exc_par = np.stack([sig, params.exc_eps[exc_ids], params.exc_qq[exc_ids]])
    else:
        exc_par = np.stack([sig * sig, 4.0 * params.exc_eps[exc_ids], params.exc_qq[exc_ids]])
    plain, plain_par = exc_pairs[exc_ids], exc_par
    cut = np.zeros((0, 2), dtype=np.int64)
    if cutoff > 0.0:
        cut = ordinary
    else:
        oa, ob = ordinary[:, 0], ordinary[:, 1]
        if form == PAIR_BUFFERED_14_7:
            ta, tb = vt[oa], vt[ob]
            # (coulomb q_a) q_b, as kernels.energy.buffered sums them
            qq = coulomb * q[oa] * q[ob]
            par = np.stack([params.vdw_rstar[ta, tb], params.vdw_eps[ta, tb], qq])
        else:
            sig = hs[oa] + hs[ob]
            par = np.stack([sig * sig, 4.0 * (se[oa] * se[ob]), coulomb * (q[oa] * q[ob])])
        plain = np.concatenate([plain, ordinary])
        plain_par = np.concatenate([plain_par, par], axis=1)
    tor_atoms, cmap_atoms = params.tor_atoms, params.cmap_atoms
    items = (plain, cut, np.arange(tor_atoms.shape[0]), np.arange(cmap_atoms.shape[0]))
    keys = tuple(
        _dependence(moved[atoms], on_axis[atoms]) for atoms in (plain, cut, tor_atoms, cmap_atoms)
    )
    # The group of every torsion is always there, even empty: it writes the frames.
    every = (1 << n_torsions) - 1
    group_keys = np.union1d(np.concatenate(keys), [every])
    lists = [_grouped(key, group_keys, item) for key, item in zip(keys, items, strict=True)]
    plain_order = np.argsort(np.searchsorted(group_keys, keys[0]), kind="stable")
    terms = (
        lists[0][0],
        np.ascontiguousarray(plain_par[:, plain_order], dtype=np.float64),
        *lists[0][1:],
        *lists[1],
        *lists[2],
        *lists[3],
    )
    counts = sum(np.diff(off) for _, off in lists)

    sizes = np.asarray(sizes, dtype=np.int64)
    n_points = int(np.prod(sizes))
    digits = np.unravel_index(np.arange(n_points), tuple(sizes))
    group_tors, group_tor_off, reps, sub_off = [], [0], [], [0]
    units: list[tuple[int, int, int]] = []
    proj = np.empty((group_keys.size, n_points), dtype=np.int64)
    work = 0
    for g, key in enumerate(group_keys):
        axes = [t for t in range(n_torsions) if (int(key) >> t) & 1]
        group_tors.extend(axes)
        group_tor_off.append(len(group_tors))
        sub = (
            np.ravel_multi_index(tuple(digits[t] for t in axes), tuple(sizes[axes]))
            if axes
            else np.zeros(n_points, dtype=np.int64)
        )
        _, first = np.unique(sub, return_index=True)
        start = sub_off[-1]
        proj[g] = start + sub
        reps.append(first)
        sub_off.append(start + first.size)
        work += first.size * int(counts[g])
        # Runs along the group's last torsion, cut into pieces of RUN_LENGTH points.
        run = int(sizes[axes[-1]]) if axes else 1
        for block in range(0, first.size, run):
            for lo in range(block, block + run, RUN_LENGTH):
                units.append((g, start + lo, start + min(lo + RUN_LENGTH, block + run)))

    unit_group, unit_first, unit_stop = (
        np.array(c, dtype=np.int64) for c in zip(*units, strict=True)
    )
    groups = (
        np.asarray(group_tors, dtype=np.int64),
        np.asarray(group_tor_off, dtype=np.int64),
        np.ascontiguousarray(np.concatenate(reps), dtype=np.int64),
        unit_group,
        unit_first,
        unit_stop,
        proj,
        int(np.searchsorted(group_keys, every)),
        moved,
    )
    return RigidTerms(groups, terms, work)
