"""The bond graph: adjacency, ring bonds and the two sides of every other bond.

One iterative depth-first search (Tarjan's bridge-finding, R. E. Tarjan,
"A note on finding the bridges of a graph", Inf. Process. Lett. 2, 1974)
labels every bond as a bridge or a ring bond and records the DFS preorder. In
that order the atoms below any tree node form one contiguous run, so the side
of a bridge is a slice of one array and the other side is the rest of the
connected component: two slices, found in O(1) and copied in O(side).
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["BondGraph"]


class BondGraph:
    """Adjacency (CSR), bridges and DFS intervals of an undirected graph.

    Parameters
    ----------
    n_atoms : int
    bonds : ndarray of int64, shape (n_bonds, 2)
        Rows (a, b), a < b, sorted and unique.
    """

    def __init__(self, n_atoms: int, bonds: np.ndarray) -> None:
        self.n_atoms = n_atoms
        ends = np.concatenate([bonds[:, 0], bonds[:, 1]])
        others = np.concatenate([bonds[:, 1], bonds[:, 0]])
        order = np.lexsort((others, ends))
        self.indices = np.ascontiguousarray(others[order], dtype=np.int64)
        counts = np.bincount(ends, minlength=n_atoms)
        self.indptr = np.zeros(n_atoms + 1, dtype=np.int64)
        np.cumsum(counts, out=self.indptr[1:])
        self.degree = counts.astype(np.int64)
        self._search(bonds)

    def neighbors(self, atom: int) -> np.ndarray:
        return self.indices[self.indptr[atom] : self.indptr[atom + 1]]

    def _search(self, bonds: np.ndarray) -> None:
        n = self.n_atoms
        indptr, indices = self.indptr.tolist(), self.indices.tolist()
        pre = [-1] * n
        low = [0] * n
        parent = [-1] * n
        size = [1] * n
        root = [0] * n
        order: list[int] = []
        for start in range(n):
            if pre[start] >= 0:
                continue
            pre[start] = low[start] = len(order)
            order.append(start)
            root[start] = start
            stack = [(start, indptr[start])]
            while stack:
                node, pos = stack[-1]
                if pos < indptr[node + 1]:
                    stack[-1] = (node, pos + 1)
                    nxt = indices[pos]
                    if pre[nxt] < 0:
                        parent[nxt] = node
                        root[nxt] = start
                        pre[nxt] = low[nxt] = len(order)
                        order.append(nxt)
                        stack.append((nxt, indptr[nxt]))
                    elif nxt != parent[node]:
                        low[node] = min(low[node], pre[nxt])
                else:
                    stack.pop()
                    if stack:
                        up = stack[-1][0]
                        low[up] = min(low[up], low[node])
                        size[up] += size[node]
        self.pre = np.array(pre, dtype=np.int64)
        self.size = np.array(size, dtype=np.int64)
        self.root = np.array(root, dtype=np.int64)
        self.order = np.array(order, dtype=np.int64)
        parent_arr = np.array(parent, dtype=np.int64)
        low_arr = np.array(low, dtype=np.int64)
        a, b = bonds[:, 0], bonds[:, 1]
        # A tree edge p -> c is a bridge iff nothing below c reaches above c.
        child = np.where(parent_arr[b] == a, b, np.where(parent_arr[a] == b, a, -1))
        safe = np.where(child >= 0, child, 0)
        above = self.pre[np.maximum(parent_arr[safe], 0)]
        self.is_bridge = (child >= 0) & (low_arr[safe] > above)
        self.child = child

    def side(self, j: int, k: int) -> np.ndarray:
        """Atoms on k's side of the bridge j-k, k included, j not; sorted int64."""
        if self.pre[k] > self.pre[j] and self._below(k, j):
            start = self.pre[k]
            run = self.order[start : start + self.size[k]]
        else:
            # k is above j: its side is the component minus the subtree of j.
            r = self.root[j]
            lo, hi = self.pre[r], self.pre[r] + self.size[r]
            s0, s1 = self.pre[j], self.pre[j] + self.size[j]
            run = np.concatenate([self.order[lo:s0], self.order[s1:hi]])
        return np.sort(run)

    def side_size(self, j: int, k: int) -> int:
        if self.pre[k] > self.pre[j] and self._below(k, j):
            return int(self.size[k])
        return int(self.size[self.root[j]] - self.size[j])

    def _below(self, node: int, anc: int) -> bool:
        return self.pre[anc] <= self.pre[node] < self.pre[anc] + self.size[anc]

    def shortest_cycle(self, j: int, k: int) -> list[int]:
        """Atoms of the smallest ring through bond j-k (a path k ... j without j-k)."""
        prev = {k: -1}
        queue = deque([k])
        while queue:
            node = queue.popleft()
            if node == j:
                break
            for nxt in self.neighbors(node).tolist():
                if node == k and nxt == j:
                    continue
                if nxt not in prev:
                    prev[nxt] = node
                    queue.append(nxt)
        if j not in prev:
            return []
        path = [j]
        while path[-1] != k:
            path.append(prev[path[-1]])
        return path
