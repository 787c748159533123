"""Monte Carlo conformer sampling in torsion space.

- :class:`MonteCarlo`: Metropolis sampling at one temperature;
- :class:`ReplicaExchange`: parallel tempering over a temperature ladder;
- moves (:class:`SingleTorsion`, :class:`BackboneShear`, the :class:`Move` protocol);
- reporters (trajectory streaming, CSV log, progress) and checkpoints.
"""

from torsionkit.sampling.checkpoint import load_checkpoint, save_checkpoint
from torsionkit.sampling.montecarlo import BOLTZMANN, MonteCarlo, SamplingResult
from torsionkit.sampling.moves import BackboneShear, Move, MoveTable, SingleTorsion
from torsionkit.sampling.replica import ReplicaExchange
from torsionkit.sampling.reporters import Chunk, CSVLog, ProgressBar, Reporter, TrajectoryWriter

__all__ = [
    "BOLTZMANN",
    "BackboneShear",
    "CSVLog",
    "Chunk",
    "MonteCarlo",
    "Move",
    "MoveTable",
    "ProgressBar",
    "ReplicaExchange",
    "Reporter",
    "SamplingResult",
    "SingleTorsion",
    "TrajectoryWriter",
    "load_checkpoint",
    "save_checkpoint",
]
