"""Backbone and side-chain torsions by name, as mdtraj defines them."""

from __future__ import annotations

import mdtraj as md
import numpy as np

from torsionkit.errors import InputError

__all__ = ["NAMED_TORSIONS", "find_named_torsions"]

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
