"""The one seed policy of torsionkit.

Every random function takes ``seed``:

- an ``int`` (>= 0): the same seed gives the same result, bit for bit;
- a :class:`numpy.random.SeedSequence` or :class:`numpy.random.Generator`:
  used as is (a Generator's state advances, as numpy's functions do);
- ``None``: fresh entropy from the operating system, as in numpy; the run is
  then not reproducible unless its state is saved (checkpoints save it).

Nothing touches numpy's global random state. Many independent tasks (chains,
batch tasks) get their streams from one ``SeedSequence(seed).spawn(n)``, by
task index, so no result depends on which worker ran it or when.
"""

from __future__ import annotations

import numbers

import numpy as np

from torsionkit._validation import describe
from torsionkit.errors import InputError, InputTypeError

__all__ = ["as_generator", "as_seed_sequence", "spawn_seeds"]


def as_seed_sequence(seed, name: str = "seed") -> np.random.SeedSequence:
    """The :class:`numpy.random.SeedSequence` behind `seed` (see the module's policy).

    A Generator gives a new SeedSequence drawn from its stream (advancing it).

    Raises
    ------
    InputTypeError
        If `seed` is not None, an int, a SeedSequence or a Generator.
    InputError
        If `seed` is a negative int.
    """
    if isinstance(seed, np.random.SeedSequence):
        return seed
    if isinstance(seed, np.random.Generator):
        return np.random.SeedSequence(seed.integers(0, 2**63, size=4, dtype=np.uint64).tolist())
    if seed is None:
        return np.random.SeedSequence()
    if isinstance(seed, bool) or not isinstance(seed, (numbers.Integral, np.integer)):
        raise InputTypeError(
            f"{name} must be an int >= 0, a numpy.random.Generator or None, got {describe(seed)}"
        )
    if seed < 0:
        raise InputError(f"{name} must be >= 0, got {int(seed)}")
    return np.random.SeedSequence(int(seed))


def as_generator(seed, name: str = "seed") -> np.random.Generator:
    """A :class:`numpy.random.Generator` for `seed` (a Generator is returned as is).

    Raises
    ------
    InputTypeError, InputError
        As :func:`as_seed_sequence`.
    """
    if isinstance(seed, np.random.Generator):
        return seed
    if isinstance(seed, (numbers.Integral, np.integer)) and not isinstance(seed, bool):
        if seed < 0:
            raise InputError(f"{name} must be >= 0, got {int(seed)}")
        # default_rng(int) is SeedSequence(int) under the hood: same streams.
        return np.random.default_rng(int(seed))
    return np.random.default_rng(as_seed_sequence(seed, name))


def spawn_seeds(seed, n: int, name: str = "seed") -> list[np.random.SeedSequence]:
    """`n` independent child seeds of `seed`, by index: task ``i`` always gets child ``i``.

    Raises
    ------
    InputTypeError, InputError
        As :func:`as_seed_sequence`.
    """
    return as_seed_sequence(seed, name).spawn(int(n))
