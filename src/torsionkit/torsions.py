"""Set and rotate dihedrals on every frame of a trajectory.

The moving atoms of a torsion come from a :class:`~torsionkit.topology.Molecule`,
built once: pass ``molecule=`` to reuse yours, or let these functions build
one per topology and keep it (a later call with the same Topology object
reuses it, and the moving side of each quartet found once). After that a call
validates its arguments, looks the torsion up and runs one compiled kernel:
a few microseconds for one frame. With ``inplace=True`` the coordinates are
changed in place (``traj.xyz``) and no new Trajectory is built.

Only the moving side changes: the fixed atoms keep their coordinates bit for
bit, and every bond length and angle is kept (to float32 rounding of the
moved atoms).
"""

from __future__ import annotations

import math
import weakref

import mdtraj as md
import numpy as np

from torsionkit._validation import as_finite_scalar, describe
from torsionkit.errors import InputError, InputTypeError
from torsionkit.geometry import with_coordinates
from torsionkit.kernels import dihedral as _dihedral
from torsionkit.topology import Molecule, TorsionSet

__all__ = ["molecule_of", "rotate_dihedral", "rotate_dihedrals", "set_dihedral", "set_dihedrals"]

# id(topology) -> (weak reference to it, n_atoms, n_bonds, Molecule). A weak
# reference, so a cached Molecule never keeps a dropped Topology alive.
_MOLECULES: dict[int, tuple] = {}


def molecule_of(traj: md.Trajectory) -> Molecule:
    """The cached Molecule of `traj`'s topology, built (from frame 0) on first use.

    The cache is keyed on the Topology object; it is rebuilt if that object's
    atom or bond count changed. Slicing a Trajectory (``traj[0]``) copies the
    topology, so pass ``molecule=`` to share one Molecule between slices.

    Raises
    ------
    TypeError, ValueError
        As :meth:`Molecule.from_trajectory`.
    """
    if not isinstance(traj, md.Trajectory):
        raise InputTypeError(f"traj must be an mdtraj.Trajectory, got {describe(traj)}")
    top = traj.topology
    key = id(top)
    entry = _MOLECULES.get(key)
    if entry is not None:
        ref, n_atoms, n_bonds, mol = entry
        if ref() is top and top.n_atoms == n_atoms and top.n_bonds == n_bonds:
            return mol
    mol = Molecule.from_trajectory(traj)

    def _forget(dead, key=key):
        current = _MOLECULES.get(key)
        if current is not None and current[0] is dead:
            del _MOLECULES[key]

    _MOLECULES[key] = (weakref.ref(top, _forget), top.n_atoms, top.n_bonds, mol)
    return mol


def _coordinates(traj, molecule, inplace: bool):
    """(frames array to write into, Trajectory or None, whether a single (N, 3) frame)."""
    if isinstance(traj, md.Trajectory):
        xyz = traj.xyz
        if molecule is None:
            molecule = molecule_of(traj)
        single = False
    elif isinstance(traj, np.ndarray) and molecule is not None:
        if traj.ndim not in (2, 3) or traj.shape[-1] != 3 or traj.dtype.kind != "f":
            raise InputError(
                f"traj must be an mdtraj.Trajectory or a float array of shape (n_atoms, 3) "
                f"or (n_frames, n_atoms, 3), got {describe(traj)}"
            )
        single = traj.ndim == 2
        xyz = traj[None] if single else traj
        if inplace and not xyz.flags.c_contiguous:
            raise InputError("traj must be C-contiguous to be changed in place")
    else:
        raise InputTypeError(
            "traj must be an mdtraj.Trajectory (or a coordinate array with molecule=), "
            f"got {describe(traj)}"
        )
    if not isinstance(molecule, Molecule):
        raise InputTypeError(f"molecule must be a torsionkit.Molecule, got {describe(molecule)}")
    if xyz.shape[1] != molecule.n_atoms:
        raise InputError(
            f"traj has {xyz.shape[1]} atoms but molecule has {molecule.n_atoms}: "
            "they are not the same system"
        )
    if xyz.dtype not in (np.float32, np.float64):
        xyz = xyz.astype(np.float64)
    if not inplace:
        xyz = np.array(xyz, order="C", copy=True)
    # Coordinates are not scanned for NaN on every call (that would cost more
    # than the move): a frame whose quartet is not finite is left unchanged.
    return xyz, (traj if isinstance(traj, md.Trajectory) else None), single, molecule


def _torsion_set(molecule: Molecule, torsions, move: str, one: bool) -> TorsionSet:
    if isinstance(torsions, TorsionSet):
        if torsions.max_atom >= molecule.n_atoms:
            raise InputError(
                f"the TorsionSet refers to atom {torsions.max_atom}, beyond this molecule's "
                f"{molecule.n_atoms} atoms"
            )
        ts = torsions
    elif one:
        ts = molecule.torsion(torsions, move)
    else:
        ts = molecule.torsions(torsions, move)
    if one and len(ts) != 1:
        raise InputError(f"quartet must be one torsion (i, j, k, l), got {len(ts)}")
    return ts


def _values(angles, n_frames: int, n_torsions: int, name: str) -> np.ndarray:
    """Radians, shape (n_frames, n_torsions), from a scalar, (T,), (F,) or (F, T)."""
    if isinstance(angles, float) and math.isfinite(angles):
        # the common case, kept cheap: it is a good part of a one-frame call
        out = np.empty((n_frames, n_torsions))
        out.fill(math.radians(angles))
        return out
    if np.ndim(angles) == 0:
        return np.full((n_frames, n_torsions), np.deg2rad(as_finite_scalar(angles, name)))
    values = np.asarray(angles)
    if values.dtype.kind not in "fiu":
        raise InputTypeError(f"{name} must hold real numbers, got {describe(values)}")
    values = values.astype(np.float64)
    if values.shape == (n_torsions,):
        values = np.broadcast_to(values, (n_frames, n_torsions))
    elif values.shape == (n_frames,) and n_torsions == 1:
        values = values[:, None]
    elif values.shape != (n_frames, n_torsions):
        raise InputError(
            f"{name} must be a number, one value per torsion ({n_torsions},) or per frame "
            f"and torsion ({n_frames}, {n_torsions}); got shape {values.shape}"
        )
    if not np.isfinite(values).all():
        raise InputError(f"{name} must be finite, got {values[~np.isfinite(values)][0]}")
    return np.ascontiguousarray(np.deg2rad(values))


def _apply(traj, torsions, angles, relative, move, inplace, molecule, one, name):
    xyz, source, single, molecule = _coordinates(traj, molecule, inplace)
    ts = _torsion_set(molecule, torsions, move, one)
    n_frames = xyz.shape[0]
    values = _values(angles, n_frames, len(ts), name)
    if n_frames == 1:
        _dihedral.torsion_moves(
            xyz[0], ts.quartets, ts.moving, ts.offsets, ts.signs, values[0], relative
        )
    elif n_frames:
        _dihedral.torsion_moves_frames(
            xyz, ts.quartets, ts.moving, ts.offsets, ts.signs, values, relative
        )
    if source is not None:
        return source if inplace else with_coordinates(source, xyz)
    if inplace:
        return traj
    return xyz[0] if single else xyz


_PARAMS = """traj : mdtraj.Trajectory, or ndarray (n_frames, n_atoms, 3) or (n_atoms, 3)
        Every frame is changed. Arrays (float32 or float64) need `molecule`.
    move : {"last", "smaller"}
        Which side turns: atom l's (default, as RDKit and PyMOL) or the one
        with fewer atoms. Ignored for a TorsionSet, which carries its sides.
    inplace : bool
        Change `traj` itself (its ``xyz``) and return it, instead of a copy.
    molecule : Molecule, optional
        The bond graph to use; default: built once per topology and cached."""

_RAISES = """Raises
    ------
    TypeError
        If `traj`, `molecule` or an index or angle has the wrong type.
    ValueError
        If an atom index is out of range or repeated, i-j, j-k or k-l is not
        a bond, j-k lies on a ring, the dihedral is undefined (collinear
        atoms), the angles have the wrong shape or are not finite, `traj`
        and `molecule` differ in atom count, or, when the Molecule is built
        here, its frame 0 shows a molecule broken across a periodic box (a
        bond far too long, or inferred-bond atoms bonded only through a
        periodic image; later frames are not checked: make molecules whole
        first). Messages name the atoms by index, name and residue."""


def set_dihedral(traj, quartet, angle, move="last", inplace=False, molecule=None):
    """Set the dihedral i-j-k-l to `angle` in every frame.

    Parameters
    ----------
    quartet : sequence of 4 int, or a TorsionSet of one torsion
        Zero-based atoms (i, j, k, l); the axis is the bond j-k.
    angle : float or array_like, shape (n_frames,)
        Target in degrees (any finite value; reported back in (-180, 180]).
    {params}

    Returns
    -------
    mdtraj.Trajectory or ndarray
        A new one (or `traj` itself with ``inplace=True``); the fixed side is
        unchanged bit for bit. A frame in which the dihedral is undefined is
        left as it was.

    {raises}

    Examples
    --------
    >>> out = tk.set_dihedral(traj, (4, 6, 8, 14), -60.0)  # doctest: +SKIP
    """
    return _apply(traj, quartet, angle, False, move, inplace, molecule, True, "angle")


def rotate_dihedral(traj, quartet, angle, move="last", inplace=False, molecule=None):
    """Turn the dihedral i-j-k-l by `angle` degrees (added to its value) in every frame.

    Parameters
    ----------
    quartet : sequence of 4 int, or a TorsionSet of one torsion
    angle : float or array_like, shape (n_frames,)
        Change in degrees.
    {params}

    Returns
    -------
    mdtraj.Trajectory or ndarray
        As :func:`set_dihedral`.

    {raises}
    """
    return _apply(traj, quartet, angle, True, move, inplace, molecule, True, "angle")


def set_dihedrals(traj, torsions, angles, move="last", inplace=False, molecule=None):
    """Set many dihedrals in every frame, one after another in the given order.

    Parameters
    ----------
    torsions : array_like of int, shape (T, 4), or TorsionSet
    angles : float or array_like, shape (T,) or (n_frames, T)
        Targets in degrees: one for all, one per torsion, or per frame and torsion.
    {params}

    Returns
    -------
    mdtraj.Trajectory or ndarray
        As :func:`set_dihedral`. Torsions are set in order; a later torsion
        whose moving side holds some but not all atoms of an earlier quartet
        changes that earlier dihedral again (with ``move="last"`` along a
        chain, ordered from one end, this does not happen).

    {raises}
    """
    return _apply(traj, torsions, angles, False, move, inplace, molecule, False, "angles")


def rotate_dihedrals(traj, torsions, angles, move="last", inplace=False, molecule=None):
    """Turn many dihedrals by `angles` degrees in every frame, in order.

    Parameters
    ----------
    torsions : array_like of int, shape (T, 4), or TorsionSet
    angles : float or array_like, shape (T,) or (n_frames, T)
        Changes in degrees.
    {params}

    Returns
    -------
    mdtraj.Trajectory or ndarray

    {raises}
    """
    return _apply(traj, torsions, angles, True, move, inplace, molecule, False, "angles")


for _f in (set_dihedral, rotate_dihedral, set_dihedrals, rotate_dihedrals):
    _f.__doc__ = _f.__doc__.replace("{params}", _PARAMS).replace("{raises}", _RAISES)
del _f
