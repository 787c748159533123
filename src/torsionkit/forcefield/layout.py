"""The force field's layout for the kernels: physical arrays in, ``EnergyParams`` out.

The energy kernels take one named tuple,
:class:`torsionkit.kernels.energy.params.EnergyParams` (its members are
documented there). `energy_params` builds it from a force field's physical
arrays (nm, kJ/mol, degrees, e), adding what only the kernels need: half
sigmas and square-root epsilons for the combining rules, the Coulomb constant
folded into the exception charge products, per-atom rows of the exception
graph, torsion and CMAP terms, the CMAP bicubic coefficients and the
reaction-field constants. Inputs are taken as already validated
(:class:`~torsionkit.forcefield.forcefield.ForceField` checks them).
"""

from __future__ import annotations

import numpy as np

from torsionkit.forcefield.cmap import cmap_coefficients
from torsionkit.kernels.energy.params import PAIR_BUFFERED_14_7, PAIR_LJ_COULOMB, EnergyParams

__all__ = [
    "PAIR_BUFFERED_14_7",
    "PAIR_LJ_COULOMB",
    "EnergyParams",
    "energy_params",
    "term_rows",
]


def term_rows(n_atoms: int, members: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows atom -> term ids of a (K, w) array of atom indices; each atom once per term.

    Returns (offsets (n_atoms + 1,), ids), int64: the terms of atom a are
    ``ids[offsets[a]:offsets[a + 1]]``, ascending.
    """
    k, width = members.shape
    atoms = members.reshape(-1)
    ids = np.repeat(np.arange(k, dtype=np.int64), width)
    order = np.lexsort((ids, atoms))
    atoms, ids = atoms[order], ids[order]
    keep = np.ones(atoms.shape[0], dtype=bool)
    if atoms.shape[0]:
        keep[1:] = (atoms[1:] != atoms[:-1]) | (ids[1:] != ids[:-1])
    atoms, ids = atoms[keep], ids[keep]
    offsets = np.zeros(n_atoms + 1, dtype=np.int64)
    np.add.at(offsets, atoms + 1, 1)
    return np.cumsum(offsets), np.ascontiguousarray(ids)


def _exception_rows(n_atoms, pairs):
    """(offsets, partner, id) of the exception graph, both directions, partners sorted."""
    both = np.concatenate([pairs, pairs[:, ::-1]])
    ids = np.concatenate([np.arange(pairs.shape[0])] * 2).astype(np.int64)
    order = np.lexsort((both[:, 1], both[:, 0]))
    offsets = np.zeros(n_atoms + 1, dtype=np.int64)
    np.add.at(offsets, both[:, 0] + 1, 1)
    partner = np.ascontiguousarray(both[order, 1])
    return np.cumsum(offsets), partner, np.ascontiguousarray(ids[order])


def energy_params(
    *,
    sigma: np.ndarray,
    epsilon: np.ndarray,
    charge: np.ndarray,
    exceptions: np.ndarray,
    exception_charge_prod: np.ndarray,
    exception_sigma: np.ndarray,
    exception_epsilon: np.ndarray,
    torsions: np.ndarray,
    torsion_periodicity: np.ndarray,
    torsion_phase: np.ndarray,
    torsion_k: np.ndarray,
    cmap_atoms: np.ndarray,
    cmap_map: np.ndarray,
    cmap_maps: list,
    coulomb: float,
    cutoff: float | None = None,
    switch_distance: float | None = None,
    reaction_field_dielectric: float = 78.3,
    pair_form: int = PAIR_LJ_COULOMB,
    vdw_type: np.ndarray | None = None,
    vdw_rstar: np.ndarray | None = None,
    vdw_eps: np.ndarray | None = None,
    elec_buffer: float = 0.0,
    elec_power: int = 1,
) -> EnergyParams:
    """The kernels' `EnergyParams` of a force field given by its physical arrays.

    Parameters
    ----------
    sigma, epsilon, charge : float64 (N,)
        Lennard-Jones sigma (nm) and epsilon (kJ/mol), Lorentz-Berthelot
        combined; charges (e).
    exceptions : int64 (E, 2)
        Pairs taken out of the ordinary sum, a < b in each row, no pair twice.
    exception_charge_prod, exception_sigma, exception_epsilon : float64 (E,)
        Their charge product (e^2), sigma (nm) and epsilon (kJ/mol); all 0 is
        a pure exclusion.
    torsions : int64 (T, 4)
        Periodic torsion terms ``k (1 + cos(n phi - phase))``; terms of one
        quartet consecutive (the kernels then measure it once).
    torsion_periodicity, torsion_phase, torsion_k : float64 (T,)
        n, phase (degrees) and k (kJ/mol).
    cmap_atoms : int64 (C, 8)
        CMAP terms: phi atoms then psi atoms.
    cmap_map : int64 (C,)
        The map of each term, an index into `cmap_maps`.
    cmap_maps : list of float64 (G, G)
        Energy grids (kJ/mol) in OpenMM's convention.
    coulomb : float
        Coulomb's constant, kJ nm / (mol e^2).
    cutoff : float, optional
        Nonbonded cutoff (nm), reaction-field Coulomb beyond it; None: every pair.
    switch_distance : float, optional
        Start of LJ switching (nm), with a cutoff only.
    reaction_field_dielectric : float
        Dielectric beyond the cutoff.
    pair_form : int
        ``PAIR_LJ_COULOMB`` (default), or ``PAIR_BUFFERED_14_7`` for MMFF94's
        buffered 14-7 vdW and buffered Coulomb. With the latter, `sigma` and
        `epsilon` are unused (give zeros), `coulomb` is MMFF's electrostatic
        constant over the dielectric constant in kJ nm^n / (mol e^2), the
        exceptions are the excluded pairs (all-zero parameters) and the 1-4
        pairs with charge product 0.75 q_i q_j, sigma R*_ij (nm) and epsilon
        eps_ij (kJ/mol), and `cutoff` must be None.
    vdw_type : int64 (N,), optional
        Buffered 14-7 only: each atom's index into the tables.
    vdw_rstar, vdw_eps : float64 (K, K), optional
        Buffered 14-7 only: R* (nm) and epsilon (kJ/mol) of each pair of
        types, symmetric (MMFF's combination rules, RDKit's scaled values).
    elec_buffer : float
        Buffered 14-7 only: delta (nm) of the Coulomb term 1 / (R + delta)^n.
    elec_power : int
        Buffered 14-7 only: n, 1 (constant dielectric) or 2 (distance-dependent).

    Returns
    -------
    EnergyParams
        Contiguous arrays.
    """
    n = sigma.shape[0]
    pairs = np.ascontiguousarray(exceptions, dtype=np.int64).reshape(-1, 2)
    exc_offsets, exc_partner, exc_id = _exception_rows(n, pairs)
    tor_atoms = np.ascontiguousarray(torsions, dtype=np.int64).reshape(-1, 4)
    cmap_atoms = np.ascontiguousarray(cmap_atoms, dtype=np.int64).reshape(-1, 8)
    tor_offsets, tor_ids = term_rows(n, tor_atoms)
    cmap_offsets, cmap_ids = term_rows(n, cmap_atoms)
    coeff, sizes = cmap_coefficients(cmap_maps)
    if cutoff is None:
        cut = switch = krf = crf = 0.0
    else:
        cut = float(cutoff)
        switch = cut if switch_distance is None else float(switch_distance)
        eps = float(reaction_field_dielectric)
        krf = (eps - 1.0) / (2.0 * eps + 1.0) / cut**3
        crf = 3.0 * eps / (2.0 * eps + 1.0) / cut

    def f64(a):
        return np.ascontiguousarray(a, dtype=np.float64)

    if pair_form == PAIR_BUFFERED_14_7:
        vdw_type = np.ascontiguousarray(vdw_type, dtype=np.int64).reshape(n)
        vdw_rstar, vdw_eps = f64(vdw_rstar), f64(vdw_eps)
    elif pair_form == PAIR_LJ_COULOMB:
        vdw_type = np.zeros(n, dtype=np.int64)
        vdw_rstar = vdw_eps = np.zeros((1, 1))
        elec_buffer, elec_power = 0.0, 1
    else:
        raise ValueError(f"unknown pair_form {pair_form!r}")

    return EnergyParams(
        half_sigma=f64(sigma / 2.0),
        sqrt_eps=f64(np.sqrt(epsilon)),
        charge=f64(charge),
        exc_pairs=pairs,
        exc_qq=f64(coulomb * np.asarray(exception_charge_prod, dtype=np.float64)),
        exc_sigma=f64(exception_sigma),
        exc_eps=f64(exception_epsilon),
        exc_offsets=exc_offsets,
        exc_partner=exc_partner,
        exc_id=exc_id,
        tor_atoms=tor_atoms,
        tor_n=f64(torsion_periodicity),
        tor_phase=f64(np.deg2rad(torsion_phase)),
        tor_k=f64(torsion_k),
        tor_offsets=tor_offsets,
        tor_ids=tor_ids,
        cmap_atoms=cmap_atoms,
        cmap_map=np.ascontiguousarray(cmap_map, dtype=np.int64).reshape(-1),
        cmap_coeff=coeff,
        cmap_size=sizes,
        cmap_offsets=cmap_offsets,
        cmap_ids=cmap_ids,
        coulomb=float(coulomb),
        cutoff=float(cut),
        switch=float(switch),
        krf=float(krf),
        crf=float(crf),
        pair_form=int(pair_form),
        vdw_type=vdw_type,
        vdw_rstar=vdw_rstar,
        vdw_eps=vdw_eps,
        elec_buffer=float(elec_buffer),
        elec_power=int(elec_power),
    )
