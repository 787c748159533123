"""The force field as the energy kernels take it: one named tuple of arrays and scalars.

Every energy kernel takes the force field as one argument, ``params``, an
`EnergyParams` (built by :mod:`torsionkit.forcefield.layout`, returned by
``ForceField.kernel_params()``). Numba compiles a typed named tuple like a
plain tuple (a member is read by name at no cost, and the on-disk cache keys
on the class by its import path), so the names cost nothing. Members (N atoms,
E exceptions, T torsion terms, C CMAP terms)::

    half_sigma   (N,)   sigma_i / 2, so sigma_ij = h_i + h_j (Lorentz)
    sqrt_eps     (N,)   sqrt(epsilon_i), so eps_ij = s_i s_j (Berthelot)
    charge       (N,)   e; Coulomb energy is coulomb * q_i q_j / r
    exc_pairs    (E, 2) pairs taken out of the ordinary pair sum (a < b)
    exc_qq       (E,)   coulomb * chargeProd of the exception
    exc_sigma    (E,)
    exc_eps      (E,)   epsilon of the exception (0 for a pure exclusion)
    exc_offsets  (N+1,) per-atom rows of the exception graph, both ways:
    exc_partner         partners of atom a are exc_partner[exc_offsets[a]:
    exc_id              exc_offsets[a+1]] (sorted), exception ids in exc_id
    tor_atoms    (T, 4)
    tor_n        (T,)   periodicity (float)
    tor_phase    (T,)   radians
    tor_k        (T,)   kJ/mol; E = k (1 + cos(n phi - phase))
    tor_offsets  (N+1,) per-atom rows of torsion term ids
    tor_ids
    cmap_atoms   (C, 8) two quartets: phi atoms then psi atoms
    cmap_map     (C,)   which map
    cmap_coeff   (n_maps, G, G, 16) bicubic coefficients per patch, c[4 i + j]
    cmap_size    (n_maps,) grid size of each map (<= G)
    cmap_offsets (N+1,) per-atom rows of CMAP term ids
    cmap_ids
    coulomb      float  kJ nm / (mol e^2), OpenMM's ONE_4PI_EPS0
    cutoff       float  nm; 0 means no cutoff (every pair, plain Coulomb)
    switch       float  nm; LJ switching starts here (== cutoff: no switching)
    krf          float  reaction-field k (nm^-3), used only with a cutoff
    crf          float  reaction-field c (nm^-1), used only with a cutoff
    pair_form    int    the formula of the pair terms: `PAIR_LJ_COULOMB` or `PAIR_BUFFERED_14_7`
    vdw_type     (N,)   int64, each atom's row and column in the tables below
    vdw_rstar    (K, K) nm, R* of each pair of vdW types (buffered 14-7 only)
    vdw_eps      (K, K) kJ/mol, epsilon of each pair of vdW types (buffered 14-7 only)
    elec_buffer  float  nm, delta of buffered Coulomb (0.005, MMFF's 0.05 A)
    elec_power   int    n of buffered Coulomb: 1 (constant dielectric) or 2 (distance)

Pair terms are those of OpenMM's ``NonbondedForce``: with no cutoff, every
pair not in an exception interacts by LJ and plain Coulomb; with a cutoff
(``CutoffNonPeriodic``), pairs closer than the cutoff interact by LJ
(optionally switched) and reaction-field Coulomb ``q_i q_j (1/r + krf r^2 -
crf)``. Exceptions (excluded pairs and scaled 1-4 pairs) are summed apart,
with their own charge product, sigma and epsilon, plain Coulomb and no cutoff,
as OpenMM does.

With ``pair_form == PAIR_BUFFERED_14_7`` (MMFF94,
:mod:`torsionkit.kernels.energy.buffered`) the ordinary pairs are buffered
14-7 vdW with R* and epsilon of their two atoms' types (`vdw_type`,
`vdw_rstar`, `vdw_eps`; half_sigma and sqrt_eps unused) and buffered Coulomb
``coulomb q_i q_j / (r + elec_buffer)^elec_power``; exceptions have the same
forms, with R* in `exc_sigma` and epsilon in `exc_eps`; there is no cutoff.
With LJ the tables are (1, 1) zeros. Another pair form would be an addition
the same way: a new `pair_form` code and members appended at the end, read
by that form's kernels and ignored by the others (nothing reads a member by
position).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

__all__ = ["PAIR_BUFFERED_14_7", "PAIR_LJ_COULOMB", "EnergyParams"]

#: `EnergyParams.pair_form` of Lennard-Jones 12-6 (Lorentz-Berthelot) and Coulomb pairs.
PAIR_LJ_COULOMB = 0

#: `EnergyParams.pair_form` of MMFF94's buffered 14-7 vdW and buffered Coulomb pairs.
PAIR_BUFFERED_14_7 = 1


class EnergyParams(NamedTuple):
    """The force field's arrays and scalars, as every energy kernel takes them (see the module)."""

    half_sigma: np.ndarray
    sqrt_eps: np.ndarray
    charge: np.ndarray
    exc_pairs: np.ndarray
    exc_qq: np.ndarray
    exc_sigma: np.ndarray
    exc_eps: np.ndarray
    exc_offsets: np.ndarray
    exc_partner: np.ndarray
    exc_id: np.ndarray
    tor_atoms: np.ndarray
    tor_n: np.ndarray
    tor_phase: np.ndarray
    tor_k: np.ndarray
    tor_offsets: np.ndarray
    tor_ids: np.ndarray
    cmap_atoms: np.ndarray
    cmap_map: np.ndarray
    cmap_coeff: np.ndarray
    cmap_size: np.ndarray
    cmap_offsets: np.ndarray
    cmap_ids: np.ndarray
    coulomb: float
    cutoff: float
    switch: float
    krf: float
    crf: float
    pair_form: int
    vdw_type: np.ndarray
    vdw_rstar: np.ndarray
    vdw_eps: np.ndarray
    elec_buffer: float
    elec_power: int
