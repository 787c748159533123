"""Minimisation in torsion space: the relaxed scan's relaxation with no torsion held.

Each frame is relaxed on its own by :func:`torsionkit.kernels.relax.relax_frames`
(a short simulated annealing, then a greedy pattern search down to
`min_step`), the same compiled loop that relaxes the points of a relaxed
:func:`torsionkit.scan`. Only the given torsions turn: bond lengths, angles
and ring conformations stay as they are. A frame never comes back higher than
it went in. Angles are degrees, energies kJ/mol.
"""

from __future__ import annotations

import numpy as np

from torsionkit.constants import MOLAR_GAS_CONSTANT
from torsionkit.kernels import relax as _relax

__all__ = ["minimise_torsions"]


def minimise_torsions(
    forcefield,
    xyz: np.ndarray,
    torsions,
    seeds: np.ndarray,
    *,
    n_sweeps: int = 2,
    temperature_hot: float = 300.0,
    temperature_cold: float = 10.0,
    step_hot: float = 20.0,
    step_cold: float = 5.0,
    greedy_step: float = 20.0,
    min_step: float = 1.0,
) -> np.ndarray:
    """Minimise every frame of `xyz` in place over `torsions`; returns the energies.

    Parameters
    ----------
    forcefield : torsionkit.ForceField
    xyz : ndarray of float64, shape (F, N, 3), C-contiguous
        Coordinates, nm; overwritten with the minimised ones.
    torsions : TorsionSet
        The torsions that turn (their moving sides).
    seeds : ndarray of uint64, shape (F,)
        One random stream per frame, so results do not depend on threads.
    n_sweeps : int
        Annealing sweeps (each tries every torsion once on average) from
        `temperature_hot` to `temperature_cold` (K), with steps from
        `step_hot` to `step_cold` (degrees).
    greedy_step, min_step : float
        First and last step of the greedy descent, degrees. The default last
        step, 1 degree, places each torsion to within a degree of its
        minimum: finer than conformer pruning needs (0.5 Angstrom).

    Returns
    -------
    ndarray of float64, shape (F,)
        Energies of the minimised frames (float64 coordinates), kJ/mol.
    """
    quartets = np.ascontiguousarray(torsions.quartets, dtype=np.int64).reshape(-1, 4)
    moving = np.ascontiguousarray(torsions.moving, dtype=np.int64)
    offsets = np.ascontiguousarray(torsions.offsets, dtype=np.int64)
    held_q = np.zeros((0, 4), dtype=np.int64)
    held_m = np.zeros(0, dtype=np.int64)
    held_o = np.zeros(1, dtype=np.int64)
    held_s = np.zeros(0, dtype=np.float64)
    held_v = np.zeros((xyz.shape[0], 0), dtype=np.float64)
    return _relax.relax_frames(
        forcefield.kernel_params(), xyz, quartets, moving, offsets,
        held_q, held_m, held_o, held_s, held_v, int(n_sweeps),
        MOLAR_GAS_CONSTANT * temperature_hot, MOLAR_GAS_CONSTANT * temperature_cold,
        np.deg2rad(step_hot), np.deg2rad(step_cold), np.deg2rad(greedy_step),
        np.deg2rad(min_step), np.ascontiguousarray(seeds, dtype=np.uint64),
    )  # fmt: skip
