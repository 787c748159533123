"""Energy of a conformation, and its change when one side of a torsion turns.

Every kernel takes the force field as one argument, ``params``, the
:class:`~torsionkit.kernels.energy.params.EnergyParams` named tuple built by
:meth:`torsionkit.ForceField.kernel_params` (the built-in steric model and
OpenMM imports give the same layout, so one compiled loop serves both; its
members and the pair terms they define are documented in
:mod:`torsionkit.kernels.energy.params`). Coordinates are nm, energies
kJ/mol, arithmetic float64. Kernels validate nothing. Bonds and angles are
absent: a rigid turn about a bond does not change them.

The terms are computed in :mod:`torsionkit.kernels.energy.nonbonded` (ordinary
pairs, no cutoff), :mod:`torsionkit.kernels.energy.cells` (ordinary pairs within a
cutoff) and :mod:`torsionkit.kernels.energy.bonded` (exceptions, torsions, CMAP);
the entry points here dispatch to them. The Monte Carlo loop's one-torsion step
(:mod:`torsionkit.kernels.montecarlo`) puts the same terms together with two aids,
the pair energies of the current frame (:mod:`torsionkit.kernels.energy.paircache`)
and the bonded terms crossing each torsion (:mod:`torsionkit.kernels.energy.crossing`).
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
from torsionkit.kernels.energy.buffered import buffered_pairs, delta_buffered_pairs
from torsionkit.kernels.energy.cells import delta_pairs_cutoff, pairs_cells
from torsionkit.kernels.energy.nonbonded import (
    MIN_VECTOR_ROW,
    PAD,
    R2_FLOOR,
    delta_pairs_all,
    pairs_all,
    pairs_all_scalar,
)
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7

__all__ = [
    "N_COMPONENTS",
    "R2_FLOOR",
    "delta_energy",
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
    if params.pair_form == PAIR_BUFFERED_14_7:
        buffered_pairs(params, frame, out)
    elif params.cutoff > 0.0:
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
    rows = 8 if params.cutoff <= 0.0 else 1
    return np.empty((rows, (n_atoms + PAD - 1) // PAD * PAD), dtype=np.float64)


@njit(cache=True)
def delta_energy(params, frame, moving, moving_mask, new_moving_xyz):
    """E(after) - E(before) when the atoms `moving` go rigidly to `new_moving_xyz`.

    Parameters
    ----------
    params : EnergyParams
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
    cutoff = params.cutoff
    # With no cutoff, rows 0-6 are the fixed atoms' columns, row 7 `slot`;
    # with a cutoff only `slot`. slot[a] is the row in `moving` of a moving
    # atom a (and, with no cutoff, the column of a fixed one), stored as float.
    slot = work[work.shape[0] - 1]
    for r in range(m):
        slot[moving[r]] = r
    p = params
    buffered = p.pair_form == PAIR_BUFFERED_14_7
    if buffered:
        delta = delta_buffered_pairs(params, frame, moving, moving_mask, new_moving_xyz)
    else:
        delta = delta_exceptions(
            p.exc_qq, p.exc_sigma, p.exc_eps, p.exc_offsets, p.exc_partner, p.exc_id,
            frame, moving, moving_mask, new_moving_xyz,
        )  # fmt: skip
    if params.tor_atoms.shape[0] > 0:
        delta += delta_torsions(
            p.tor_atoms, p.tor_n, p.tor_phase, p.tor_k, p.tor_offsets, p.tor_ids,
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if params.cmap_atoms.shape[0] > 0:
        delta += delta_cmap(
            p.cmap_atoms, p.cmap_map, p.cmap_coeff, p.cmap_size, p.cmap_offsets, p.cmap_ids,
            frame, moving, moving_mask, new_moving_xyz, slot,
        )  # fmt: skip
    if buffered:
        pass  # every pair term is in delta_buffered_pairs
    elif cutoff > 0.0:
        delta += delta_pairs_cutoff(params, frame, moving, moving_mask, new_moving_xyz)
    else:
        lj, el = delta_pairs_all(
            p.half_sigma, p.sqrt_eps, p.charge, p.exc_offsets, p.exc_partner,
            frame, moving, moving_mask, new_moving_xyz, work,
        )  # fmt: skip
        delta += lj + params.coulomb * el
    return delta
