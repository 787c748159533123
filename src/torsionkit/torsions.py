"""Set and rotate dihedrals on every frame of a trajectory.

The moving atoms of a torsion come from a :class:`~torsionkit.topology.Molecule`,
built once: pass ``molecule=`` to reuse yours, or let these functions build
one per topology and keep it (a later call with the same Topology object
reuses it, and the moving side of each quartet found once). After that a call
validates its arguments, looks the torsion up and runs one compiled kernel:
a few microseconds for one frame. With ``inplace=True`` the coordinates are
changed in place (``traj.xyz``) and no new Trajectory is built. A script that
sets one torsion many times can check it once with :func:`prepare_torsion`
and call the handle's ``set`` / ``rotate``: the same kernel, the same bits,
without the per-call lookup.

Only the moving side changes: the fixed atoms keep their coordinates bit for
bit, and every bond length and angle is kept (to float32 rounding of the
moved atoms).
"""

from __future__ import annotations

import math
import weakref

import mdtraj as md
import numpy as np

from torsionkit._validation import as_finite_scalar, as_flag, describe
from torsionkit.errors import InputError, InputTypeError
from torsionkit.geometry import with_coordinates
from torsionkit.kernels import dihedral as _dihedral
from torsionkit.topology import Molecule, TorsionSet

__all__ = [
    "PreparedTorsion",
    "molecule_of",
    "prepare_torsion",
    "rotate_dihedral",
    "rotate_dihedrals",
    "set_dihedral",
    "set_dihedrals",
]

_F32 = np.dtype(np.float32)
_F64 = np.dtype(np.float64)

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


def _is_float(xyz: np.ndarray) -> bool:
    """Whether `xyz` is float32 or float64 (the kernels' dtypes)."""
    dtype = xyz.dtype
    # identity first: a few tens of nanoseconds of a one-frame call, not a hundred
    return dtype is _F32 or dtype is _F64 or dtype in (_F32, _F64)


def _coordinates(traj, molecule, inplace: bool, read_only: bool = False):
    """(frames to write into, Trajectory or None, whether one (N, 3) frame, Molecule).

    With `read_only` the array is only looked at (no copy, no in-place checks).
    """
    inplace = as_flag(inplace, "inplace")
    if isinstance(traj, md.Trajectory):
        xyz = traj.xyz
        if molecule is None:
            molecule = molecule_of(traj)
        source, single = traj, False
    elif isinstance(traj, np.ndarray) and molecule is not None:
        if traj.ndim not in (2, 3) or traj.shape[-1] != 3 or traj.dtype.kind != "f":
            raise InputError(
                f"traj must be an mdtraj.Trajectory or a float array of shape (n_atoms, 3) "
                f"or (n_frames, n_atoms, 3), got {describe(traj)}"
            )
        single = traj.ndim == 2
        xyz = traj[None] if single else traj
        source = None
        if inplace and not read_only:
            if not xyz.flags.c_contiguous:
                raise InputError("traj must be C-contiguous to be changed in place")
            if not xyz.flags.writeable:
                raise InputError("traj is read-only: it cannot be changed in place")
            if not _is_float(xyz):
                raise InputTypeError(
                    f"traj must be float32 or float64 to be changed in place, got {xyz.dtype}"
                )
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
    if read_only:
        return xyz, source, single, molecule
    if not _is_float(xyz):
        xyz = xyz.astype(np.float64)
    if not inplace:
        xyz = np.array(xyz, order="C", copy=True)
    # Coordinates are not scanned for NaN on every call (that would cost more
    # than the move): a frame whose quartet is not finite is left unchanged.
    return xyz, source, single, molecule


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


# id(TorsionSet) -> (the set, the kernel arguments of its one torsion); the
# set is held, so its id is not reused while it is here. Bounded: user code
# may slice a new TorsionSet on every call.
_ONE_ARGS: dict[int, tuple] = {}


def _one_args(ts: TorsionSet) -> tuple:
    """(i, j, k, l, runs, sign) of a one-torsion set: `turn_torsion`'s arguments."""
    entry = _ONE_ARGS.get(id(ts))
    if entry is not None and entry[0] is ts:
        return entry[1]
    i, j, k, l = ts.quartets[0].tolist()  # noqa: E741
    args = (i, j, k, l, ts.runs, float(ts.signs[0]))
    if len(_ONE_ARGS) >= 256:
        _ONE_ARGS.clear()
    _ONE_ARGS[id(ts)] = (ts, args)
    return args


def _move(xyz, ts: TorsionSet, angles, relative: bool, name: str) -> None:
    """Set (or turn by) the torsions of `ts` in every frame of xyz (F, N, 3), in place."""
    n_frames = xyz.shape[0]
    if n_frames == 1 and len(ts) == 1 and np.ndim(angles) == 0:
        value = math.radians(as_finite_scalar(angles, name))
        _dihedral.turn_torsion(xyz, *_one_args(ts), value, relative)
        return
    values = _values(angles, n_frames, len(ts), name)
    if n_frames:
        kernel = _dihedral.torsion_runs if n_frames == 1 else _dihedral.torsion_runs_frames
        kernel(xyz, ts.quartets, ts.runs, ts.run_offsets, ts.signs, values, relative)


def _apply(traj, torsions, angles, relative, move, inplace, molecule, one, name):
    xyz, source, single, molecule = _coordinates(traj, molecule, inplace)
    ts = _torsion_set(molecule, torsions, move, one)
    if one and type(angles) is float and math.isfinite(angles) and xyz.shape[0] == 1:
        # _move's first case, the commonest call, with its checks done here
        _dihedral.turn_torsion(xyz, *_one_args(ts), math.radians(angles), relative)
    else:
        _move(xyz, ts, angles, relative, name)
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


class PreparedTorsion:
    """One torsion, checked once, to set or turn in place many times.

    Made by :func:`prepare_torsion`. Each call checks only what can differ
    from call to call (the coordinates' shape, dtype and layout, the angle)
    and runs the kernel of :func:`set_dihedral`, with the same result bit for
    bit.

    Attributes
    ----------
    quartet : tuple of 4 int
        Atoms (i, j, k, l); the axis is the bond j-k.
    torsion : TorsionSet
        The torsion with its moving side (one row).
    molecule : Molecule
    """

    __slots__ = ("_args", "molecule", "quartet", "torsion")

    def __init__(self, molecule: Molecule, torsion: TorsionSet) -> None:
        self.molecule = molecule
        self.torsion = torsion
        self._args = _one_args(torsion)
        self.quartet = self._args[:4]

    def __repr__(self) -> str:
        label = self.torsion.labels[0]
        return f"<PreparedTorsion {list(self.quartet)}{' ' + label if label else ''}>"

    def _frames(self, traj) -> np.ndarray:
        if isinstance(traj, md.Trajectory):
            xyz = traj.xyz
        elif isinstance(traj, np.ndarray):
            xyz = traj[None] if traj.ndim == 2 else traj
        else:
            raise InputTypeError(
                f"traj must be an mdtraj.Trajectory or a coordinate array, got {describe(traj)}"
            )
        if xyz.ndim != 3 or xyz.shape[1] != self.molecule.n_atoms or xyz.shape[2] != 3:
            raise InputError(
                f"traj must have shape (n_frames, {self.molecule.n_atoms}, 3) or "
                f"({self.molecule.n_atoms}, 3), the prepared molecule's; got {describe(xyz)}"
            )
        if xyz.dtype != np.float32 and xyz.dtype != np.float64:
            raise InputTypeError(f"traj must hold float32 or float64, got {describe(xyz)}")
        flags = xyz.flags
        if not (flags.c_contiguous and flags.writeable):
            raise InputError("traj must be C-contiguous and writeable: it is changed in place")
        return xyz

    def _turn(self, traj, angle, relative: bool):
        xyz = self._frames(traj)
        if type(angle) is float and math.isfinite(angle) and xyz.shape[0] == 1:
            # _move's own fast path, without its lookups
            _dihedral.turn_torsion(xyz, *self._args, math.radians(angle), relative)
        else:
            _move(xyz, self.torsion, angle, relative, "angle")
        return traj

    def set(self, traj, angle):
        """Set the dihedral to `angle` in every frame of `traj`, in place.

        Parameters
        ----------
        traj : mdtraj.Trajectory, or ndarray (n_frames, n_atoms, 3) or (n_atoms, 3)
            Coordinates of the prepared molecule's atoms, float32 or float64,
            C-contiguous; changed in place (for a copy, use :func:`set_dihedral`).
        angle : float or array_like, shape (n_frames,)
            Degrees.

        Returns
        -------
        mdtraj.Trajectory or ndarray
            `traj` itself. A frame in which the dihedral is undefined is left as it was.

        Raises
        ------
        TypeError
            If `traj` is not coordinates of float32 or float64, or `angle` is not real.
        ValueError
            If `traj` has another atom count, is not C-contiguous or is read-only,
            or `angle` has the wrong shape or is not finite.
        """
        return self._turn(traj, angle, False)

    def rotate(self, traj, angle):
        """Turn the dihedral by `angle` degrees in every frame of `traj`, in place.

        Parameters and errors as :meth:`set`; returns `traj`.
        """
        return self._turn(traj, angle, True)


def prepare_torsion(traj, quartet, move="last", molecule=None) -> PreparedTorsion:
    """Check a torsion once, for a script that sets or turns it many times.

    Parameters
    ----------
    traj : mdtraj.Trajectory, or ndarray (n_frames, n_atoms, 3) or (n_atoms, 3)
        A system the torsion belongs to (only read: it names the molecule and
        its atom count). Arrays need `molecule`.
    quartet : sequence of 4 int, or a TorsionSet of one torsion
        Zero-based atoms (i, j, k, l); the axis is the bond j-k.
    move : {"last", "smaller"}
        Which side turns, as in :func:`set_dihedral`.
    molecule : Molecule, optional
        The bond graph to use; default: built once per topology and cached.

    Returns
    -------
    PreparedTorsion
        ``h.set(traj, angle)`` and ``h.rotate(traj, angle)`` change `traj`
        (or any coordinates of the same system) in place, exactly as
        ``set_dihedral(..., inplace=True)`` and ``rotate_dihedral`` would.

    Raises
    ------
    TypeError, ValueError
        As :func:`set_dihedral`.

    Examples
    --------
    >>> h = tk.prepare_torsion(traj, (4, 6, 8, 14))  # doctest: +SKIP
    >>> for angle in range(-180, 180, 10):  # doctest: +SKIP
    ...     h.set(traj, float(angle))
    """
    molecule = _coordinates(traj, molecule, False, read_only=True)[3]
    return PreparedTorsion(molecule, _torsion_set(molecule, quartet, move, True))
