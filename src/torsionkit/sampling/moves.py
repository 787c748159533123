"""Monte Carlo moves in torsion space, and the small protocol for writing one.

A move turns one or more torsions together by one random angle θ, drawn
uniformly in [-step, step]. The proposal is symmetric (θ and -θ are equally
likely and undo each other), so the Metropolis test alone gives detailed
balance and the sampled density is exp(-E / kT) over the torsion angles.

The protocol
------------
A move is any object with a ``weight`` (float > 0, its share of the steps
relative to the other moves), a ``step`` (half-width in degrees, or None for
the sampler's) and a method ``build(mol, torsions) -> MoveTable``, where
`torsions` is the sampler's TorsionSet. A :class:`MoveTable` lists
*elementary moves*, each a tuple of components ``(t, c)``: turn torsion
``table.torsions[t]`` by ``c * θ``. The move's weight is shared equally
among its elementary moves. Everything else (the compiled loop, energies,
Metropolis, counts) is the sampler's. A new move is a few lines::

    class ChiFlip:
        weight, step = 0.2, 60.0
        def build(self, mol, torsions):
            chi = mol.named_torsions("chi1")
            return MoveTable(chi, [((t, 1.0),) for t in range(len(chi))], "chi1")
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from torsionkit.errors import InputError, InputTypeError
from torsionkit.topology import TorsionSet

__all__ = ["BackboneShear", "Move", "MoveTable", "SingleTorsion", "as_moves"]


@dataclass(frozen=True)
class MoveTable:
    """The elementary moves one :class:`Move` contributes.

    Attributes
    ----------
    torsions : TorsionSet
        The torsions the moves turn (their quartets, moving atoms and signs).
    components : list of tuple of (int, float)
        One entry per elementary move: ``(t, c)`` pairs, turn torsion ``t``
        of `torsions` by ``c θ``, applied in order.
    name : str
        A short name for reports.
    """

    torsions: Any
    components: list
    name: str


@runtime_checkable
class Move(Protocol):
    """What the sampler needs of a move: a weight, a step, and a table of elementary moves."""

    weight: float
    step: float | None

    def build(self, mol, torsions) -> MoveTable:
        """Elementary moves for `mol`, given the sampler's `torsions` (TorsionSet)."""
        ...


class SingleTorsion:
    """Turn one torsion, chosen uniformly, by θ.

    Parameters
    ----------
    weight : float, default 1.0
        Share of the steps, relative to the other moves.
    step : float, optional
        Half-width of θ in degrees; None takes the sampler's step.
    torsions : TorsionSet, optional
        The torsions to turn; None takes the sampler's.
    """

    def __init__(self, weight: float = 1.0, step: float | None = None, torsions=None):
        self.weight = weight
        self.step = step
        self.torsions = torsions

    def build(self, mol, torsions) -> MoveTable:
        chosen = torsions if self.torsions is None else self.torsions
        return MoveTable(chosen, [((t, 1.0),) for t in range(len(chosen))], "single")

    def __repr__(self) -> str:
        return f"SingleTorsion(weight={self.weight}, step={self.step})"


class BackboneShear:
    """Turn phi of residue i by +θ and psi of residue i-1 by -θ together.

    The two turns nearly cancel far from the pair, so the chain beyond moves
    little: a local backbone move (a "shear") that single-torsion moves of a
    long chain rarely get accepted for.

    Parameters
    ----------
    weight : float, default 1.0
        Share of the steps, relative to the other moves.
    step : float, optional
        Half-width of θ in degrees; None takes the sampler's step.

    Raises
    ------
    ValueError
        From ``build``, if the molecule has no residue pair with both a psi
        and the next residue's phi.
    """

    def __init__(self, weight: float = 1.0, step: float | None = None):
        self.weight = weight
        self.step = step

    def build(self, mol, torsions) -> MoveTable:
        phi = _named(mol, "phi")
        psi = _named(mol, "psi")
        n_psi = len(psi)
        # psi(i-1) = N(i-1) CA(i-1) C(i-1) N(i); phi(i) = C(i-1) N(i) CA(i) C(i): they
        # share the carbonyl C(i-1) and N(i).
        by_carbonyl = {int(q[2]): p for p, q in enumerate(psi.quartets)}
        components = []
        for f, q in enumerate(phi.quartets):
            p = by_carbonyl.get(int(q[0]))
            if p is not None and int(psi.quartets[p][3]) == int(q[1]):
                components.append(((n_psi + f, 1.0), (p, -1.0)))
        if not components:
            raise InputError(
                "BackboneShear needs a residue with phi whose previous residue has psi; "
                "this molecule has none"
            )
        return MoveTable(TorsionSet.concatenate([psi, phi]), components, "shear")

    def __repr__(self) -> str:
        return f"BackboneShear(weight={self.weight}, step={self.step})"


def _named(mol, name):
    return mol.named_torsions(name, move="smaller")


def as_moves(moves) -> list:
    """Check a move, or a list of moves; returns a list.

    Raises
    ------
    TypeError
        If an entry lacks ``weight``, ``step`` or ``build``.
    ValueError
        If a weight is not positive and finite, or a step not in (0, 180].
    """
    if moves is None:
        return [SingleTorsion()]
    if isinstance(moves, Move):
        moves = [moves]
    moves = list(moves)
    if not moves:
        raise InputError("moves must hold at least one move, got an empty list")
    for n, move in enumerate(moves):
        if not isinstance(move, Move):
            raise InputTypeError(
                f"moves[{n}] must have weight, step and build(mol, torsions), got {move!r}"
            )
        weight = move.weight
        if not (isinstance(weight, (int, float)) and np.isfinite(weight) and weight > 0):
            raise InputError(f"moves[{n}].weight must be a positive number, got {weight!r}")
        if move.step is not None and not (0 < move.step <= 180):
            raise InputError(f"moves[{n}].step must be in (0, 180] degrees, got {move.step!r}")
    return moves
