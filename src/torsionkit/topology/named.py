"""Backbone and side-chain torsions by name, as mdtraj defines them."""

from __future__ import annotations

import mdtraj as md
import numpy as np

from torsionkit.errors import InputError

__all__ = ["NAMED_TORSIONS", "chain_id", "chain_label", "find_named_torsions", "named_labels"]

#: Names of the torsions mdtraj finds (``mdtraj.compute_<name>``).
NAMED_TORSIONS = ("phi", "psi", "omega", "chi1", "chi2", "chi3", "chi4", "chi5")


def find_named_torsions(traj: md.Trajectory, name: str) -> np.ndarray:
    """Quartets of the torsions called `name` in `traj`'s topology, shape (n, 4), int64.

    Raises
    ------
    InputError
        If `name` is not one of :data:`NAMED_TORSIONS`.
    """
    if name not in NAMED_TORSIONS:
        raise InputError(f"name must be one of {', '.join(NAMED_TORSIONS)}; got {name!r}")
    found, _ = getattr(md, f"compute_{name}")(traj[:1], periodic=False)
    return np.asarray(found, dtype=np.int64).reshape(-1, 4)


def chain_id(atom: md.core.topology.Atom) -> str:
    """The chain ID of an atom's chain as the file gave it (A, B, ...), upper case.

    A chain without one (mdtraj before 1.9.8, or a topology built in code) is
    lettered by its index: A to Z, then AA, AB, ...
    """
    chain = atom.residue.chain
    given = getattr(chain, "chain_id", None)
    if given:
        return str(given).upper()
    letters, n = "", chain.index + 1
    while n:
        n, last = divmod(n - 1, 26)
        letters = chr(ord("A") + last) + letters
    return letters


def chain_label(name: str, atom: md.core.topology.Atom) -> str:
    """``"<name>:<chain>:<residue>"`` of an atom's residue (``phi:B:ALA2``), for ``--named``."""
    return f"{name}:{chain_id(atom)}:{atom.residue}"


def named_labels(topology: md.Topology, name: str, quartets) -> list[str]:
    """Labels of named torsions: ``"<name>:<residue>"``, the residue of atom k (``phi:ALA2``).

    Where chains repeat labels (numbered alike), every label names its chain
    as well (``phi:A:ALA2``, ``phi:B:ALA2``), the form ``torsionkit scan
    --named`` takes. Labels that repeat within one chain (an insertion code,
    which mdtraj drops) are left as they are.
    """
    atoms = [topology.atom(int(q[2])) for q in quartets]
    plain = [f"{name}:{atom.residue}" for atom in atoms]
    chains = {label: set() for label in plain}
    for label, atom in zip(plain, atoms, strict=True):
        chains[label].add(atom.residue.chain.index)
    if all(len(c) == 1 for c in chains.values()):
        return plain
    return [chain_label(name, atom) for atom in atoms]
