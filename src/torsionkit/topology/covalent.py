"""Covalent radii, bonds inferred from distances, and which bonds are multiple.

Radii are the single-bond covalent radii of B. Cordero, V. Gómez, A. E.
Platero-Prats, M. Revés, J. Echeverría, E. Cremades, F. Barragán and
S. Alvarez, "Covalent radii revisited", Dalton Trans. 2008, 2832-2838
(doi:10.1039/b801115j), Table 2, in nanometres. Carbon is the sp3 value
(0.076 nm); for the transition metals with two spin states the low-spin value
is used.

Two atoms are taken as bonded when their distance is at most
``r_a + r_b + BOND_TOLERANCE`` (0.045 nm, the 0.45 Å tolerance of Open Babel
and Jmol) and at least ``MIN_BOND_DISTANCE``. A hydrogen keeps only its
nearest partner, and an atom alone in its residue (a monatomic ion, as Na+,
Cl- or Zn2+ in a PDB file) is never bonded by inference. A hydrogen that
a file's bonds left without any (`lone_hydrogen_bonds`) is bonded to its
nearest atom in that range.
"""

from __future__ import annotations

import numpy as np

__all__ = [
    "BOND_TOLERANCE",
    "BROKEN_BOND_FACTOR",
    "COINCIDENT_DISTANCE",
    "COVALENT_RADII",
    "MIN_BOND_DISTANCE",
    "MULTIPLE_BOND_RATIO",
    "ORGANIC_ELEMENTS",
    "bonds_across_box",
    "broken_bonds",
    "close_pairs",
    "coincident_pairs",
    "in_bond_range",
    "infer_bonds",
    "lone_hydrogen_bonds",
    "multiple_bonds",
    "radii_of",
]

#: Cordero et al. 2008 single-bond covalent radii, nm, by element symbol.
COVALENT_RADII = {
    "H": 0.031, "He": 0.028, "Li": 0.128, "Be": 0.096, "B": 0.084, "C": 0.076,
    "N": 0.071, "O": 0.066, "F": 0.057, "Ne": 0.058, "Na": 0.166, "Mg": 0.141,
    "Al": 0.121, "Si": 0.111, "P": 0.107, "S": 0.105, "Cl": 0.102, "Ar": 0.106,
    "K": 0.203, "Ca": 0.176, "Sc": 0.170, "Ti": 0.160, "V": 0.153, "Cr": 0.139,
    "Mn": 0.139, "Fe": 0.132, "Co": 0.126, "Ni": 0.124, "Cu": 0.132, "Zn": 0.122,
    "Ga": 0.122, "Ge": 0.120, "As": 0.119, "Se": 0.120, "Br": 0.120, "Kr": 0.116,
    "Rb": 0.220, "Sr": 0.195, "Y": 0.190, "Zr": 0.175, "Nb": 0.164, "Mo": 0.154,
    "Tc": 0.147, "Ru": 0.146, "Rh": 0.142, "Pd": 0.139, "Ag": 0.145, "Cd": 0.144,
    "In": 0.142, "Sn": 0.139, "Sb": 0.139, "Te": 0.138, "I": 0.139, "Xe": 0.140,
    "Cs": 0.244, "Ba": 0.215, "Pt": 0.136, "Au": 0.136, "Hg": 0.132, "Pb": 0.146,
    "Bi": 0.148,
}  # fmt: skip

#: Added to the sum of covalent radii to decide that two atoms are bonded, nm.
BOND_TOLERANCE = 0.045
#: Closer than this, two atoms overlap (a modelling error), not bond, nm.
MIN_BOND_DISTANCE = 0.04
#: Elements whose atoms a ligand's bond list must bond (metals, ions and
#: virtual sites may stand alone in it).
ORGANIC_ELEMENTS = frozenset(["H", "B", "C", "N", "O", "F", "Si", "P", "S", "Cl", "Se", "Br", "I"])
#: Closer than this, two atoms are at one position (hydrogens added without
#: coordinates, a duplicated record): no structure has them, nm.
COINCIDENT_DISTANCE = 0.01
#: A bond longer than this many times its covalent length means a molecule
#: split across a periodic box (or a broken file), not chemistry.
BROKEN_BOND_FACTOR = 2.0
#: A bond between two unsaturated atoms is taken as multiple only if shorter
#: than this fraction of the sum of single-bond radii: double and aromatic
#: bonds are 0.85-0.92 of it, conjugated single bonds 0.94-1.0.
MULTIPLE_BOND_RATIO = 0.93

# Usual valence of the elements that form double bonds in organic molecules:
# an atom with fewer neighbours than this carries that many multiple-bond
# "slots" (a carbonyl O one, a nitrile N two). Others never form one here.
_VALENCE = {"C": 4, "N": 3, "O": 2, "S": 2, "P": 3, "Si": 4, "B": 3, "Se": 2}


def radii_of(elements) -> np.ndarray:
    """Covalent radii (nm) of element symbols; NaN where the element is unknown."""
    return np.array([COVALENT_RADII.get(e, np.nan) for e in elements], dtype=np.float64)


def in_bond_range(distance, radius_a, radius_b):
    """Whether atoms this far apart (nm) bond: at least ``MIN_BOND_DISTANCE``, at most
    the sum of their covalent radii plus ``BOND_TOLERANCE``; elementwise on arrays."""
    return (distance <= radius_a + radius_b + BOND_TOLERANCE) & (distance >= MIN_BOND_DISTANCE)


# Points of `a` that `close_pairs` takes at once: at atomic densities (<= ~150
# per nm^3) and bond cutoffs (<= ~0.5 nm) a few million candidate pairs.
_PAIR_ROWS = 4096

# `close_pairs` keeps a table of the cells when there are at most this many
# per point (a compact molecule or box has ~1-10 of its cutoff's width).
_TABLE_CELLS = 64


def close_pairs(a, cutoff, b=None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pairs of points at most `cutoff` apart, by a grid of cells `cutoff` wide.

    A few numpy passes: no tree to build, and no scipy.spatial, whose import
    alone is slower than this search at the sizes of molecules.

    Parameters
    ----------
    a : ndarray, shape (n, 3), float64
        Finite points.
    cutoff : float
        Largest distance (> 0), in the points' unit.
    b : ndarray, shape (m, 3), float64, optional
        Second set of finite points: pairs (i of `a`, j of `b`). Without it,
        pairs of `a` with i < j.

    Returns
    -------
    i, j : ndarray of int64, shape (n_pairs,)
        Indices into `a` and into `b` (or `a`), sorted by (i, j).
    distance : ndarray of float64, shape (n_pairs,)
    """
    a = np.asarray(a, dtype=np.float64).reshape(-1, 3)
    one = b is None
    b = a if one else np.asarray(b, dtype=np.float64).reshape(-1, 3)
    none = np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0)
    if a.shape[0] == 0 or b.shape[0] == 0:
        return none
    origin = np.minimum(a.min(axis=0), b.min(axis=0))
    width = cutoff * (1.0 + 1e-9)  # so that rounding never puts such a pair two cells apart
    cell_a = np.floor((a - origin) / width).astype(np.int64)
    cell_b = np.floor((b - origin) / width).astype(np.int64)
    # Each axis's cells numbered by rank among those `b` occupies, so that a
    # cell's key stays below m^3 however far apart the points are.
    values = [np.unique(cell_b[:, axis]) for axis in range(3)]
    sizes = [v.size for v in values]

    def rank(cells, axis):
        """Rank of each cell on `axis` among `b`'s; -1 where `b` has none."""
        v = values[axis]
        at = np.minimum(np.searchsorted(v, cells), v.size - 1)
        return np.where(v[at] == cells, at, -1)

    key_b = (rank(cell_b[:, 0], 0) * sizes[1] + rank(cell_b[:, 1], 1)) * sizes[2]
    key_b += rank(cell_b[:, 2], 2)
    order = np.argsort(key_b, kind="stable")
    sorted_keys = key_b[order]
    n_cells = sizes[0] * sizes[1] * sizes[2]  # Python ints: exact
    if n_cells <= _TABLE_CELLS * (b.shape[0] + 1):
        # A table of every cell's first point and count: one gather per neighbour cell.
        in_cell = np.bincount(key_b, minlength=n_cells)
        cell_first = np.cumsum(in_cell) - in_cell

        def points_of(cells):
            known = np.maximum(cells, 0)
            return cell_first[known], np.where(cells >= 0, in_cell[known], 0)
    else:  # points far apart: a binary search of the occupied cells

        def points_of(cells):
            first = np.searchsorted(sorted_keys, cells, side="left")
            return first, np.searchsorted(sorted_keys, cells, side="right") - first

    step = np.array([-1, 0, 1])
    found = []
    for start in range(0, a.shape[0], _PAIR_ROWS):
        rows = np.arange(start, min(start + _PAIR_ROWS, a.shape[0]))
        # the 27 cells around each point's: keys (rows, 3, 3, 3), -1 if `b` has none there
        x, y, z = (rank(cell_a[rows, axis, None] + step, axis) for axis in range(3))
        near = (x[:, :, None, None] * sizes[1] + y[:, None, :, None]) * sizes[2]
        near = near + z[:, None, None, :]
        absent = (x[:, :, None, None] < 0) | (y[:, None, :, None] < 0) | (z[:, None, None, :] < 0)
        first, counts = points_of(np.where(absent, -1, near).ravel())
        total = int(counts.sum())
        if total == 0:
            continue
        i = np.repeat(np.repeat(rows, 27), counts)
        runs = np.repeat(first - (np.cumsum(counts) - counts), counts)
        j = order[runs + np.arange(total)]
        if one:
            i, j = i[i < j], j[i < j]
        distance = np.linalg.norm(a[i] - b[j], axis=1)
        keep = distance <= cutoff
        found.append((i[keep], j[keep], distance[keep]))
    if not found:
        return none
    i, j, distance = (np.concatenate(column) for column in zip(*found, strict=True))
    order = np.lexsort((j, i))
    return i[order], j[order], distance[order]


def infer_bonds(xyz, elements, candidates, isolated) -> np.ndarray:
    """Bonds between candidate atoms from their distances in one frame.

    Parameters
    ----------
    xyz : ndarray, shape (n_atoms, 3), float64
        Coordinates in nm.
    elements : sequence of str
        Element symbol per atom ("" or unknown symbols never bond).
    candidates : ndarray of bool, shape (n_atoms,)
        Atoms that may receive inferred bonds (both ends must be candidates).
    isolated : ndarray of bool, shape (n_atoms,)
        Atoms never bonded by inference (monatomic ions).

    Returns
    -------
    ndarray of int64, shape (n_bonds, 2)
        Rows (a, b) with a < b, sorted.
    """
    radii = radii_of(elements)
    usable = candidates & ~isolated & np.isfinite(radii)
    index = np.flatnonzero(usable)
    if index.size < 2:
        return np.zeros((0, 2), dtype=np.int64)
    cutoff = 2.0 * float(np.max(radii[index])) + BOND_TOLERANCE
    i, j, dist = close_pairs(xyz[index], cutoff)
    if i.size == 0:
        return np.zeros((0, 2), dtype=np.int64)
    a, b = index[i], index[j]
    keep = in_bond_range(dist, radii[a], radii[b])
    a, b, dist = a[keep], b[keep], dist[keep]
    # A hydrogen has one covalent partner: keep its nearest, drop the others
    # (close contacts in crowded or poorly resolved structures).
    is_h = np.array([e == "H" for e in elements], dtype=bool)
    order = np.argsort(dist, kind="stable")
    taken = np.zeros(len(elements), dtype=bool)
    keep = np.ones(a.size, dtype=bool)
    for n in order:
        if (is_h[a[n]] and taken[a[n]]) or (is_h[b[n]] and taken[b[n]]):
            keep[n] = False
            continue
        taken[a[n]] = taken[b[n]] = True
    bonds = np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)[keep]
    return bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))].astype(np.int64)


def lone_hydrogen_bonds(xyz, elements, bonds, isolated) -> np.ndarray:
    """Bonds of hydrogens that have none: each to its nearest atom, if in covalent range.

    A file's bonds can leave hydrogens out (RDKit's PDB writer lists CONECT
    records for multiple bonds only); `infer_bonds` bonds only atoms that
    have no bond at all, so it cannot give such a hydrogen its partner.

    Parameters
    ----------
    xyz : ndarray, shape (n_atoms, 3), float64
        Coordinates in nm.
    elements : sequence of str
    bonds : ndarray of int64, shape (n_bonds, 2)
        The bonds known so far.
    isolated : ndarray of bool, shape (n_atoms,)
        Atoms never bonded by inference.

    Returns
    -------
    ndarray of int64, shape (n_new, 2)
        Rows (a, b) with a < b, sorted.
    """
    radii = radii_of(elements)
    bonded = np.zeros(len(elements), dtype=bool)
    bonded[np.asarray(bonds, dtype=np.int64).ravel()] = True
    usable = ~isolated & np.isfinite(radii)
    lone = np.flatnonzero(usable & ~bonded & np.array([e == "H" for e in elements], dtype=bool))
    partners = np.flatnonzero(usable)
    if lone.size == 0 or partners.size < 2:
        return np.zeros((0, 2), dtype=np.int64)
    # Within this, every pair in bond range: a hydrogen whose nearest atom is
    # farther has no partner.
    cutoff = float(np.max(radii[lone]) + np.max(radii[partners])) + BOND_TOLERANCE
    i, j, dist = close_pairs(xyz[lone], cutoff, xyz[partners])
    h, b = lone[i], partners[j]
    other = h != b
    h, b, dist = h[other], b[other], dist[other]
    ok = in_bond_range(dist, radii[h], radii[b])
    # each hydrogen's nearest; of several as near, one in bond range, then the first
    order = np.lexsort((~ok, dist, h))
    h, b, ok = h[order], b[order], ok[order]
    first = np.flatnonzero(np.concatenate([[True], h[1:] != h[:-1]])) if h.size else h
    h, b, ok = h[first], b[first], ok[first]
    rows = np.stack([np.minimum(h, b), np.maximum(h, b)], axis=1)[ok]
    return np.unique(rows, axis=0).astype(np.int64).reshape(-1, 2)


def broken_bonds(xyz, elements, bonds) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The bonds far longer than covalent: more than ``BROKEN_BOND_FACTOR`` times the sum of radii.

    Parameters
    ----------
    xyz : ndarray, shape (n_atoms, 3), float64
        Coordinates in nm.
    elements : sequence of str
    bonds : ndarray of int64, shape (n_bonds, 2)

    Returns
    -------
    rows, length, covalent : ndarray
        The rows of `bonds` that are broken, in order, and every bond's
        length and covalent length (nm), shape (n_bonds,).
    """
    bonds = np.asarray(bonds, dtype=np.int64).reshape(-1, 2)
    radii = radii_of(elements)
    covalent = radii[bonds[:, 0]] + radii[bonds[:, 1]]
    length = np.linalg.norm(xyz[bonds[:, 0]] - xyz[bonds[:, 1]], axis=1)
    with np.errstate(invalid="ignore"):  # an unknown element's NaN radius never breaks
        rows = np.flatnonzero(length > BROKEN_BOND_FACTOR * covalent)
    return rows, length, covalent


def coincident_pairs(xyz) -> np.ndarray:
    """Pairs of atoms closer than `COINCIDENT_DISTANCE`, rows (a, b) with a < b, sorted.

    Parameters
    ----------
    xyz : ndarray, shape (n_atoms, 3), float64
        Coordinates in nm.
    """
    i, j, _ = close_pairs(xyz, COINCIDENT_DISTANCE)
    return np.stack([i, j], axis=1)


def bonds_across_box(xyz, elements, candidates, isolated, box, bonds) -> np.ndarray:
    """Candidate pairs that would be bonded through a periodic image, but are not directly.

    A molecule whose bonds are inferred from distances and that is split
    across the periodic box simply loses the bonds that cross the box face;
    this finds them. A pair counts when, for one of the 26 lattice
    translations ``n1 a + n2 b + n3 c`` (each ``n`` in -1, 0, 1) of `box`, its
    distance passes the test of :func:`infer_bonds`, and neither atom is a
    hydrogen that already has a bond in `bonds`.

    Parameters
    ----------
    xyz : ndarray, shape (n_atoms, 3), float64
        Coordinates in nm.
    elements, candidates, isolated
        As :func:`infer_bonds`.
    box : ndarray, shape (3, 3)
        Box vectors (rows) in nm, as ``mdtraj.Trajectory.unitcell_vectors[0]``.
    bonds : ndarray of int64, shape (n_bonds, 2)
        The bonds found directly.

    Returns
    -------
    ndarray of int64, shape (n_pairs, 2)
        Rows (a, b), a < b, sorted and unique; empty if the box is degenerate
        (a vector shorter than 0.5 nm, e.g. a dummy CRYST1 record).
    """
    none = np.zeros((0, 2), dtype=np.int64)
    box = np.asarray(box, dtype=np.float64).reshape(3, 3)
    if not np.all(np.isfinite(box)) or np.min(np.linalg.norm(box, axis=1)) < 0.5:
        return none
    radii = radii_of(elements)
    usable = candidates & ~isolated & np.isfinite(radii)
    is_h = np.array([e == "H" for e in elements], dtype=bool)
    has_bond = np.zeros(len(elements), dtype=bool)
    has_bond[np.asarray(bonds, dtype=np.int64).ravel()] = True
    usable &= ~(is_h & has_bond)
    index = np.flatnonzero(usable)
    if index.size == 0:
        return none
    points = xyz[index]
    cutoff = 2.0 * float(np.max(radii[index])) + BOND_TOLERANCE
    found = []
    for n1 in (-1, 0, 1):
        for n2 in (-1, 0, 1):
            for n3 in (-1, 0, 1):
                if n1 == n2 == n3 == 0:
                    continue
                shift = n1 * box[0] + n2 * box[1] + n3 * box[2]
                i, j, dist = close_pairs(points, cutoff, points + shift)
                a, b = index[i], index[j]
                ok = in_bond_range(dist, radii[a], radii[b])
                ok &= a != b
                if ok.any():
                    found.append(np.stack([np.minimum(a, b), np.maximum(a, b)], axis=1)[ok])
    if not found:
        return none
    return np.unique(np.concatenate(found), axis=0).astype(np.int64)


def multiple_bonds(xyz, elements, bonds, degree, known_orders) -> np.ndarray:
    """Which bonds are double, triple or aromatic, from neighbour counts and lengths.

    An atom with fewer neighbours than its usual valence (C 4, N 3, O 2, ...)
    has that many free valences. Bonds between two atoms with free valences
    are paired greedily, shortest first relative to their single-bond length,
    and only if shorter than `MULTIPLE_BOND_RATIO` of it (a Kekulé structure
    in the manner of Open Babel's perception, without its charge rules).
    Bonds whose order is known (`known_orders` > 0, e.g. from a mol2 file or
    OpenMM) keep it.

    Returns
    -------
    ndarray of bool, shape (n_bonds,)
    """
    n_bonds = bonds.shape[0]
    multiple = known_orders > 1
    if n_bonds == 0:
        return multiple
    slots = [max(_VALENCE.get(e, 0) - int(d), 0) for e, d in zip(elements, degree, strict=True)]
    free = np.array(slots, dtype=np.int64)
    for n in np.flatnonzero(known_orders > 1):
        for atom in bonds[n]:
            free[atom] = max(free[atom] - int(known_orders[n]) + 1, 0)
    radii = radii_of(elements)
    a, b = bonds[:, 0], bonds[:, 1]
    with np.errstate(invalid="ignore"):
        ratio = np.linalg.norm(xyz[a] - xyz[b], axis=1) / (radii[a] + radii[b])
    open_ = (known_orders == 0) & (free[a] > 0) & (free[b] > 0) & (ratio < MULTIPLE_BOND_RATIO)
    for n in np.flatnonzero(open_)[np.argsort(ratio[open_], kind="stable")]:
        extra = min(free[a[n]], free[b[n]])
        if extra > 0:
            multiple[n] = True
            free[a[n]] -= extra
            free[b[n]] -= extra
    return multiple
