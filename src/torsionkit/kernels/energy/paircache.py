"""The ordinary pair energies of the current conformation, kept to halve a move's cost.

With no cutoff, a move's change of the ordinary pair terms is the sum over
moving x fixed pairs of E(after) - E(before). The "before" energies belong to
the current conformation: kept in a matrix, they are read instead of computed
again, and the "after" energies, computed anyway, replace them when the move
is accepted. That halves the float64 divisions and square roots, which bound
the pair loops, of every Monte Carlo step, for N^2 doubles of memory (so the
cache is used up to `MAX_CACHED_ATOMS` atoms).

Both pair forms of :mod:`torsionkit.kernels.energy.params` are cached by the
same kernels: `pair_energy` picks the formula by ``form`` (LJ 12-6 + Coulomb,
or MMFF's buffered 14-7 + buffered Coulomb of
:mod:`torsionkit.kernels.energy.buffered`); the test is loop-invariant, so
LLVM compiles one vectorised loop per form. The cache of a conformation (N
atoms, P = N padded to a multiple of `ROW_PAD`) is:

- ``matrix`` (N, P): ``matrix[a, b]`` the vdW + Coulomb energy (kJ/mol, no
  cutoff) of the ordinary pair a, b; 0 on the diagonal, on exception pairs
  (summed apart, by :mod:`torsionkit.kernels.energy.crossing` or
  :mod:`torsionkit.kernels.energy.bonded`) and in the padding;
- ``cols`` (8 + 3K, P): x, y, z, u, v, charge and a weight (1 on atoms, 0 in
  the padding) of every atom, as contiguous columns, and a last row of
  scratch (0 between calls). For LJ (K = 0) u is half sigma and v sqrt
  epsilon. For the buffered form u is the atom's vdW type t (as a float), v
  the largest epsilon of its type (0: no vdW with any atom), and rows
  ``7 + 3 t``, ``8 + 3 t``, ``9 + 3 t`` hold R* and the pair's
  ``buffered_constants`` (R*^7, eps (1.07 R*)^7) of type t with every atom,
  so a row of pairs reads contiguous columns (a gather from the (K, K)
  tables is not vectorised) and computes no per-type products;
- ``ordinary`` (N, P) uint8: 1 where the pair a, b is ordinary, 0 on the
  diagonal, on exception pairs and in the padding (fixed for the run).

`pair_energy` is symmetric bit for bit in its two atoms (the tables are read
as ``[min(t, u), max(t, u)]``, the charge product is ``coulomb (q_a q_b)``),
so an entry is the same whichever atom moved last; a move's differences after -
before are summed in a fixed order, so a move to the same place gives exactly
0. No fastmath flag is used (see :mod:`torsionkit.kernels.energy.nonbonded`).
Kernels validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.energy.buffered import buffered_constants, buffered_pair_folded
from torsionkit.kernels.energy.nonbonded import R2_FLOOR
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7, PAIR_LJ_COULOMB

__all__ = [
    "MAX_CACHED_ATOMS",
    "MIN_CACHED_ATOMS",
    "ROW_PAD",
    "accept_pairs",
    "cache_pays",
    "delta_pairs_cached",
    "pair_cache",
    "pair_energy",
    "refresh_rows",
]

#: The rows are padded to a multiple of this, the vector width of their loops
#: (4 doubles): any more padding is columns computed for nothing (to 16, as the
#: uncached pair loops pad, salbutamol's 38 atoms took 48 columns, 7% slower steps).
ROW_PAD = 4

#: Systems up to this many atoms keep the pair matrix (32 MiB at the limit).
MAX_CACHED_ATOMS = 2048

#: ... and, with LJ pairs, from this many. Smaller LJ systems step faster with
#: the cache too (the 22-atom dipeptide ~0.52 against ~0.78 us), but its kernels
#: compile both pair forms' rows: the README's main job then took 9.7-11.3 s to
#: compile on its first run, against 6.6-7.2 s without (the goal is <= 8 s).
MIN_CACHED_ATOMS = 64


@njit(cache=True)
def cache_pays(form, n_atoms):
    """Whether the Monte Carlo loop keeps the pair cache of `n_atoms` atoms (no cutoff)."""
    if form == PAIR_LJ_COULOMB:
        return MIN_CACHED_ATOMS <= n_atoms <= MAX_CACHED_ATOMS
    return n_atoms <= MAX_CACHED_ATOMS


@njit(cache=True, inline="always")
def pair_energy(form, ua, va, ub, vb, kb, qq, r2, buffer, power):
    """vdW + Coulomb energy of one ordinary pair at squared distance r2 (kJ/mol).

    `qq` is ``coulomb (q_a q_b)``. LJ: u half sigma, v sqrt epsilon of each
    atom (`kb` unused). Buffered: ``ub``, ``vb``, ``kb`` the pair's R*, R*^7
    and eps (1.07 R*)^7 (``ua``, ``va`` unused), `buffer` and `power` those
    of buffered Coulomb.
    """
    if form == PAIR_BUFFERED_14_7:
        vdw, el = buffered_pair_folded(ub, vb, kb, qq, r2, buffer, power)
        return vdw + el
    inv_r2 = 1.0 / max(r2, R2_FLOOR)
    sig = ua + ub
    s6 = sig * sig * inv_r2
    s6 = s6 * s6 * s6
    return 4.0 * (va * vb) * (s6 * s6 - s6) + qq * math.sqrt(inv_r2)


@njit(cache=True, inline="always")
def _columns(form, cols, a):
    """(u, v, k, u_a, v_a): the columns atom a's pairs read, and its own u and v."""
    if form == PAIR_BUFFERED_14_7:
        t = int(cols[3, a])
        return cols[7 + 3 * t], cols[8 + 3 * t], cols[9 + 3 * t], 0.0, 0.0
    return cols[3], cols[4], cols[4], cols[3, a], cols[4, a]


@njit(cache=True, inline="always")
def _row_of(matrix, cols, ordinary, a, form, coulomb, buffer, power):
    """Row a of the matrix from the columns, 0 where `ordinary` is (exceptions, diagonal)."""
    x, y, z, q = cols[0], cols[1], cols[2], cols[5]
    u, v, k, ua, va = _columns(form, cols, a)
    row = matrix[a]
    keep = ordinary[a]
    xa, ya, za, qa = x[a], y[a], z[a], q[a]
    for b in range(x.shape[0]):
        dx, dy, dz = xa - x[b], ya - y[b], za - z[b]
        e = pair_energy(form, ua, va, u[b], v[b], k[b], coulomb * (qa * q[b]),
                        dx * dx + dy * dy + dz * dz, buffer, power)  # fmt: skip
        row[b] = e if keep[b] != 0 else 0.0


# The loops are inlined with `form` a constant: LLVM then compiles each form's
# loop alone (with `form` a variable it hoisted the buffered form's square root
# above the test, into the LJ loop too: ~20% slower LJ steps).
@njit(cache=True, inline="always")
def _row(matrix, cols, ordinary, a, form, coulomb, buffer, power):
    """`_row_of` with `form` a constant in each inlined copy."""
    if form == PAIR_BUFFERED_14_7:
        _row_of(matrix, cols, ordinary, a, PAIR_BUFFERED_14_7, coulomb, buffer, power)
    else:
        _row_of(matrix, cols, ordinary, a, PAIR_LJ_COULOMB, coulomb, buffer, power)


@njit(cache=True)
def pair_cache(params, frame):
    """(matrix, cols, ordinary) of frame (N, 3) under `params`: the cache of the module notes."""
    p = params
    form, coulomb, buffer, power = p.pair_form, p.coulomb, p.elec_buffer, p.elec_power
    n = frame.shape[0]
    width = (n + ROW_PAD - 1) // ROW_PAD * ROW_PAD
    n_types = p.vdw_rstar.shape[0] if form == PAIR_BUFFERED_14_7 else 0
    cols = np.zeros((8 + 3 * n_types, width), dtype=np.float64)
    for a in range(n):
        for d in range(3):
            cols[d, a] = frame[a, d]
        cols[5, a] = p.charge[a]
        cols[6, a] = 1.0
        if form == PAIR_BUFFERED_14_7:
            t = p.vdw_type[a]
            cols[3, a] = t
            for s in range(n_types):
                lo, hi = min(s, t), max(s, t)
                rstar, eps = p.vdw_rstar[lo, hi], p.vdw_eps[lo, hi]
                cols[7 + 3 * s, a] = rstar
                cols[8 + 3 * s, a], cols[9 + 3 * s, a] = buffered_constants(rstar, eps)
                cols[4, a] = max(cols[4, a], eps)
        else:
            cols[3, a] = p.half_sigma[a]
            cols[4, a] = p.sqrt_eps[a]
    ordinary = np.zeros((n, width), dtype=np.uint8)
    for a in range(n):
        for b in range(n):
            ordinary[a, b] = 1
        ordinary[a, a] = 0
        for e in range(p.exc_offsets[a], p.exc_offsets[a + 1]):
            ordinary[a, p.exc_partner[e]] = 0
    matrix = np.empty((n, width), dtype=np.float64)
    for a in range(n):
        _row(matrix, cols, ordinary, a, form, coulomb, buffer, power)
    return matrix, cols, ordinary


@njit(cache=True)
def refresh_rows(form, coulomb, buffer, power, frame, atoms, matrix, cols, ordinary):
    """Bring the cache up to date after `atoms` moved to their places in frame (any motion)."""
    for a in atoms:
        for d in range(3):
            cols[d, a] = frame[a, d]
    for a in atoms:
        _row(matrix, cols, ordinary, a, form, coulomb, buffer, power)
        for b in range(frame.shape[0]):
            matrix[b, a] = matrix[a, b]


@njit(cache=True, inline="always")
def _moved_row(nx, ny, nz, form, ua, va, qa, u, v, k, coulomb, buffer, power, cols, cached,
               ordinary, out, acc):  # fmt: skip
    """One moved atom against every column: after - before over the fixed ones, into `acc`.

    `ordinary` is the atom's row of the cache's `ordinary` (1: an ordinary
    pair). Weights: 1 a fixed atom, 2 a moving one (its column at its new
    place), 0 padding. The energies after go to `out` for every ordinary
    pair, with moving atoms too (0 for the others); those before are read
    from the atom's cached row. The differences are added column by column to
    `acc` (P,), not to one running sum: a running sum in order is one add per
    column that waits for the last, which bounded the row. A move to the same
    place adds exactly 0.
    """
    x, y, z, q, w = cols[0], cols[1], cols[2], cols[5], cols[6]
    for b in range(x.shape[0]):
        dx, dy, dz = nx - x[b], ny - y[b], nz - z[b]
        e = pair_energy(form, ua, va, u[b], v[b], k[b], coulomb * (qa * q[b]),
                        dx * dx + dy * dy + dz * dz, buffer, power)  # fmt: skip
        keep = ordinary[b] != 0
        out[b] = e if keep else 0.0
        acc[b] += e - cached[b] if keep and w[b] == 1.0 else 0.0


# The two kernels a Monte Carlo step calls allocate nothing, and are compiled
# without numba's reference counting (_nrt=False): each row view (x = cols[0])
# and array argument otherwise costs an atomic incref and decref, not inlined,
# which took ~20% of an MMFF94 step (perf, atorvastatin).
@njit(cache=True, _nrt=False)
def delta_pairs_cached(form, coulomb, buffer, power, frame, moving, new_xyz, matrix, cols,
                       ordinary, after):  # fmt: skip
    """Change (kJ/mol) of the ordinary pairs moving x fixed, "before" read from the cache.

    `moving` (M,) go rigidly from their places in `frame` (N, 3), the
    conformation of the cache (matrix, cols, ordinary), to `new_xyz` (M, 3);
    `form`, `coulomb`, `buffer`, `power` are the members ``pair_form``,
    ``coulomb``, ``elec_buffer``, ``elec_power`` of the params the cache was
    built from. ``after[r]`` (M, P) receives the new energies of moving atom
    r with every atom, the moving ones at their new places too (0 with itself
    and exception partners), for `accept_pairs`. The columns are restored on
    return. The exception partners are masked by the static `ordinary`
    rows, not by weights set per row: a row's 8-byte stores into the weights
    just before its loop read them 32 bytes at a time stalled every row
    (store forwarding), ~25% of an MMFF94 step.
    """
    w = cols[6]
    acc = cols[cols.shape[0] - 1]  # all 0 on entry and on return
    for r in range(moving.shape[0]):
        a = moving[r]
        w[a] = 2.0
        for d in range(3):
            cols[d, a] = new_xyz[r, d]
    for r in range(moving.shape[0]):
        a = moving[r]
        if cols[4, a] == 0.0 and cols[5, a] == 0.0:
            after[r, :] = 0.0
            continue  # its pair energies are all 0, before and after
        u, v, k, ua, va = _columns(form, cols, a)
        if form == PAIR_BUFFERED_14_7:  # a constant form in each copy: see _row
            _moved_row(
                cols[0, a], cols[1, a], cols[2, a], PAIR_BUFFERED_14_7, ua, va, cols[5, a],
                u, v, k, coulomb, buffer, power, cols, matrix[a], ordinary[a], after[r], acc,
            )  # fmt: skip
        else:
            _moved_row(
                cols[0, a], cols[1, a], cols[2, a], PAIR_LJ_COULOMB, ua, va, cols[5, a],
                u, v, k, coulomb, buffer, power, cols, matrix[a], ordinary[a], after[r], acc,
            )  # fmt: skip
    for a in moving:
        w[a] = 1.0
        for d in range(3):
            cols[d, a] = frame[a, d]
    # Four running sums in a fixed order (P is a multiple of ROW_PAD, 4):
    # one sum in order would wait ~4 cycles per column.
    s0 = s1 = s2 = s3 = 0.0
    for b in range(0, acc.shape[0], 4):
        s0 += acc[b]
        s1 += acc[b + 1]
        s2 += acc[b + 2]
        s3 += acc[b + 3]
        acc[b] = acc[b + 1] = acc[b + 2] = acc[b + 3] = 0.0
    return (s0 + s1) + (s2 + s3)


@njit(cache=True, _nrt=False)
def accept_pairs(moving, new_xyz, matrix, cols, after):
    """Update the cache (matrix, cols) for an accepted move scored by `delta_pairs_cached`.

    `after` holds every new pair energy of the moving atoms, those within the
    moving set included (computed from the new positions, not kept from
    before: a rigid motion keeps them only up to rounding, and the cache
    must hold exactly the energies of the frame, so that a run restarted
    from it continues bit for bit). Rows and columns are copied (the pair
    energy is symmetric bit for bit).
    """
    n = matrix.shape[0]
    for r in range(moving.shape[0]):
        a = moving[r]
        row = after[r]
        for b in range(n):
            matrix[b, a] = row[b]
        for b in range(row.shape[0]):  # a loop, not a slice: see dihedral.copy_frame
            matrix[a, b] = row[b]
        for d in range(3):
            cols[d, a] = new_xyz[r, d]
