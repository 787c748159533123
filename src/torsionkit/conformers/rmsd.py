"""RMSD after optimal superposition, least over atom permutations (symmetry-aware).

The optimal rotation of one centred point set onto another is Kabsch's
(W. Kabsch, Acta Cryst. A32, 922, 1976; A34, 827, 1978): with H = B^T A and
singular values s1 >= s2 >= s3 of H, the least sum of squared distances is
|A|^2 + |B|^2 - 2 (s1 + s2 + d s3), d = sign(det H), so that the rotation is
proper (no reflection). Permuting atoms does not move the centroid, so every
permutation is scored from one centring. The closed form subtracts nearly
equal numbers for nearly identical structures, so an RMSD near zero comes out
to within ~1e-8 nm (square root of machine epsilon times the size), far below
any pruning threshold. Lengths are nm.
"""

from __future__ import annotations

import numpy as np

from torsionkit._validation import as_coordinates
from torsionkit.errors import InputError

__all__ = [
    "atom_classes",
    "class_radii",
    "kabsch_rmsd",
    "pair_rmsd",
    "rmsd_lower_bound",
    "symmetric_rmsd",
]

# Permuted copies scored per numpy call: bounds memory to ~ this x n_atoms x 24 bytes.
_BLOCK = 4096


def kabsch_rmsd(reference, others) -> np.ndarray:
    """RMSD of each of `others` to `reference` after optimal superposition, nm.

    Parameters
    ----------
    reference : array_like, shape (n, 3)
        Coordinates, nm.
    others : array_like, shape (n, 3) or (K, n, 3)
        Coordinates of the same n atoms, nm.

    Returns
    -------
    ndarray of float64, shape (K,)

    Raises
    ------
    ValueError
        If the arrays are not finite coordinates of the same atoms.
    """
    return symmetric_rmsd(reference, others, None)


def symmetric_rmsd(reference, others, permutations=None) -> np.ndarray:
    """Least RMSD over `permutations` of each of `others` to `reference`, nm.

    Each of `others` is superposed on `reference` (translation and proper
    rotation, Kabsch) once per permutation; the least RMSD is returned.

    Parameters
    ----------
    reference : array_like, shape (n, 3)
        Coordinates, nm.
    others : array_like, shape (n, 3) or (K, n, 3)
        Coordinates of the same n atoms, nm.
    permutations : array_like of int, shape (P, n), optional
        Atom ``i`` of `reference` is compared with atom ``permutations[p, i]``
        of the other; e.g. ``automorphisms(mol).permutations``. Default: the
        identity only (plain Kabsch RMSD).

    Returns
    -------
    ndarray of float64, shape (K,)

    Raises
    ------
    ValueError
        If the arrays are not finite coordinates of the same atoms, or a
        permutation row is not a permutation of ``range(n)``.
    """
    ref = as_coordinates(reference, "reference", allow_frames=False).astype(np.float64)
    other = as_coordinates(others, "others").astype(np.float64)
    if other.ndim == 2:
        other = other[None]
    n = ref.shape[0]
    if other.shape[1] != n:
        raise InputError(f"others has {other.shape[1]} atoms, reference has {n}")
    if permutations is None:
        perms = np.arange(n, dtype=np.int64)[None]
    else:
        perms = np.asarray(permutations, dtype=np.int64).reshape(-1, n)
        if perms.shape[0] == 0 or not np.array_equal(
            np.sort(perms, axis=1), np.broadcast_to(np.arange(n), perms.shape)
        ):
            raise InputError("permutations must be rows that each permute range(n_atoms)")
    if n == 0:
        return np.zeros(other.shape[0])
    a = ref - ref.mean(axis=0)
    b = other - other.mean(axis=1, keepdims=True)
    return _least_rmsd(a, b, perms)


def atom_classes(permutations) -> np.ndarray:
    """Label of each atom's class: atoms that some permutation maps one onto the other.

    Parameters
    ----------
    permutations : array_like of int, shape (P, n)

    Returns
    -------
    ndarray of int64, shape (n,)
        Equal labels for atoms joined by ``i -> permutations[p, i]`` for any p;
        every permutation maps each class onto itself.
    """
    perms = np.asarray(permutations, dtype=np.int64)
    n = perms.shape[1]
    parent = np.arange(n)

    def root(i):
        while parent[i] != i:
            parent[i] = parent[parent[i]]
            i = parent[i]
        return i

    for row in perms:
        for i, j in zip(range(n), row.tolist(), strict=True):
            a, b = root(i), root(j)
            if a != b:
                parent[max(a, b)] = min(a, b)
    return np.array([root(i) for i in range(n)], dtype=np.int64)


def class_radii(xyz, classes) -> np.ndarray:
    """Each structure's distances to its centroid, sorted within each atom class, nm.

    Parameters
    ----------
    xyz : ndarray, shape (K, n, 3) or (n, 3)
    classes : ndarray of int64, shape (n,)
        From :func:`atom_classes`.

    Returns
    -------
    ndarray of float64, shape (K, n)
        Classes in ascending label order, each sorted ascending.
    """
    xyz = np.asarray(xyz, dtype=np.float64)
    xyz = xyz[None] if xyz.ndim == 2 else xyz
    classes = np.asarray(classes)
    order = np.argsort(classes, kind="stable")
    radii = np.linalg.norm(xyz - xyz.mean(axis=1, keepdims=True), axis=2)[:, order]
    # One sort keeps the classes apart once each is lifted above the one before.
    step = 1.0 + radii.max(initial=0.0)
    lift = np.cumsum(np.r_[0.0, np.diff(classes[order]) != 0]) * step
    return np.sort(radii + lift, axis=1) - lift


def rmsd_lower_bound(reference, others, classes) -> np.ndarray:
    """A lower bound of :func:`symmetric_rmsd`, from distances to the centroid, nm.

    Superposition keeps each atom's distance to the centroid (and moving an
    atom by d changes that distance by at most d); a permutation that maps
    each class (:func:`atom_classes`) onto itself pairs distances within
    classes, and pairing them in sorted order is the closest any can do.
    O(n log n) per structure and no SVD, so pruning can skip the conformers
    that cannot be within a threshold.

    Parameters
    ----------
    reference : ndarray, shape (n, 3)
    others : ndarray, shape (K, n, 3)
    classes : ndarray of int64, shape (n,)

    Returns
    -------
    ndarray of float64, shape (K,)
    """
    a = class_radii(reference, classes)
    b = class_radii(others, classes)
    return np.sqrt(np.mean((b - a) ** 2, axis=1))


def pair_rmsd(xyz: np.ndarray, first, second, perms: np.ndarray) -> np.ndarray:
    """Least Kabsch RMSD over perms of each pair ``(xyz[first[k]], xyz[second[k]])``, nm.

    All pairs and permutations are scored in a few vectorised calls (one
    batched SVD per block), instead of one call per structure.

    Parameters
    ----------
    xyz : ndarray of float64, shape (K, n, 3)
        Structures, each centred on its centroid.
    first, second : array_like of int, shape (M,)
        The pairs, as indices into `xyz`; atom ``i`` of ``xyz[first[k]]`` is
        compared with atom ``perms[p, i]`` of ``xyz[second[k]]``.
    perms : ndarray of int64, shape (P, n)

    Returns
    -------
    ndarray of float64, shape (M,)
    """
    first = np.asarray(first, dtype=np.int64)
    second = np.asarray(second, dtype=np.int64)
    n = xyz.shape[1]
    if n == 0 or first.size == 0:
        return np.zeros(first.size)
    norms = np.einsum("kij,kij->k", xyz, xyz)
    squares = norms[first] + norms[second]
    n_perms = perms.shape[0]
    best = np.full(first.size, np.inf)
    per_block = max(1, _BLOCK // n_perms)
    for start in range(0, first.size, per_block):
        rows = slice(start, start + per_block)
        for p0 in range(0, n_perms, _BLOCK):
            block = perms[p0 : p0 + _BLOCK]
            # h[m, p] = B_m[perm_p]^T A_m
            h = np.matmul(xyz[second[rows]][:, block].transpose(0, 1, 3, 2), xyz[first[rows], None])
            best[rows] = np.minimum(best[rows], np.min(squares[rows, None] - 2.0 * _trace(h), 1))
    return np.sqrt(np.maximum(best, 0.0) / n)


def _trace(h: np.ndarray) -> np.ndarray:
    """s1 + s2 + sign(det h) s3 of each 3 x 3 matrix of h (..., 3, 3): Kabsch's proper trace."""
    s = np.linalg.svd(h, compute_uv=False)
    d = np.sign(np.linalg.det(h))
    d[d == 0] = 1.0
    return s[..., 0] + s[..., 1] + d * s[..., 2]


def _least_rmsd(a: np.ndarray, b: np.ndarray, perms: np.ndarray) -> np.ndarray:
    """Least Kabsch RMSD over perms; a (n, 3) and b (K, n, 3) centred, float64."""
    k, n = b.shape[0], a.shape[0]
    if n == 0:
        return np.zeros(k)
    squares = np.einsum("ij,ij->", a, a) + np.einsum("kij,kij->k", b, b)
    best = np.full(k, np.inf)
    per_block = max(1, _BLOCK // max(k, 1))
    for start in range(0, perms.shape[0], per_block):
        block = perms[start : start + per_block]
        # h[k, p] = B_k[perm_p]^T A
        h = np.matmul(b[:, block].transpose(0, 1, 3, 2), a)
        best = np.minimum(best, np.min(squares[:, None] - 2.0 * _trace(h), axis=1))
    return np.sqrt(np.maximum(best, 0.0) / n)
