"""Shortest paths on the open-road graph, cached per road state.

Travel time follows the paper's eq. (travel): ``tau = rho_t * d_open / v``, with ``d_open`` the
shortest effective distance over open segments (locals count ``1 / LOCAL_SPEED_FACTOR`` times
their length) plus the straight off-road legs at both ends.
"""

from __future__ import annotations

import numpy as np
from scipy.sparse.csgraph import dijkstra

__all__ = ["Router"]


class Router:
    """Distances and paths over the currently open road segments."""

    def __init__(self, roads):
        self.roads = roads
        self.open = np.ones(roads.n_edges, bool)
        self._eff = roads.effective_length_km
        self._version = 0
        self._adj = roads.adjacency(self.open)
        self._cache: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        # edge lookup for path -> driven km
        e = roads.edges
        self._edge_of = {}
        for k, (a, b) in enumerate(e):
            self._edge_of[(int(a), int(b))] = k
            self._edge_of[(int(b), int(a))] = k

    @property
    def version(self) -> int:
        return self._version

    def set_open(self, open_mask: np.ndarray) -> None:
        open_mask = np.asarray(open_mask, bool)
        if np.array_equal(open_mask, self.open):
            return
        self.open = open_mask.copy()
        self._adj = self.roads.adjacency(self.open)
        self._cache.clear()
        self._version += 1

    def _from(self, node: int) -> tuple[np.ndarray, np.ndarray]:
        hit = self._cache.get(node)
        if hit is None:
            dist, pred = dijkstra(self._adj, directed=False, indices=int(node), return_predecessors=True)
            hit = (dist, pred)
            self._cache[node] = hit
        return hit

    def distances_km(self, node: int) -> np.ndarray:
        """Effective distance from ``node`` to every road node (inf where cut off)."""
        return self._from(node)[0]

    def path(self, a: int, b: int) -> list[int]:
        """Node sequence of the shortest open path from ``a`` to ``b`` (empty if unreachable)."""
        dist, pred = self._from(a)
        if not np.isfinite(dist[b]):
            return []
        out = [int(b)]
        while out[-1] != a:
            out.append(int(pred[out[-1]]))
        return out[::-1]

    def path_profile(self, nodes: list[int]) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Cumulative effective and real km along a node path, and the segment indices."""
        segs = [self._edge_of[(nodes[i], nodes[i + 1])] for i in range(len(nodes) - 1)]
        eff = np.r_[0.0, np.cumsum(self._eff[segs])] if segs else np.zeros(1)
        real = np.r_[0.0, np.cumsum(self.roads.length_km[segs])] if segs else np.zeros(1)
        return eff, real, segs
