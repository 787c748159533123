"""Energy of a conformation, and its change when one side of a torsion turns.

Every kernel takes the force field as one argument, ``params``, the tuple
built by :meth:`torsionkit.ForceField.kernel_params` (the built-in steric
model and OpenMM imports give the same layout, so one compiled loop serves
both). Coordinates are nm, energies kJ/mol, arithmetic float64. Kernels
validate nothing.

Layout of ``params`` (N atoms, E exceptions, T torsion terms, C CMAP terms)::

     0 half_sigma   (N,)   sigma_i / 2, so sigma_ij = h_i + h_j (Lorentz)
     1 sqrt_eps     (N,)   sqrt(epsilon_i), so eps_ij = s_i s_j (Berthelot)
     2 charge       (N,)   e; Coulomb energy is coulomb * q_i q_j / r
     3 exc_pairs    (E, 2) pairs taken out of the ordinary pair sum (a < b)
     4 exc_qq       (E,)   coulomb * chargeProd of the exception
     5 exc_sigma    (E,)
     6 exc_eps      (E,)   epsilon of the exception (0 for a pure exclusion)
     7 exc_offsets  (N+1,) per-atom rows of the exception graph, both ways:
     8 exc_partner         partners of atom a are exc_partner[exc_offsets[a]:
     9 exc_id              exc_offsets[a+1]] (sorted), exception ids in exc_id
    10 tor_atoms    (T, 4)
    11 tor_n        (T,)   periodicity (float)
    12 tor_phase    (T,)   radians
    13 tor_k        (T,)   kJ/mol; E = k (1 + cos(n phi - phase))
    14 tor_offsets  (N+1,) per-atom rows of torsion term ids
    15 tor_ids
    16 cmap_atoms   (C, 8) two quartets: phi atoms then psi atoms
    17 cmap_map     (C,)   which map
    18 cmap_coeff   (n_maps, G, G, 16) bicubic coefficients per patch, c[4 i + j]
    19 cmap_size    (n_maps,) grid size of each map (<= G)
    20 cmap_offsets (N+1,) per-atom rows of CMAP term ids
    21 cmap_ids
    22 coulomb      float  kJ nm / (mol e^2), OpenMM's ONE_4PI_EPS0
    23 cutoff       float  nm; 0 means no cutoff (every pair, plain Coulomb)
    24 switch       float  nm; LJ switching starts here (== cutoff: no switching)
    25 krf          float  reaction-field k (nm^-3), used only with a cutoff
    26 crf          float  reaction-field c (nm^-1), used only with a cutoff

Pair terms are those of OpenMM's ``NonbondedForce``: with no cutoff, every
pair not in an exception interacts by LJ and plain Coulomb; with a cutoff
(``CutoffNonPeriodic``), pairs closer than the cutoff interact by LJ
(optionally switched) and reaction-field Coulomb ``q_i q_j (1/r + krf r^2 -
crf)``. Exceptions (excluded pairs and scaled 1-4 pairs) are summed apart,
with their own charge product, sigma and epsilon, plain Coulomb and no cutoff,
as OpenMM does. Bonds and angles are absent: a rigid turn about a bond does
not change them.

The terms are computed in :mod:`torsionkit.kernels.energy.nonbonded` (ordinary
pairs, no cutoff), :mod:`torsionkit.kernels.energy.cells` (ordinary pairs within a
cutoff) and :mod:`torsionkit.kernels.energy.bonded` (exceptions, torsions, CMAP);
the entry points here dispatch to them. The Monte Carlo loop's aids, the pair
energies of the current frame (:mod:`torsionkit.kernels.energy.paircache`) and the
bonded terms crossing each torsion (:mod:`torsionkit.kernels.energy.crossing`), are
used by `delta_energy_cached_into`.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

from torsionkit.kernels.energy.bonded import (
    bonded_terms,
    delta_cmap,
    delta_exceptions,
    delta_torsions,
)
from torsionkit.kernels.energy.cells import delta_pairs_cutoff, pairs_cells
from torsionkit.kernels.energy.crossing import delta_crossing_exceptions, delta_crossing_torsions
from torsionkit.kernels.energy.nonbonded import (
    MIN_VECTOR_ROW,
    PAD,
    R2_FLOOR,
    delta_pairs_all,
    pairs_all,
    pairs_all_scalar,
)
from torsionkit.kernels.energy.paircache import delta_pairs_cached

__all__ = [
    "N_COMPONENTS",
    "R2_FLOOR",
    "delta_energy",
    "delta_energy_cached_into",
    "delta_energy_into",
    "delta_workspace",
    "energy_components",
    "energy_components_frames",
    "total_energy",
]

# R2_FLOOR, the floor of squared pair distances, is defined with the pair
# terms in kernels.nonbonded and re-exported here.

#: Components returned by `energy_components`, in order:
#: lj, coulomb, lj14, coulomb14, torsion, cmap.
N_COMPONENTS = 6


@njit(cache=True)
def energy_components(params, frame):
    """Energy terms of one frame (N, 3): float64 (6,) lj, coulomb, lj14, coulomb14, torsion, cmap.

    With no cutoff every pair is summed exactly (O(N^2)); with a cutoff, a
    cell list finds the pairs in range (O(N)).
    """
    out = np.zeros(N_COMPONENTS, dtype=np.float64)
    if params[23] > 0.0:
        pairs_cells(params, frame, out)
    elif frame.shape[0] < 2 * MIN_VECTOR_ROW:
        pairs_all_scalar(params, frame, out)
    else:
        pairs_all(params, frame, out)
    bonded_terms(params, frame, out)
    return out


@njit(cache=True)
def total_energy(params, frame):
    """Total energy of one frame (N, 3) float64, kJ/mol."""
    return energy_components(params, frame).sum()


@njit(cache=True, parallel=True)
def energy_components_frames(params, xyz):
    """`energy_components` of every frame of xyz (F, N, 3): float64 (F, 6)."""
    out = np.empty((xyz.shape[0], N_COMPONENTS), dtype=np.float64)
    for f in prange(xyz.shape[0]):
        out[f] = energy_components(params, xyz[f])
    return out


@njit(cache=True)
def delta_workspace(params, n_atoms):
    """Work space for `delta_energy_into` on `n_atoms` atoms: a float64 (rows, cols) array.

    Its contents need no initialisation and are garbage between calls; one
    array serves any number of sequential calls (not concurrent ones).
    """
    rows = 8 if params[23] <= 0.0 else 1
    return np.empty((rows, (n_atoms + PAD - 1) // PAD * PAD), dtype=np.float64)


@njit(cache=True)
def delta_energy(params, frame, moving, moving_mask, new_moving_xyz):
    """E(after) - E(before) when the atoms `moving` go rigidly to `new_moving_xyz`.

    Parameters
    ----------
    params : tuple
        From ``ForceField.kernel_params()``.
    frame : float64 (N, 3)
        Current coordinates; not modified.
    moving : int64 (M,)
        Atoms that move (distinct).
    moving_mask : uint8 or bool (N,)
        1 exactly on `moving`.
    new_moving_xyz : float64 (M, 3)
        Their new positions, row m for atom moving[m].

    Only the terms coupling a moving atom with a fixed one are evaluated, so
    the result is exact for a rigid motion of the moving set (a torsion move)
    and ignores any change inside it otherwise. Cost: with no cutoff
    O(M (N - M)); with a cutoff O(N) cheap box tests plus O(M x neighbours).
    This allocates its work space on every call; a loop of many calls passes
    one from `delta_workspace` to `delta_energy_into` instead (same result,
    bit for bit).
    """
    if moving.shape[0] == 0:
        return 0.0
    work = delta_workspace(params, frame.shape[0])
    return delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work)


@njit(cache=True, inline="always")
def delta_energy_into(params, frame, moving, moving_mask, new_moving_xyz, work):
    """`delta_energy` with caller-owned work space: nothing is allocated with no cutoff.

    `work` is ``delta_workspace(params, N)`` (any contents; overwritten).
    Inlined into its caller, which saves passing `params` through one more
    compiled call. With a cutoff, the cell search still allocates its own
    (O(M + neighbours)) arrays.
    """
    m = moving.shape[0]
    if m == 0:
        return 0.0
    cutoff = params[23]
    # With no cutoff, rows 0-6 are the fixed atoms' columns, row 7 `slot`;
    # with a cutoff only `slot`. slot[a] is the row in `moving` of a moving
    # atom a (and, with no cutoff, the column of a fixed one), stored as float.
    slot = work[work.shape[0] - 1]
    for r in range(m):
        slot[moving[r]] = r
    delta = delta_exceptions(
        params[4], params[5], params[6], params[7], params[8], params[9],
        frame, moving, moving_mask, new_moving_xyz,
    )  # fmt: skip
    if params[10].shape[0] > 0:
        delta += delta_torsions(
            params[10], params[11], params[12], params[13], params[14], params[15],
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if params[16].shape[0] > 0:
        delta += delta_cmap(
            params[16], params[17], params[18], params[19], params[20], params[21],
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if cutoff > 0.0:
        delta += delta_pairs_cutoff(params, frame, moving, moving_mask, new_moving_xyz)
    else:
        lj, el = delta_pairs_all(
            params[0], params[1], params[2], params[7], params[8],
            frame, moving, moving_mask, new_moving_xyz, work,
        )  # fmt: skip
        delta += lj + params[22] * el
    return delta


@njit(cache=True, inline="always")
def delta_energy_cached_into(params, frame, moving, moving_mask, new_moving_xyz, work, cache,
                             crossing):  # fmt: skip
    """The change of energy of one torsion's turn with no cutoff, as the Monte Carlo loop has it.

    As `delta_energy_into`, with two aids the loop keeps: `cache`, (matrix,
    cols, after) with ``kernels.paircache.pair_cache(...)`` of `frame` and an
    ``after`` (M, cols.shape[1]) float64 array (it receives the new pair
    energies, for ``paircache.accept_pairs``), so the pairs' old energies are
    read, not computed; and `crossing`, (tor_ids, exc_ids), this torsion's
    slices of ``kernels.crossing.crossing_terms``, so only the bonded terms
    that cross its moving side are visited. The result equals
    `delta_energy_into`'s to rounding (~1e-13 relative); a move to the same
    place gives exactly 0.
    """
    if moving.shape[0] == 0:
        return 0.0
    matrix, cols, after = cache
    tor_ids, exc_ids = crossing
    slot = work[work.shape[0] - 1]
    for r in range(moving.shape[0]):
        slot[moving[r]] = r
    delta = delta_crossing_exceptions(
        params[3], params[4], params[5], params[6], exc_ids,
        frame, moving_mask, new_moving_xyz, slot,
    )  # fmt: skip
    delta += delta_crossing_torsions(
        params[10], params[11], params[12], params[13], tor_ids,
        frame, moving_mask, new_moving_xyz, slot,
    )  # fmt: skip
    if params[16].shape[0] > 0:
        delta += delta_cmap(
            params[16], params[17], params[18], params[19], params[20], params[21],
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    return delta + delta_pairs_cached(
        params[7], params[8], params[22], moving, moving_mask, new_moving_xyz, matrix, cols, after
    )
