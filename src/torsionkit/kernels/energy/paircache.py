"""The ordinary pair energies of the current conformation, kept to halve a move's cost.

With no cutoff, a move's change of the ordinary pair terms is the sum over
moving x fixed pairs of E(after) - E(before). The "before" energies belong to
the current conformation: kept in a matrix, they are read instead of computed
again, and the "after" energies, computed anyway, replace them when the move
is accepted. That halves the float64 divisions and square roots, which bound
the pair loops, of every Monte Carlo step, for N^2 doubles of memory (so the
cache is used up to `MAX_CACHED_ATOMS` atoms).

The cache of a conformation (N atoms, P = N padded to a multiple of
``nonbonded.PAD``) is:

- ``matrix`` (N, P): ``matrix[a, b]`` the LJ + Coulomb energy (kJ/mol, no
  cutoff) of the ordinary pair a, b; 0 on the diagonal, on exception pairs
  (summed apart, by :mod:`torsionkit.kernels.energy.bonded`) and in the padding;
- ``cols`` (7, P): x, y, z, half sigma, sqrt epsilon, charge and a weight (1
  on atoms, 0 in the padding) of every atom, as contiguous columns.

`pair_energy` is symmetric bit for bit in its two atoms, so an entry is the
same whichever atom moved last; the sums before and after add the same
columns in the same order, so a move to the same place gives exactly 0. No
fastmath flag is used (see :mod:`torsionkit.kernels.energy.nonbonded`). Kernels
validate nothing.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from torsionkit.kernels.energy.nonbonded import PAD, R2_FLOOR

__all__ = [
    "MAX_CACHED_ATOMS",
    "MIN_CACHED_ATOMS",
    "accept_pairs",
    "delta_pairs_cached",
    "pair_cache",
    "pair_energy",
    "refresh_rows",
]

#: Systems up to this many atoms keep the pair matrix (32 MiB at the limit).
MAX_CACHED_ATOMS = 2048

#: ... and from this many: below it the updates on acceptance cost more than
#: the cache saves (a 38-atom ligand ran 25% slower with it).
MIN_CACHED_ATOMS = 64


@njit(cache=True, inline="always")
def pair_energy(x0, y0, z0, h0, s0, q0, x1, y1, z1, h1, s1, q1, coulomb):
    """LJ + plain Coulomb energy of one ordinary pair (half sigma h, sqrt eps s, charge q)."""
    dx = x0 - x1
    dy = y0 - y1
    dz = z0 - z1
    inv_r2 = 1.0 / max(dx * dx + dy * dy + dz * dz, R2_FLOOR)
    sig = h0 + h1
    s6 = sig * sig * inv_r2
    s6 = s6 * s6 * s6
    return 4.0 * (s0 * s1) * (s6 * s6 - s6) + coulomb * (q0 * q1) * math.sqrt(inv_r2)


@njit(cache=True, inline="always")
def _row(matrix, cols, a, coulomb, offsets, partners):
    """Row a of the matrix from the columns, exceptions and the diagonal set to 0."""
    x, y, z, h, s, q, w = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6]
    row = matrix[a]
    xa, ya, za, ha, sa, qa = x[a], y[a], z[a], h[a], s[a], q[a]
    for b in range(x.shape[0]):
        e = pair_energy(xa, ya, za, ha, sa, qa, x[b], y[b], z[b], h[b], s[b], q[b], coulomb)
        row[b] = e if w[b] != 0.0 else 0.0
    row[a] = 0.0
    for p in range(offsets[a], offsets[a + 1]):
        row[partners[p]] = 0.0


@njit(cache=True)
def pair_cache(hs, se, q, offsets, partners, coulomb, frame):
    """(matrix, cols) of frame (N, 3): the pair cache described in the module notes."""
    n = frame.shape[0]
    width = (n + PAD - 1) // PAD * PAD
    cols = np.zeros((7, width), dtype=np.float64)
    for a in range(n):
        for d in range(3):
            cols[d, a] = frame[a, d]
        cols[3, a] = hs[a]
        cols[4, a] = se[a]
        cols[5, a] = q[a]
        cols[6, a] = 1.0
    matrix = np.empty((n, width), dtype=np.float64)
    for a in range(n):
        _row(matrix, cols, a, coulomb, offsets, partners)
    return matrix, cols


@njit(cache=True)
def refresh_rows(offsets, partners, coulomb, frame, atoms, matrix, cols):
    """Bring the cache up to date after `atoms` moved to their places in frame (any motion)."""
    for a in atoms:
        for d in range(3):
            cols[d, a] = frame[a, d]
    for a in atoms:
        _row(matrix, cols, a, coulomb, offsets, partners)
        for b in range(frame.shape[0]):
            matrix[b, a] = matrix[a, b]


@njit(cache=True, inline="always")
def _moved_row(nx, ny, nz, ha, sa, qa, coulomb, cols, cached, out):
    """One moved atom against every column: (sum after, sum before).

    Columns of weight 0 (moving atoms, exception partners, padding) count 0
    on both sides. The energies after go to `out`; those before are read from
    the atom's cached row; both sums add the same columns in the same order.
    """
    x, y, z, h, s, q, w = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5], cols[6]
    after = 0.0
    before = 0.0
    for b in range(x.shape[0]):
        e = pair_energy(nx, ny, nz, ha, sa, qa, x[b], y[b], z[b], h[b], s[b], q[b], coulomb)
        e = e if w[b] != 0.0 else 0.0
        out[b] = e
        after += e
        before += cached[b] if w[b] != 0.0 else 0.0
    return after, before


@njit(cache=True)
def delta_pairs_cached(offsets, partners, coulomb, moving, moving_mask, new_xyz, matrix, cols,
                       after):  # fmt: skip
    """Change (kJ/mol) of the ordinary pairs moving x fixed, "before" read from the cache.

    `moving` (M,), 1 in `moving_mask` (N,), go rigidly to `new_xyz` (M, 3);
    (matrix, cols) is the cache
    of the current conformation. ``after[r]`` (M, P) receives the new energies
    of moving atom r with every atom (0 with moving ones and exception
    partners), for `accept_pairs`. The weights cols[6] are restored on return.
    """
    w = cols[6]
    for a in moving:
        w[a] = 0.0
    total = 0.0
    for r in range(moving.shape[0]):
        a = moving[r]
        ha, sa, qa = cols[3, a], cols[4, a], cols[5, a]
        if sa == 0.0 and qa == 0.0:
            after[r, :] = 0.0
            continue  # its pair energies are all 0, before and after
        for p in range(offsets[a], offsets[a + 1]):
            w[partners[p]] = 0.0
        new, old = _moved_row(
            np.float64(new_xyz[r, 0]), np.float64(new_xyz[r, 1]), np.float64(new_xyz[r, 2]),
            ha, sa, qa, coulomb, cols, matrix[a], after[r],
        )  # fmt: skip
        total += new - old
        for p in range(offsets[a], offsets[a + 1]):
            b = partners[p]
            if not moving_mask[b]:
                w[b] = 1.0
    for a in moving:
        w[a] = 1.0
    return total


@njit(cache=True)
def accept_pairs(offsets, partners, coulomb, moving, moving_mask, new_xyz, matrix, cols, after):
    """Update the cache for an accepted move scored by `delta_pairs_cached`.

    The pairs with the fixed atoms take their new energies from `after`; those
    within the moving set are computed again from the new positions (a rigid
    motion keeps them up to rounding, and the cache must hold exactly the
    energies of the frame, so that a run restarted from it continues bit for
    bit).
    """
    n = matrix.shape[0]
    for r in range(moving.shape[0]):
        a = moving[r]
        row = after[r]
        for b in range(n):
            if not moving_mask[b]:
                matrix[a, b] = row[b]
                matrix[b, a] = row[b]
        for d in range(3):
            cols[d, a] = new_xyz[r, d]
    x, y, z, h, s, q = cols[0], cols[1], cols[2], cols[3], cols[4], cols[5]
    for r in range(moving.shape[0]):
        a = moving[r]
        for b in moving:
            if b != a:
                matrix[a, b] = pair_energy(
                    x[a], y[a], z[a], h[a], s[a], q[a], x[b], y[b], z[b], h[b], s[b], q[b], coulomb
                )
        for p in range(offsets[a], offsets[a + 1]):
            matrix[a, partners[p]] = 0.0
