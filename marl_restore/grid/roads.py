"""The road graph of a feeder's service territory.

A deterministic street network: a jittered grid (spacing ``spacing_km``) over the bounding box
of buses and depots plus a margin, with every ``arterial_every``-th row and column an arterial
and a share of local blocks removed (dead ends and detours), keeping the graph connected.
Grid streets give network distances about 1.2-1.3 times the straight line, the circuity that
road studies report (Newell 1980; O'Sullivan 1996: 1.21-1.23).

Segments have a length and a class (``arterial`` or ``local``). Class matters twice: crews
drive locals at ``LOCAL_SPEED_FACTOR`` of their speed, and locals are tree-lined (forested)
for wind closures. Every component and depot attaches to its nearest road node; the last leg
from the node to the asset is off the graph and added as a straight line.

The layout is drawn from a generator seeded by the feeder name, so it is the same on every
run and machine and never touches a global RNG.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

__all__ = ["RoadGraph", "build_road_graph", "ROAD_CLASSES", "LOCAL_SPEED_FACTOR"]

ROAD_CLASSES = ("arterial", "local")
#: crews drive local streets at this fraction of their open-road speed
LOCAL_SPEED_FACTOR = 0.7
SPEED_FACTOR = np.array([1.0, LOCAL_SPEED_FACTOR])


@dataclass(frozen=True, eq=False)
class RoadGraph:
    """Road nodes and undirected segments.

    Attributes:
        xy_km: node coordinates, (n_nodes, 2).
        edges: (n_edges, 2) node index pairs, ``i < j``.
        length_km: segment lengths, (n_edges,).
        road_class: index into :data:`ROAD_CLASSES`, (n_edges,).
        component_node: nearest road node of each component.
        component_leg_km: straight-line distance from that node to the component.
        depot_node / depot_leg_km: the same for depots.
    """

    xy_km: np.ndarray
    edges: np.ndarray
    length_km: np.ndarray
    road_class: np.ndarray
    component_node: np.ndarray
    component_leg_km: np.ndarray
    depot_node: np.ndarray
    depot_leg_km: np.ndarray

    @property
    def n_nodes(self) -> int:
        return len(self.xy_km)

    @property
    def n_edges(self) -> int:
        return len(self.edges)

    @property
    def midpoints_km(self) -> np.ndarray:
        return 0.5 * (self.xy_km[self.edges[:, 0]] + self.xy_km[self.edges[:, 1]])

    @property
    def effective_length_km(self) -> np.ndarray:
        """Length divided by the class speed factor: the distance ``d`` of ``tau = rho d / v``."""
        return self.length_km / SPEED_FACTOR[self.road_class]

    def adjacency(self, open_mask: np.ndarray | None = None) -> sp.csr_matrix:
        """Symmetric CSR matrix of effective lengths over open segments."""
        keep = np.ones(self.n_edges, bool) if open_mask is None else np.asarray(open_mask, bool)
        e = self.edges[keep]
        w = self.effective_length_km[keep]
        n = self.n_nodes
        return sp.csr_matrix((np.r_[w, w], (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))

    def nearest_node(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xy = np.atleast_2d(xy)
        d = np.linalg.norm(xy[:, None, :] - self.xy_km[None, :, :], axis=2)
        idx = d.argmin(axis=1)
        return idx, d[np.arange(len(xy)), idx]


def _seed(name: str) -> int:
    return int.from_bytes(hashlib.sha256(f"roads:{name}".encode()).digest()[:8], "little")


def build_road_graph(feeder, spacing_km: float | None = None, margin_km: float = 0.5,
                     arterial_every: int = 3, removed_share: float = 0.12) -> RoadGraph:
    """Build the deterministic road graph of ``feeder`` (see the module docstring)."""
    across = feeder.settings.territory_across_km
    if spacing_km is None:
        spacing_km = feeder.settings.road_spacing_km or across / 10.0
    spacing = max(0.2, spacing_km)
    pts = np.vstack([feeder.bus_xy_km, np.array([[d.x_km, d.y_km] for d in feeder.depots])])
    lo, hi = pts.min(0) - margin_km, pts.max(0) + margin_km
    nx_ = int(np.ceil((hi[0] - lo[0]) / spacing)) + 1
    ny_ = int(np.ceil((hi[1] - lo[1]) / spacing)) + 1
    rng = np.random.default_rng(_seed(feeder.name))
    gx, gy = np.meshgrid(np.arange(nx_), np.arange(ny_), indexing="ij")
    xy = np.stack([lo[0] + gx.ravel() * spacing, lo[1] + gy.ravel() * spacing], axis=1)
    xy = xy + rng.uniform(-0.15, 0.15, size=xy.shape) * spacing
    node = lambda i, j: i * ny_ + j  # noqa: E731
    edges, cls = [], []
    for i in range(nx_):
        for j in range(ny_):
            if i + 1 < nx_:  # horizontal segment along row j
                edges.append((node(i, j), node(i + 1, j)))
                cls.append(0 if j % arterial_every == 0 else 1)
            if j + 1 < ny_:  # vertical segment along column i
                edges.append((node(i, j), node(i, j + 1)))
                cls.append(0 if i % arterial_every == 0 else 1)
    edges = np.array(edges, dtype=np.int64)
    cls = np.array(cls, dtype=np.int64)
    keep = np.ones(len(edges), bool)
    n = len(xy)
    for e in rng.permutation(np.flatnonzero(cls == 1)):
        if keep.sum() <= (1.0 - removed_share) * len(edges):
            break
        keep[e] = False
        m = edges[keep]
        adj = sp.csr_matrix((np.ones(len(m)), (m[:, 0], m[:, 1])), shape=(n, n))
        if connected_components(adj, directed=False)[0] > 1:
            keep[e] = True
    edges, cls = edges[keep], cls[keep]
    length = np.linalg.norm(xy[edges[:, 0]] - xy[edges[:, 1]], axis=1)
    graph = RoadGraph(xy, edges, length, cls, np.zeros(0, np.int64), np.zeros(0), np.zeros(0, np.int64),
                      np.zeros(0))
    cnode, cleg = graph.nearest_node(feeder.components.xy_km)
    dnode, dleg = graph.nearest_node(np.array([[d.x_km, d.y_km] for d in feeder.depots]))
    return RoadGraph(xy, edges, length, cls, cnode, cleg, dnode, dleg)
