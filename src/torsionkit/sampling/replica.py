"""Replica exchange (parallel tempering) over a ladder of temperatures.

R replicas of the molecule each run Metropolis Monte Carlo at their own
temperature, in parallel threads (one compiled ``prange`` call per round).
After every round of `exchange_every` steps, neighbours on the ladder try to
swap conformations, accepted with probability
min(1, exp((1/kT_i - 1/kT_j)(E_i - E_j))); even pairs (0-1, 2-3, ...) try on
even rounds, odd pairs on odd rounds. Each temperature then samples its own
Boltzmann distribution, and the hot replicas carry the cold one over barriers.
The frames and energies reported are those of the lowest temperature.
"""

from __future__ import annotations

import math

import numpy as np

from torsionkit.errors import InputError
from torsionkit.sampling.montecarlo import MonteCarlo, _as_count

__all__ = ["ReplicaExchange"]


class ReplicaExchange(MonteCarlo):
    """Parallel tempering in torsion space.

    Parameters
    ----------
    mol : torsionkit.Molecule
    forcefield : torsionkit.ForceField, optional
        Default ``ForceField.steric(mol)``.
    temperatures : sequence of float
        Kelvin, at least two, sorted ascending here; frames are reported for
        the lowest.
    torsions, step, seed, moves
        As :class:`~torsionkit.sampling.montecarlo.MonteCarlo`.
    exchange_every : int, default 200
        Monte Carlo steps per replica between exchange attempts.

    Raises
    ------
    ValueError
        If fewer than two temperatures are given, or two are equal.

    Notes
    -----
    ``run`` takes the same arguments as ``MonteCarlo.run``; `n_steps` counts
    steps per replica. The result's ``exchange_acceptance`` (R - 1,) gives the
    accepted fraction of swaps between neighbours i and i + 1, and
    ``replica_energies`` (R, F) the energies at every temperature.
    """

    def __init__(
        self,
        mol,
        forcefield=None,
        temperatures=(300.0, 350.0, 400.0, 450.0),
        torsions=None,
        step: float = 30.0,
        seed=None,
        moves=None,
        exchange_every: int = 200,
    ):
        super().__init__(mol, forcefield, 300.0, torsions, step, seed, moves)
        temps = list(np.atleast_1d(np.asarray(temperatures, dtype=object)))
        if len(temps) < 2:
            raise InputError(f"temperatures must hold at least two values, got {len(temps)}")
        self._set_temperatures(temps)
        order = np.argsort(self.temperatures, kind="stable")
        self._set_temperatures(self.temperatures[order].tolist())
        if np.any(np.diff(self.temperatures) == 0):
            raise InputError(f"temperatures must differ, got {self.temperatures.tolist()}")
        self.exchange_every = _as_count(exchange_every, "exchange_every", minimum=1)

    @property
    def n_replicas(self) -> int:
        return self.temperatures.shape[0]

    def _chunk_steps(self, stride: int) -> int:
        # Replicas are swapped between compiled calls, so a call is one exchange round.
        return self.exchange_every

    def _exchange(self, xyz, energies, done, counts) -> None:
        round_index = done // self.exchange_every
        # One uniform per neighbour pair every round, used or not, so the
        # generator advances the same way whatever the outcome.
        uniforms = self.rng.random(self.n_replicas - 1)
        for i in range(round_index % 2, self.n_replicas - 1, 2):
            counts[0, i] += 1
            arg = (self.betas[i] - self.betas[i + 1]) * (energies[i] - energies[i + 1])
            if arg >= 0.0 or uniforms[i] < math.exp(arg):
                counts[1, i] += 1
                xyz[[i, i + 1]] = xyz[[i + 1, i]]
                energies[[i, i + 1]] = energies[[i + 1, i]]
