"""Graph automorphisms of a molecule's heavy atoms, for symmetry-aware RMSD.

Two conformers that differ only by relabelling symmetric atoms (a phenyl
turned by 180 degrees, a carboxylate's two oxygens swapped, the three methyls
of a tert-butyl group permuted) are the same conformer. The permutations that
map the heavy-atom bond graph onto itself, preserving each atom's element
and hydrogen count and each bond's order, are the graph's automorphisms; the
symmetric RMSD is the least RMSD over them.

Atom labels are the element and the number of hydrogens bonded to the atom
(so a carboxylic acid's OH and C=O differ, hydrogens being left out of the
graph). Bond labels are RDKit's bond orders for a molecule read through
:func:`torsionkit.from_rdkit`, else the orders mdtraj's topology holds
(aromatic apart from single and double; a bond of unknown order, such as
one inferred from distances, is "unknown"), with one normalisation taken from RDKit's
``symmetrizeConjugatedTerminalGroups``: terminal atoms of one element (no
other neighbour, hydrogens included) on the same centre, bonded by single,
double or aromatic bonds, get one common label, so the Kekulé forms of a
carboxylate, nitro or phosphate group are one group. Formal charges are not
labels, for the same reason.

The search is colour refinement (1-dimensional Weisfeiler-Lehman) followed by
backtracking over atoms of equal colour, in breadth-first order so that every
atom after the first of its component has a mapped neighbour. The number of
automorphisms grows as a product over symmetric groups (6 per tert-butyl, 2
per phenyl), so it is capped; a capped list is a subset, and RMSDs over it
are upper bounds of the symmetric RMSD.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from torsionkit._validation import as_count

__all__ = ["MAX_AUTOMORPHISMS", "Automorphisms", "automorphisms", "heavy_atoms"]

#: Default cap on the number of automorphisms enumerated.
MAX_AUTOMORPHISMS = 1000

# Bond labels: mdtraj bond orders 1-3, aromatic, unknown, and the common label
# of conjugated terminal groups.
_UNKNOWN, _AROMATIC, _CONJUGATED_TERMINAL = 0, 4, 5


class Automorphisms:
    """Automorphisms of the heavy-atom graph of a molecule.

    Attributes
    ----------
    atoms : ndarray of int64, shape (n,)
        The atoms permuted (the heavy atoms, ascending).
    permutations : ndarray of int64, shape (P, n)
        Row p maps position i of `atoms` to position ``permutations[p, i]``:
        the atom ``atoms[i]`` of one conformer corresponds to atom
        ``atoms[permutations[p, i]]`` of the other. Row 0 is the identity.
    capped : bool
        True if the enumeration stopped at the cap, so `permutations` is a
        subset of all automorphisms.
    """

    def __init__(self, atoms: np.ndarray, permutations: np.ndarray, capped: bool) -> None:
        self.atoms = atoms
        self.permutations = permutations
        self.capped = capped

    def __len__(self) -> int:
        return int(self.permutations.shape[0])

    def __repr__(self) -> str:
        more = " (capped)" if self.capped else ""
        return f"<Automorphisms of {self.atoms.size} atoms: {len(self)}{more}>"


def heavy_atoms(molecule) -> np.ndarray:
    """Indices of the atoms that are not hydrogen, ascending (int64)."""
    elements = _elements(molecule)
    return np.array([i for i, e in enumerate(elements) if e != "H"], dtype=np.int64)


def automorphisms(molecule, max_count: int = MAX_AUTOMORPHISMS) -> Automorphisms:
    """The automorphisms of `molecule`'s heavy-atom bond graph.

    Parameters
    ----------
    molecule : torsionkit.Molecule
        Bond graph (``molecule.bonds``) and topology (elements, bond orders).
    max_count : int
        Stop after this many (default :data:`MAX_AUTOMORPHISMS`); the result
        then has ``capped = True``.

    Returns
    -------
    Automorphisms
        Always holds the identity first.

    Raises
    ------
    ValueError
        If `max_count` is below 1.
    TypeError
        If `max_count` is not an integer.
    """
    max_count = as_count(max_count, "max_count", 1)
    atoms = heavy_atoms(molecule)
    labels, adjacency = _labelled_graph(molecule, atoms)
    perms, capped = _enumerate(labels, adjacency, max_count)
    return Automorphisms(atoms, perms, capped)


def _elements(molecule) -> list[str]:
    return [
        a.element.symbol if a.element is not None and a.element.symbol else ""
        for a in molecule.topology.atoms
    ]


def _bond_labels(molecule) -> dict[tuple[int, int], int]:
    """Bond labels: 1-3 by order, aromatic, else unknown; RDKit's orders when known."""
    chemistry = getattr(molecule, "chemistry", None)
    known = getattr(chemistry, "bond_orders", None)
    if known is not None and len(known) == len(molecule.bonds):
        labels = {1.0: 1, 2.0: 2, 3.0: 3, 1.5: _AROMATIC}
        return {
            (int(a), int(b)): labels.get(float(order), _UNKNOWN)
            for (a, b), order in zip(molecule.bonds.tolist(), known, strict=True)
        }
    orders = {}
    for bond in molecule.topology.bonds:
        a, b = sorted((bond.atom1.index, bond.atom2.index))
        kind = str(getattr(bond, "type", None) or "").lower()
        if kind == "aromatic":
            label = _AROMATIC
        elif getattr(bond, "order", None):
            label = int(bond.order)
        else:
            label = {"single": 1, "amide": 1, "double": 2, "triple": 3}.get(kind, _UNKNOWN)
        orders[(a, b)] = label
    return orders


def _labelled_graph(molecule, atoms: np.ndarray):
    """Atom labels (element, hydrogens) and {neighbour: bond label} per heavy atom."""
    elements = _elements(molecule)
    n_atoms = len(elements)
    position = np.full(n_atoms, -1, dtype=np.int64)
    position[atoms] = np.arange(atoms.size)
    degree = np.zeros(n_atoms, dtype=np.int64)
    hydrogens = np.zeros(n_atoms, dtype=np.int64)
    bonds = np.asarray(molecule.bonds, dtype=np.int64).reshape(-1, 2)
    for a, b in bonds.tolist():
        degree[a] += 1
        degree[b] += 1
        if elements[a] == "H":
            hydrogens[b] += 1
        if elements[b] == "H":
            hydrogens[a] += 1
    orders = _bond_labels(molecule)
    adjacency: list[dict[int, int]] = [{} for _ in range(atoms.size)]
    for a, b in bonds.tolist():
        if position[a] < 0 or position[b] < 0:
            continue
        label = orders.get((a, b), _UNKNOWN)
        adjacency[position[a]][int(position[b])] = label
        adjacency[position[b]][int(position[a])] = label
    # Conjugated terminal groups: O of COO-, NO2, PO3, ... share one label.
    for centre in range(atoms.size):
        groups: dict[str, list[int]] = {}
        for other, label in adjacency[centre].items():
            atom = int(atoms[other])
            if degree[atom] == 1 and label in (1, 2, _AROMATIC, _UNKNOWN):
                groups.setdefault(elements[atom], []).append(other)
        for members in groups.values():
            if len(members) > 1:
                for other in members:
                    adjacency[centre][other] = _CONJUGATED_TERMINAL
                    adjacency[other][centre] = _CONJUGATED_TERMINAL
    labels = [(elements[int(a)], int(hydrogens[a])) for a in atoms]
    return labels, adjacency


def _refine(labels, adjacency) -> list[int]:
    """Colour refinement: stable colours, equal for atoms that automorphisms can swap."""
    n = len(labels)
    index = {key: c for c, key in enumerate(sorted(set(labels)))}
    colours = [index[key] for key in labels]
    n_colours = len(index)
    while True:
        keys = [
            (colours[i], tuple(sorted((bond, colours[j]) for j, bond in adjacency[i].items())))
            for i in range(n)
        ]
        index = {key: c for c, key in enumerate(sorted(set(keys)))}
        colours = [index[key] for key in keys]
        if len(index) == n_colours:
            return colours
        n_colours = len(index)


def _search_order(colours, adjacency) -> list[int]:
    """Breadth-first order, each component from its atom of the rarest colour."""
    n = len(colours)
    count = np.bincount(np.asarray(colours, dtype=np.int64), minlength=1) if n else []
    seen = [False] * n
    order: list[int] = []
    for start in sorted(range(n), key=lambda i: (count[colours[i]], i)):
        if seen[start]:
            continue
        seen[start] = True
        queue = deque([start])
        while queue:
            i = queue.popleft()
            order.append(i)
            for j in sorted(adjacency[i], key=lambda j: (count[colours[j]], j)):
                if not seen[j]:
                    seen[j] = True
                    queue.append(j)
    return order


def _enumerate(labels, adjacency, max_count: int):
    """Every automorphism (up to max_count) by backtracking; identity first."""
    n = len(labels)
    if n == 0:
        return np.zeros((1, 0), dtype=np.int64), False
    colours = _refine(labels, adjacency)
    order = _search_order(colours, adjacency)
    by_colour: dict[int, list[int]] = {}
    for i in range(n):
        by_colour.setdefault(colours[i], []).append(i)
    # For each atom in search order, its neighbours placed before it.
    placed_at = {atom: depth for depth, atom in enumerate(order)}
    earlier = [
        [(j, adjacency[i][j]) for j in adjacency[i] if placed_at[j] < placed_at[i]] for i in order
    ]
    image = [-1] * n
    used = [False] * n
    found: list[list[int]] = []
    capped = False
    # Candidates of each depth, tried in ascending order: the identity comes first.
    stack = [iter(_candidates(0, order, earlier, by_colour, colours, image, used, adjacency))]
    while stack:
        depth = len(stack) - 1
        atom = order[depth]
        if image[atom] >= 0:
            used[image[atom]] = False
            image[atom] = -1
        target = next(stack[-1], None)
        if target is None:
            stack.pop()
            continue
        image[atom] = target
        used[target] = True
        if depth + 1 == n:
            found.append(list(image))
            if len(found) >= max_count:
                # Any untried candidate may lead to another one: say capped then
                # (counting them all would cost what the cap avoids).
                capped = any(next(it, None) is not None for it in stack)
                break
            continue
        stack.append(
            iter(_candidates(depth + 1, order, earlier, by_colour, colours, image, used, adjacency))
        )
    return np.asarray(found, dtype=np.int64), capped


def _candidates(depth, order, earlier, by_colour, colours, image, used, adjacency):
    atom = order[depth]
    out = []
    for target in by_colour[colours[atom]]:
        if used[target]:
            continue
        bonds = adjacency[target]
        if all(bonds.get(image[j]) == label for j, label in earlier[depth]):
            # Equal colours give equal degrees; the mapped neighbours of target
            # must then be exactly the images of atom's mapped neighbours.
            mapped = sum(1 for j in bonds if used[j])
            if mapped == len(earlier[depth]):
                out.append(target)
    return out
