"""The communication graph as index arrays (pure).

Robots are indexed 0..n-1 in config order; the virtual reference robot of (2) has
index n and is the only in-neighbour of the leader. An edge j -> i means robot i
listens to robot j (j in N_i) and wants p_i = p_j + offset (objective (5)).
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Graph:
    """Edges sorted by receiving robot (stable), the virtual edge included.

    src, dst: (E,) int indices (src == n for the virtual reference);
    weight: (E,) a_ij > 0; offset: (E, 2) world-frame d_ij in m.
    """

    n: int
    leader: int
    src: np.ndarray
    dst: np.ndarray
    weight: np.ndarray
    offset: np.ndarray

    @classmethod
    def build(cls, n: int, leader: int, edges: list[tuple[int, int, float, tuple[float, float]]]):
        """edges: (src, dst, weight, (dx, dy)) between robot indices, virtual edge excluded."""
        rows = [(n, leader, 1.0, (0.0, 0.0))] + list(edges)
        order = sorted(range(len(rows)), key=lambda e: rows[e][1])
        rows = [rows[e] for e in order]
        return cls(
            n=n,
            leader=leader,
            src=np.array([r[0] for r in rows], dtype=np.int64),
            dst=np.array([r[1] for r in rows], dtype=np.int64),
            weight=np.array([r[2] for r in rows], dtype=float),
            offset=np.array([r[3] for r in rows], dtype=float).reshape(-1, 2),
        )

    def in_edges(self, i: int) -> np.ndarray:
        """Indices (into the edge arrays) of the edges robot i listens on, in order."""
        return np.flatnonzero(self.dst == i)

    def out_neighbors(self, j: int) -> list[int]:
        """Robots that listen to robot j."""
        return sorted(int(i) for i in self.dst[self.src == j])


def bfs_depths(n: int, leader: int, edges: list[tuple[int, int]]) -> list[int | None]:
    """Hop distance from the leader along directed edges (src, dst); None if unreachable."""
    out: list[list[int]] = [[] for _ in range(n)]
    for s, d in edges:
        out[s].append(d)
    depth: list[int | None] = [None] * n
    depth[leader] = 0
    queue = deque([leader])
    while queue:
        s = queue.popleft()
        for d in out[s]:
            if depth[d] is None:
                depth[d] = depth[s] + 1
                queue.append(d)
    return depth
