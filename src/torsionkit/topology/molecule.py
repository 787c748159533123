"""Bond graph, rings, rotatable torsions and their moving sides.

A :class:`Molecule` holds the bond graph of a system once: mdtraj's bonds
(standard residue templates, CONECT records) plus bonds inferred from
distances with the covalent radii of Cordero et al. (2008) where mdtraj has
none (ligands, HETATM records without CONECT); see :mod:`torsionkit.topology.covalent`
for the table and the tolerance. From it come the ring bonds, the rotatable
torsions and, for every torsion, the atoms that move: a :class:`TorsionSet`
holds them as flat index arrays with offsets, exactly what the kernels of
:mod:`torsionkit.kernels.dihedral` take, so no move ever searches the graph.
"""

from __future__ import annotations

import warnings

import mdtraj as md
import numpy as np

from torsionkit._validation import as_coordinates, as_flag, as_quartets, describe
from torsionkit.errors import InputError, InputTypeError
from torsionkit.io.stream import describe_atom
from torsionkit.topology import covalent as _covalent
from torsionkit.topology.graph import BondGraph
from torsionkit.topology.named import NAMED_TORSIONS, find_named_torsions, named_labels

__all__ = ["NAMED_TORSIONS", "Molecule", "TorsionSet", "UnbondedAtomWarning"]

#: Torsion names understood by :meth:`Molecule.named_torsions` (mdtraj's definitions).

_MOVES = ("last", "smaller")
#: Above this i-j-k (or j-k-l) bond angle an atom counts as linear (sp), degrees.
LINEAR_ANGLE = 170.0


class UnbondedAtomWarning(UserWarning):
    """An atom of a residue of several atoms has no bond: a misplaced atom, or a missing bond."""


class TorsionSet:
    """Torsions with their moving atoms, as flat arrays for the kernels.

    Attributes
    ----------
    quartets : ndarray of int64, shape (T, 4)
        Atoms (i, j, k, l); the rotation axis is j -> k.
    moving : ndarray of int64, shape (M,)
        Concatenated moving atoms; torsion t moves ``moving[offsets[t]:offsets[t+1]]``
        (sorted, never containing j or k).
    offsets : ndarray of int64, shape (T + 1,)
    signs : ndarray of float64, shape (T,)
        +1 where the moving side is atom l's, -1 where it is atom i's.
    labels : list of str
        One per torsion, e.g. ``"phi:ALA2"``.
    max_atom : int
        The largest atom index in `quartets` and `moving` (-1 if empty).
    runs, run_offsets : ndarray of int64, shapes (R, 2) and (T + 1,)
        The moving atoms as runs of consecutive indices, derived on first use
        and kept: torsion t moves the atoms ``runs[r, 0] <= a < runs[r, 1]``
        for r in ``run_offsets[t]:run_offsets[t+1]`` (the kernels turn a run
        as one slice).
    """

    __slots__ = ("_runs", "labels", "max_atom", "moving", "offsets", "quartets", "signs")

    def __init__(self, quartets, moving, offsets, signs, labels=None) -> None:
        self.quartets = np.ascontiguousarray(quartets, dtype=np.int64).reshape(-1, 4)
        self.moving = np.ascontiguousarray(moving, dtype=np.int64)
        self.offsets = np.ascontiguousarray(offsets, dtype=np.int64)
        self.signs = np.ascontiguousarray(signs, dtype=np.float64)
        n = self.quartets.shape[0]
        if self.offsets.shape != (n + 1,) or self.signs.shape != (n,):
            raise InputError(
                f"TorsionSet of {n} quartets needs offsets of shape ({n + 1},) and signs of "
                f"shape ({n},), got {self.offsets.shape} and {self.signs.shape}"
            )
        # the largest atom index, so a user-built set is checked against a system in O(1)
        self.max_atom = int(max(self.quartets.max(initial=-1), self.moving.max(initial=-1)))
        self.labels = list(labels) if labels is not None else [""] * n
        if len(self.labels) != n:
            raise InputError(f"TorsionSet of {n} quartets got {len(self.labels)} labels")
        self._runs = None

    def _derive_runs(self) -> tuple[np.ndarray, np.ndarray]:
        moving, offsets = self.moving, self.offsets
        # A run starts at each torsion's first atom and wherever an index is not
        # its predecessor + 1; it ends where the next one starts.
        first = np.ones(moving.size, dtype=bool)
        first[1:] = moving[1:] != moving[:-1] + 1
        nonempty = offsets[:-1][offsets[1:] > offsets[:-1]]
        first[nonempty] = True
        starts = np.flatnonzero(first)
        ends = np.append(starts[1:], moving.size)
        runs = np.empty((starts.size, 2), dtype=np.int64)
        runs[:, 0] = moving[starts]
        runs[:, 1] = moving[ends - 1] + 1 if starts.size else 0
        run_offsets = np.searchsorted(starts, offsets).astype(np.int64)
        return runs, run_offsets

    @property
    def runs(self) -> np.ndarray:
        """(R, 2) int64 [start, stop) of the moving atoms' runs (see the class notes)."""
        if self._runs is None:
            self._runs = self._derive_runs()
        return self._runs[0]

    @property
    def run_offsets(self) -> np.ndarray:
        """(T + 1,) int64: torsion t's runs are rows run_offsets[t]:run_offsets[t + 1]."""
        if self._runs is None:
            self._runs = self._derive_runs()
        return self._runs[1]

    def __len__(self) -> int:
        return self.quartets.shape[0]

    def __repr__(self) -> str:
        shown = ", ".join(self.labels[:3]) + (", ..." if len(self) > 3 else "")
        return f"<TorsionSet of {len(self)} torsions: {shown}>"

    def moving_atoms(self, t: int) -> np.ndarray:
        """The atoms moved by torsion `t` (a view; sorted int64)."""
        t = range(len(self))[t]
        return self.moving[self.offsets[t] : self.offsets[t + 1]]

    def __getitem__(self, index) -> TorsionSet:
        """A TorsionSet of the torsions picked by an int, a slice, indices or a mask."""
        picked = np.arange(len(self))[index]
        picked = np.atleast_1d(picked)
        lengths = self.offsets[picked + 1] - self.offsets[picked]
        offsets = np.zeros(picked.size + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        parts = [self.moving[self.offsets[t] : self.offsets[t + 1]] for t in picked]
        moving = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        return TorsionSet(
            self.quartets[picked],
            moving,
            offsets,
            self.signs[picked],
            [self.labels[t] for t in picked],
        )

    def bonds(self) -> list[tuple[int, int]]:
        """The rotation axis (j, k) of each torsion as a sorted pair of atoms."""
        return [tuple(sorted((int(q[1]), int(q[2])))) for q in self.quartets]

    def labelled(self) -> TorsionSet:
        """This set, with ``"i-j-k-l"`` labels where it has none (itself if all are set)."""
        if all(self.labels):
            return self
        labels = [
            label or "-".join(str(int(a)) for a in q)
            for label, q in zip(self.labels, self.quartets, strict=True)
        ]
        return TorsionSet(self.quartets, self.moving, self.offsets, self.signs, labels)

    @classmethod
    def concatenate(cls, sets) -> TorsionSet:
        """One TorsionSet of several, in order."""
        sets = list(sets)
        if not sets:
            return cls(np.zeros((0, 4)), np.zeros(0), np.zeros(1), np.zeros(0), [])
        lengths = np.concatenate([np.diff(s.offsets) for s in sets])
        offsets = np.zeros(lengths.size + 1, dtype=np.int64)
        np.cumsum(lengths, out=offsets[1:])
        return cls(
            np.concatenate([s.quartets for s in sets]),
            # a set's moving atoms are moving[offsets[0]:offsets[-1]] (offsets need not start at 0)
            np.concatenate([s.moving[s.offsets[0] : s.offsets[-1]] for s in sets]),
            offsets,
            np.concatenate([s.signs for s in sets]),
            [label for s in sets for label in s.labels],
        )


class Molecule:
    """The bond graph of a system, with its rings and rotatable torsions.

    Build one with :meth:`from_trajectory` or :meth:`from_topology`; it is
    immutable and can be reused for any trajectory with the same topology.

    Attributes
    ----------
    topology : mdtraj.Topology
    n_atoms : int
    xyz : ndarray of float64, shape (n_atoms, 3)
        Reference coordinates (nm), frame 0, used for bond inference,
        multiple-bond and linear-atom perception and reporting only.
    bonds : ndarray of int64, shape (n_bonds, 2)
        Rows (a, b) with a < b, sorted.
    rings : ndarray of int64, shape (n_ring_bonds, 2)
        The bonds that lie on a cycle (not rotatable).
    chemistry : torsionkit.topology.rdkit.RDKitChemistry or None
        Bond orders, formal charges and aromaticity from RDKit, set by
        :func:`torsionkit.from_rdkit`; None for a Molecule from a trajectory.
    """

    def __init__(self, topology: md.Topology, xyz: np.ndarray, bonds: np.ndarray, orders):
        self.topology = topology
        self.n_atoms = topology.n_atoms
        self.xyz = xyz
        self.bonds = bonds
        self._atoms = list(topology.atoms)
        self._elements = [
            a.element.symbol if a.element is not None and a.element.symbol else ""
            for a in self._atoms
        ]
        self._graph = BondGraph(self.n_atoms, bonds)
        self.rings = bonds[~self._graph.is_bridge] if bonds.size else bonds.copy()
        self._bond_row = {(int(a), int(b)): n for n, (a, b) in enumerate(bonds.tolist())}
        self._check_lengths()
        self._multiple = _covalent.multiple_bonds(
            xyz, self._elements, bonds, self._graph.degree, orders
        )
        self._is_h = np.array([e == "H" for e in self._elements], dtype=bool)
        self._side_cache: dict[tuple[int, int], np.ndarray] = {}
        self._torsion_cache: dict[tuple, TorsionSet] = {}
        self.chemistry = None

    # ----------------------------------------------------------------- construction
    @classmethod
    def from_trajectory(cls, traj: md.Trajectory, infer_bonds: str = "missing") -> Molecule:
        """The Molecule of a Trajectory, from its topology and its first frame.

        Parameters
        ----------
        traj : mdtraj.Trajectory
        infer_bonds : {"missing", "all", "none"}
            "missing" (default): mdtraj's bonds, plus bonds inferred from
            distances among the atoms mdtraj gave none and among all atoms of
            a ligand residue (not protein, nucleic or water) that mdtraj
            bonded in part (CONECT records for some bonds only, as RDKit's
            PDB writer gives multiple bonds); then each hydrogen still without
            a bond is bonded to its nearest atom in covalent range. "all":
            only inferred bonds; "none": only mdtraj's.

        Raises
        ------
        TypeError
            If `traj` is not an mdtraj.Trajectory.
        ValueError
            If `infer_bonds` is unknown, the trajectory has no frames or no
            atoms, or the molecule looks split across a periodic box in
            frame 0: a bond far longer than its covalent length, or (when the
            trajectory has a box) two atoms left without their inferred bond
            that would be bonded through a periodic image.
        """
        if not isinstance(traj, md.Trajectory):
            raise InputTypeError(f"traj must be an mdtraj.Trajectory, got {describe(traj)}")
        if traj.n_frames == 0:
            raise InputError("traj has no frames")
        box = None if traj.unitcell_vectors is None else traj.unitcell_vectors[0]
        return cls.from_topology(traj.topology, traj.xyz[0], infer_bonds=infer_bonds, box=box)

    @classmethod
    def from_topology(cls, topology, xyz, infer_bonds: str = "missing", box=None) -> Molecule:
        """The Molecule of an mdtraj Topology with reference coordinates `xyz`.

        Parameters
        ----------
        topology : mdtraj.Topology
        xyz : array_like, shape (n_atoms, 3) or (n_frames, n_atoms, 3)
            Coordinates in nm; only the first frame is used.
        infer_bonds : {"missing", "all", "none"}
            As in :meth:`from_trajectory`.
        box : array_like, shape (3, 3), optional
            Periodic box vectors (rows, nm), as ``traj.unitcell_vectors[0]``.
            With it, atoms whose bonds are inferred are also checked for a
            molecule split across the box (see
            :func:`torsionkit.topology.covalent.bonds_across_box`); without it, such a
            split only shows as missing bonds.

        Raises
        ------
        TypeError, ValueError
            As :meth:`from_trajectory`, and if `xyz` does not match the topology.
        """
        if not isinstance(topology, md.Topology):
            raise InputTypeError(f"topology must be an mdtraj.Topology, got {describe(topology)}")
        if infer_bonds not in ("missing", "all", "none"):
            raise InputError(f"infer_bonds must be 'missing', 'all' or 'none', got {infer_bonds!r}")
        frames = as_coordinates(xyz, "xyz")
        frame = np.array(frames[0] if frames.ndim == 3 else frames, dtype=np.float64)
        n = topology.n_atoms
        if n == 0:
            raise InputError("topology has no atoms")
        if frame.shape[0] != n:
            raise InputError(f"xyz has {frame.shape[0]} atoms, the topology {n}")
        known = []
        orders = []
        if infer_bonds != "all":
            for bond in topology.bonds:
                a, b = bond[0].index, bond[1].index
                if a != b:
                    known.append((min(a, b), max(a, b)))
                    orders.append(_bond_order(bond))
        known_arr = np.array(known, dtype=np.int64).reshape(-1, 2)
        if infer_bonds == "none":
            inferred = np.zeros((0, 2), dtype=np.int64)
        else:
            candidates = np.ones(n, dtype=bool)
            candidates[known_arr.ravel()] = False
            isolated = np.zeros(n, dtype=bool)
            for residue in topology.residues:
                if residue.n_atoms == 1:
                    isolated[[a.index for a in residue.atoms]] = True
            elements = [a.element.symbol if a.element is not None else "" for a in topology.atoms]
            if infer_bonds == "missing":
                # A ligand whose CONECT records list some bonds only (RDKit's
                # PDB writer lists multiple bonds): its bonds from distances too.
                candidates |= _partly_bonded(topology, candidates)
            inferred = _covalent.infer_bonds(frame, elements, candidates, isolated)
            if infer_bonds == "missing":
                lone = _covalent.lone_hydrogen_bonds(
                    frame, elements, np.concatenate([known_arr, inferred]), isolated
                )
                inferred = np.concatenate([inferred, lone])
            if box is not None:
                _check_box_split(topology, frame, elements, candidates, isolated, box, inferred)
        all_bonds = np.concatenate([known_arr, inferred])
        all_orders = np.concatenate(
            [np.array(orders, dtype=np.int64), np.zeros(len(inferred), dtype=np.int64)]
        )
        uniq, first = np.unique(all_bonds, axis=0, return_index=True)
        if infer_bonds != "none":
            _warn_unbonded(topology, frame, uniq)
        return cls(topology, frame, uniq.reshape(-1, 2).astype(np.int64), all_orders[first])

    def _check_lengths(self) -> None:
        broken, length, covalent = _covalent.broken_bonds(self.xyz, self._elements, self.bonds)
        if broken.size:
            n = int(broken[0])
            a, b = self.bonds[n]
            raise InputError(
                f"bond {self.describe_atom(a)} - {self.describe_atom(b)} is "
                f"{length[n]:.3f} nm long, far longer than its covalent length "
                f"{covalent[n]:.3f} nm: the molecule looks broken across the "
                f"periodic box ({broken.size} such bonds); make molecules whole first "
                "(mdtraj: traj.make_molecules_whole(), or image the trajectory)"
            )

    # --------------------------------------------------------------------- queries
    def __repr__(self) -> str:
        return (
            f"<Molecule with {self.n_atoms} atoms, {len(self.bonds)} bonds, "
            f"{len(self.rings)} ring bonds>"
        )

    def neighbors(self, i: int) -> np.ndarray:
        """Atoms bonded to atom `i`, sorted int64."""
        i = self._atom_index(i, "i")
        return self._graph.neighbors(i).copy()

    def describe_atom(self, i: int) -> str:
        """Atom `i` for a message: ``"12 (CA, ALA2)"``.

        Raises
        ------
        TypeError, ValueError
            If `i` is not an atom index in range.
        """
        return describe_atom(self.topology, self._atom_index(i, "i"))

    @property
    def n_fragments(self) -> int:
        """Connected components of the bond graph (2 for a salt; an unbonded atom is one)."""
        return int(np.unique(self._graph.root).size)

    def is_bonded(self, a: int, b: int) -> bool:
        return (min(a, b), max(a, b)) in self._bond_row

    def in_ring(self, a: int, b: int) -> bool:
        """True if atoms `a` and `b` are bonded and the bond lies on a cycle."""
        row = self._bond_row.get((min(a, b), max(a, b)))
        return row is not None and not bool(self._graph.is_bridge[row])

    def _atom_index(self, i, name: str) -> int:
        if isinstance(i, bool) or not isinstance(i, (int, np.integer)):
            raise InputTypeError(f"{name} must be an atom index, got {describe(i)}")
        if not 0 <= int(i) < self.n_atoms:
            raise InputError(f"{name} = {int(i)} is out of range for {self.n_atoms} atoms")
        return int(i)

    # --------------------------------------------------------------------- torsions
    def rotatable_torsions(
        self,
        exclude_hydrogen_rotors: bool = False,
        exclude_amides: bool = False,
        move: str = "last",
    ) -> TorsionSet:
        """Every rotatable bond as a torsion, with its moving atoms.

        A bond j-k is rotatable when it is single (see
        :func:`torsionkit.topology.covalent.multiple_bonds`), not on a ring, each of j
        and k has another neighbour, and neither is linear (sp: two neighbours
        at more than 170 degrees). This is RDKit's non-strict definition
        (``CalcNumRotatableBonds(mol, strict=False)``) on molecules with
        explicit hydrogens. Torsions are ordered by bond (j < k); the ends are
        the neighbour with the highest atomic number, ties to the lowest index.

        Parameters
        ----------
        exclude_hydrogen_rotors : bool
            Leave out bonds with only hydrogens beyond one end (methyl,
            hydroxyl, amine rotors).
        exclude_amides : bool
            Leave out C-N bonds of amides (the carbon double bonded to O or S),
            peptide bonds included.
        move : {"last", "smaller"}
            Which side moves: l's, or whichever has fewer atoms (l's on a tie).

        Returns
        -------
        TorsionSet

        Raises
        ------
        ValueError
            If `move` is unknown.
        TypeError
            If a flag is not True or False.
        """
        _check_move(move)
        exclude_hydrogen_rotors = as_flag(exclude_hydrogen_rotors, "exclude_hydrogen_rotors")
        exclude_amides = as_flag(exclude_amides, "exclude_amides")
        g = self._graph
        quartets = []
        for row, (j, k) in enumerate(self.bonds.tolist()):
            if not g.is_bridge[row] or self._multiple[row]:
                continue
            if g.degree[j] < 2 or g.degree[k] < 2:
                continue
            if self._is_linear(j) or self._is_linear(k):
                continue
            if exclude_hydrogen_rotors and (self._only_h_beyond(j, k) or self._only_h_beyond(k, j)):
                continue
            if exclude_amides and self._is_amide(j, k):
                continue
            quartets.append((self._end(j, k), j, k, self._end(k, j)))
        return self._build(quartets, move)

    def torsions(self, quartets, move: str = "last") -> TorsionSet:
        """A TorsionSet for the given quartets, checked against the bond graph.

        Parameters
        ----------
        quartets : array_like of int, shape (4,) or (T, 4)
        move : {"last", "smaller"}

        Raises
        ------
        TypeError
            If the indices are not integers.
        ValueError
            If an index is out of range, a quartet repeats an atom, i-j, j-k
            or k-l is not a bond, j-k lies on a ring (the ring is named), or
            three consecutive atoms are collinear (a bond angle above 170
            degrees) in the reference frame.
            Every message names the atoms (index, name, residue).
        """
        _check_move(move)
        self._check_repeats(quartets)
        array = as_quartets(quartets, self.n_atoms, "quartets")
        for row, quartet in enumerate(array.tolist()):
            self._check_quartet(quartet, f"quartets[{row}]" if len(array) > 1 else "quartet")
        return self._build([tuple(q) for q in array.tolist()], move)

    def torsion(self, quartet, move: str = "last") -> TorsionSet:
        """:meth:`torsions` for one quartet, cached: a repeat costs a dict lookup."""
        key = None
        if isinstance(quartet, np.ndarray):
            if quartet.shape == (4,) and quartet.dtype.kind in "iu":
                key = (*quartet.tolist(), move)
        elif isinstance(quartet, (list, tuple)) and len(quartet) == 4:
            i, j, k, l = quartet  # noqa: E741
            # Bools and floats are not atom indices: they go to torsions() and fail
            # there. Plain ints are tested first, without a generator: a repeated
            # call on one frame costs microseconds, and this is a good part of it.
            if type(i) is int and type(j) is int and type(k) is int and type(l) is int:
                key = (i, j, k, l, move)
            elif all(isinstance(q, (int, np.integer)) and type(q) is not bool for q in quartet):
                key = (int(i), int(j), int(k), int(l), move)
        if key is not None:
            hit = self._torsion_cache.get(key)
            if hit is not None:
                return hit
        ts = self.torsions(quartet, move)
        if key is not None:
            self._torsion_cache[key] = ts
        return ts

    def named_quartets(self, name: str) -> np.ndarray:
        """Every quartet mdtraj calls `name`, rotatable here or not (proline's phi), (n, 4) int64.

        Raises
        ------
        ValueError
            If `name` is not one of :data:`NAMED_TORSIONS`.
        """
        probe = md.Trajectory(self.xyz[None].astype(np.float32), self.topology)
        return find_named_torsions(probe, name)

    def named_torsions(self, name: str, move: str = "last", skip_invalid: bool = True):
        """Backbone or side-chain torsions by name, from mdtraj's definitions.

        Parameters
        ----------
        name : {"phi", "psi", "omega", "chi1", "chi2", "chi3", "chi4", "chi5"}
            Quartets as ``mdtraj.compute_<name>`` finds them.
        move : {"last", "smaller"}
        skip_invalid : bool
            Leave out quartets that are not rotatable here (proline's phi and
            chi, whose bond is on a ring; atoms not bonded across a chain
            break). If False, such a quartet raises.

        Returns
        -------
        TorsionSet
            Labels ``"<name>:<residue>"``, the residue of atom k (``"phi:ALA2"``);
            ``"<name>:<chain>:<residue>"`` (``"phi:B:ALA2"``) where chains are
            numbered alike and the label would repeat.

        Raises
        ------
        ValueError
            If `name` or `move` is unknown, or (with ``skip_invalid=False``) a
            quartet is not rotatable.
        """
        _check_move(move)
        found = self.named_quartets(name)
        every = named_labels(self.topology, name, found)
        quartets, labels = [], []
        for quartet, label in zip(found.tolist(), every, strict=True):
            try:
                self._check_quartet(quartet, f"{name} quartet")
            except ValueError:
                if skip_invalid:
                    continue
                raise
            quartets.append(tuple(quartet))
            labels.append(label)
        ts = self._build(quartets, move)
        ts.labels = labels
        return ts

    # -------------------------------------------------------------------- internals
    def _check_repeats(self, quartets) -> None:
        """Name the repeated atom of an integer, in-range quartet (as_quartets cannot)."""
        array = np.asarray(quartets)
        if array.dtype.kind not in "iu" or array.ndim not in (1, 2) or array.shape[-1:] != (4,):
            return  # as_quartets reports the shape or type
        rows = array.reshape(-1, 4)
        if rows.size == 0 or rows.min() < 0 or rows.max() >= self.n_atoms:
            return  # as_quartets reports the index out of range
        for row, quartet in enumerate(rows.tolist()):
            if len(set(quartet)) != 4:
                name = f"quartets[{row}]" if array.ndim == 2 else "quartet"
                self._raise_repeat(quartet, name)

    def _raise_repeat(self, quartet, name: str) -> None:
        again = next(a for n, a in enumerate(quartet) if a in quartet[:n])
        raise InputError(
            f"{name} = {list(quartet)} repeats atom {self.describe_atom(again)}: "
            "a torsion needs four different atoms"
        )

    def _check_quartet(self, quartet, name: str) -> None:
        i, j, k, l = quartet  # noqa: E741
        if len(set(quartet)) != 4:
            self._raise_repeat(quartet, name)
        for a, b, what in ((i, j, "i-j"), (j, k, "j-k"), (k, l, "k-l")):
            if not self.is_bonded(a, b):
                raise InputError(
                    f"{name}: atoms {self.describe_atom(a)} and {self.describe_atom(b)} "
                    f"({what}) are not bonded"
                )
        if self.in_ring(j, k):
            ring = self._graph.shortest_cycle(j, k)
            atoms = ", ".join(self.describe_atom(a) for a in ring)
            raise InputError(
                f"{name}: bond {self.describe_atom(j)} - {self.describe_atom(k)} lies on a "
                f"{len(ring)}-membered ring ({atoms}) and cannot be rotated"
            )
        for a, b, c in ((i, j, k), (j, k, l)):
            angle = _angle(self.xyz, a, b, c)
            if angle > LINEAR_ANGLE:
                raise InputError(
                    f"{name}: atoms {self.describe_atom(a)}, {self.describe_atom(b)}, "
                    f"{self.describe_atom(c)} are collinear (bond angle {angle:.1f} degrees), "
                    "so the dihedral is undefined"
                )

    def _side(self, j: int, k: int) -> np.ndarray:
        """Atoms on k's side of bridge j-k, without k (never j); cached."""
        hit = self._side_cache.get((j, k))
        if hit is None:
            run = self._graph.side(j, k)
            hit = run[run != k]
            self._side_cache[(j, k)] = hit
        return hit

    def _build(self, quartets, move: str) -> TorsionSet:
        g = self._graph
        parts, signs, labels = [], [], []
        for _, j, k, _ in quartets:
            sign = 1.0
            if move == "smaller" and g.side_size(k, j) < g.side_size(j, k):
                sign = -1.0
            parts.append(self._side(j, k) if sign > 0 else self._side(k, j))
            signs.append(sign)
            labels.append(self._bond_label(j, k))
        offsets = np.zeros(len(parts) + 1, dtype=np.int64)
        np.cumsum([p.size for p in parts], out=offsets[1:])
        moving = np.concatenate(parts) if parts else np.zeros(0, dtype=np.int64)
        return TorsionSet(
            np.array(quartets, dtype=np.int64).reshape(-1, 4), moving, offsets, signs, labels
        )

    def _bond_label(self, j: int, k: int) -> str:
        aj, ak = self._atoms[j], self._atoms[k]
        if aj.residue is ak.residue:
            return f"{aj.name}-{ak.name}:{ak.residue}"
        return f"{aj.name}:{aj.residue}-{ak.name}:{ak.residue}"

    def _end(self, j: int, k: int) -> int:
        """The neighbour of j (not k) that ends a quartet: highest Z, then lowest index."""
        best, best_key = -1, None
        for n in self._graph.neighbors(j).tolist():
            if n == k:
                continue
            atom = self._atoms[n]
            z = atom.element.atomic_number if atom.element is not None else 0
            key = (-(z or 0), n)
            if _angle(self.xyz, n, j, k) > LINEAR_ANGLE:
                key = (1, n)  # collinear with the axis: only as a last resort
            if best_key is None or key < best_key:
                best, best_key = n, key
        return best

    def _is_linear(self, atom: int) -> bool:
        nb = self._graph.neighbors(atom)
        return nb.size == 2 and _angle(self.xyz, nb[0], atom, nb[1]) > LINEAR_ANGLE

    def _only_h_beyond(self, j: int, k: int) -> bool:
        """True if every neighbour of k other than j is a hydrogen."""
        others = [n for n in self._graph.neighbors(k).tolist() if n != j]
        return bool(others) and all(self._is_h[n] for n in others)

    def _is_amide(self, j: int, k: int) -> bool:
        for c, n in ((j, k), (k, j)):
            if self._elements[c] == "C" and self._elements[n] == "N":
                for o in self._graph.neighbors(c).tolist():
                    if self._elements[o] in ("O", "S"):
                        row = self._bond_row[(min(c, o), max(c, o))]
                        if self._multiple[row] or self._graph.degree[o] == 1:
                            return True
        return False


def _warn_unbonded(topology: md.Topology, frame: np.ndarray, bonds: np.ndarray) -> None:
    """Warn of atoms with no bond in a residue of several atoms: likely misplaced, not an ion."""
    bonded = np.zeros(topology.n_atoms, dtype=bool)
    bonded[bonds.ravel()] = True
    lone = [a.index for a in topology.atoms if not bonded[a.index] and a.residue.n_atoms > 1]
    if not lone:
        return
    a = lone[0]
    others = np.delete(frame, a, axis=0)
    nearest = float(np.sqrt(((others - frame[a]) ** 2).sum(axis=1).min())) if len(others) else 0.0
    atom = topology.atom(a)
    warnings.warn(
        f"atom {a} ({atom.name}, {atom.residue}) has no bond (its nearest atom is "
        f"{nearest:.3g} nm away) and is treated as a separate fragment"
        + (f"; {len(lone) - 1} more such atoms" if len(lone) > 1 else ""),
        UnbondedAtomWarning,
        stacklevel=3,
    )


def _partly_bonded(topology, bondless) -> np.ndarray:
    """The organic atoms of ligand residues whose bond list leaves some organic atom out.

    `bondless` (bool (n_atoms,)) marks the atoms mdtraj gave no bond. A
    ligand residue (not protein, nucleic or water) with bonded atoms and a
    bondless one of ``covalent.ORGANIC_ELEMENTS`` has an incomplete list;
    its organic atoms may all take inferred bonds. A metal, an ion or a
    virtual site standing alone in a complete list does not count.
    """
    mask = np.zeros(topology.n_atoms, dtype=bool)
    for residue in topology.residues:
        if residue.n_atoms < 2 or residue.is_protein or residue.is_nucleic or residue.is_water:
            continue
        organic = [
            a.index
            for a in residue.atoms
            if a.element is not None and a.element.symbol in _covalent.ORGANIC_ELEMENTS
        ]
        atoms = [a.index for a in residue.atoms]
        if bondless[organic].any() and not bondless[atoms].all():
            mask[organic] = True
    return mask


def _check_box_split(topology, frame, elements, candidates, isolated, box, inferred) -> None:
    """Raise if inferred-bond atoms would bond only through a periodic image."""
    pairs = _covalent.bonds_across_box(frame, elements, candidates, isolated, box, inferred)
    if pairs.size == 0:
        return
    a, b = (topology.atom(int(x)) for x in pairs[0])
    raise InputError(
        f"atoms {a.index} ({a.name}, {a.residue}) and {b.index} ({b.name}, {b.residue}) are "
        "bonded only through a periodic image: the molecule looks broken across the periodic "
        f"box ({len(pairs)} such pairs); make molecules whole first "
        "(mdtraj: traj.make_molecules_whole(), or image the trajectory)"
    )


def _check_move(move) -> None:
    if move not in _MOVES:
        raise InputError(f"move must be 'last' or 'smaller', got {move!r}")


def _bond_order(bond) -> int:
    """The order mdtraj knows for a bond: 0 if none, 1 single, 2 double or aromatic, 3."""
    order = getattr(bond, "order", None)
    if order:
        return int(order)
    kind = getattr(bond, "type", None)
    if kind is None:
        return 0
    return {"single": 1, "amide": 1, "double": 2, "aromatic": 2, "triple": 3}.get(
        str(kind).lower(), 0
    )


def _angle(xyz: np.ndarray, a: int, b: int, c: int) -> float:
    """Bond angle a-b-c in degrees (180 for a degenerate one)."""
    u = xyz[a] - xyz[b]
    v = xyz[c] - xyz[b]
    nu, nv = np.linalg.norm(u), np.linalg.norm(v)
    if nu == 0.0 or nv == 0.0:
        return 180.0
    return float(np.degrees(np.arccos(np.clip(np.dot(u, v) / (nu * nv), -1.0, 1.0))))
