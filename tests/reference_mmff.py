"""Plain-numpy reference of the MMFF94 terms a torsion move changes.

Written for clarity over speed, from the formulas of Halgren (1996) as
RDKit implements them, on an :class:`~torsionkit.forcefield.mmff.MMFFParameters`
and coordinates in nm; energies in kJ/mol:

- torsion: ``0.5 (V1 (1 + cos phi) + V2 (1 - cos 2 phi) + V3 (1 + cos 3 phi))``
  with cos phi from the normals of the planes i-j-k and j-k-l;
- van der Waals: buffered 14-7 over every pair i < j that is not 1-2 or 1-3;
- electrostatics: buffered Coulomb over the same pairs, 1-4 pairs x 0.75.

Pairs are enumerated in full (an n x n matrix of weights) rather than
through the parameter structure's pair lists, except that the excluded and
1-4 pairs mark the matrix.
"""

from __future__ import annotations

import numpy as np

__all__ = ["mmff_electrostatic", "mmff_terms", "mmff_torsion", "mmff_vdw"]


def mmff_torsion(params, xyz) -> float:
    """Torsion energy (kJ/mol) of one frame `xyz` (n_atoms, 3) in nm."""
    total = 0.0
    for (i, j, k, l), (v1, v2, v3) in zip(  # noqa: E741
        params.torsions, params.torsion_v, strict=True
    ):
        b1 = xyz[j] - xyz[i]
        b2 = xyz[k] - xyz[j]
        b3 = xyz[l] - xyz[k]
        n1 = np.cross(b1, b2)
        n2 = np.cross(b2, b3)
        cos_phi = np.dot(n1, n2) / (np.linalg.norm(n1) * np.linalg.norm(n2))
        cos_phi = min(1.0, max(-1.0, cos_phi))
        phi = np.arccos(cos_phi)  # the sign of phi does not enter cosines
        total += 0.5 * v1 * (1.0 + np.cos(phi))
        total += 0.5 * v2 * (1.0 - np.cos(2.0 * phi))
        total += 0.5 * v3 * (1.0 + np.cos(3.0 * phi))
    return float(total)


def _pair_weights(params):
    """Upper-triangle weights: vdW (1 or 0) and electrostatic (1, 0.75 or 0)."""
    n = params.n_atoms
    upper = np.triu(np.ones((n, n)), k=1)
    vdw = upper.copy()
    ele = upper.copy()
    for a, b in params.excluded:
        vdw[a, b] = 0.0
        ele[a, b] = 0.0
    for a, b in params.pairs14:
        ele[a, b] = params.scale14_electrostatic
    return vdw, ele


def _distances(xyz):
    diff = xyz[:, None, :] - xyz[None, :, :]
    return np.sqrt((diff**2).sum(axis=-1))


def mmff_vdw(params, xyz) -> float:
    """Buffered 14-7 energy (kJ/mol) of one frame in nm."""
    weight, _ = _pair_weights(params)
    r = _distances(xyz)
    t = params.type_index
    rstar = params.vdw_rstar[t[:, None], t[None, :]]
    eps = params.vdw_epsilon[t[:, None], t[None, :]]
    with np.errstate(divide="ignore", invalid="ignore"):
        e = (
            eps
            * (1.07 * rstar / (r + 0.07 * rstar)) ** 7
            * (1.12 * rstar**7 / (r**7 + 0.12 * rstar**7) - 2.0)
        )
    return float(np.sum(np.where(weight > 0, weight * e, 0.0)))


def mmff_electrostatic(params, xyz) -> float:
    """Buffered Coulomb energy (kJ/mol) of one frame in nm."""
    _, weight = _pair_weights(params)
    r = _distances(xyz)
    q = params.charges
    # back to MMFF's own units, to hold the structure's converted constants to the formula
    r_angstrom = 10.0 * r
    n = 1 if params.dielectric == "constant" else 2
    e_kcal = 332.0716 * np.outer(q, q) / (params.dielectric_constant * (r_angstrom + 0.05) ** n)
    return float(np.sum(np.where(weight > 0, weight * e_kcal, 0.0)) * 4.184)


def mmff_terms(params, xyz) -> dict[str, float]:
    """The three terms of one frame: ``{"torsion", "vdw", "electrostatic"}`` in kJ/mol."""
    xyz = np.asarray(xyz, dtype=np.float64)
    return {
        "torsion": mmff_torsion(params, xyz),
        "vdw": mmff_vdw(params, xyz),
        "electrostatic": mmff_electrostatic(params, xyz),
    }
