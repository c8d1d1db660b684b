"""From one crew's observation to a heterogeneous decision graph (:class:`HeteroData`).

Node types (``x`` feature sizes in :data:`NODE_DIMS`):

* ``bus`` (n_buses, 4): the observation's ``bus`` block.
* ``component`` (n_components, 16 + 5): the ``component`` block, then the switch features
  (closed, operable, claimed, travel_10h; zeros for non-switch components) and an is-switch flag.
* ``road`` (n_road_nodes, 3): the ``road`` block.
* ``crew`` (K, 21): the ``crew`` block; ``data["crew"].self_index`` (1,) is the acting crew.
* ``switch`` (n_switches, 7): the ``switch`` block. Not embedded by the encoder (its features are
  on its component); kept so that batching offsets the ``("switch", "is", "component")`` map.

Edge types (all ``edge_index`` (2, E) int64): the static ones of ``graph_edges()`` plus reverses
``("bus", "rev_on", "component")`` and ``("road", "rev_at", "component")``; the dynamic
``("crew", "at", "road")`` and ``("road", "rev_at", "crew")`` from ``crew_node``.
``("road", "segment", "road")`` (both directions) carries ``edge_attr`` (E, 3) = the
``road_edge`` features (open, length_km, arterial), duplicated for both directions.

Graph level: ``global_x`` (1, 11) and ``action_mask`` (n_actions,) bool, in the env's layout
``[components..., switches..., HOLD, RETURN]``. :meth:`torch_geometric.data.Batch.from_data_list`
concatenates both along dim 0 (``global_x`` -> (B, 11), ``action_mask`` -> (sum n_actions,)).
"""

from __future__ import annotations

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch, HeteroData

from ..envs.observation import COLUMNS, FEATURES

__all__ = ["GraphBuilder", "NODE_DIMS", "MESSAGE_EDGE_TYPES", "EDGE_ATTR_TYPES", "PAIR_COLUMNS", "SWITCH_DIM",
           "GLOBAL_DIM", "EDGE_ATTR_DIM", "node_batch", "node_counts", "collate"]

N_COMP_FEAT = len(FEATURES["component"])
SWITCH_DIM = len(FEATURES["switch"])
GLOBAL_DIM = len(FEATURES["global"])
EDGE_ATTR_DIM = len(FEATURES["road_edge"])
NODE_DIMS = {
    "bus": len(FEATURES["bus"]),
    "component": N_COMP_FEAT + SWITCH_DIM + 1,
    "road": len(FEATURES["road"]),
    "crew": len(FEATURES["crew"]),
}
#: component feature columns used as (acting crew, component) pair features by the actor
PAIR_COLUMNS = tuple(getattr(COLUMNS["component"], c) for c in
                     ("travel_10h", "est_repair_12h", "value_mw", "critical", "reachable"))
#: edge types the encoder passes messages over
MESSAGE_EDGE_TYPES = (
    ("bus", "feeder", "bus"),
    ("component", "on", "bus"),
    ("bus", "rev_on", "component"),
    ("component", "at", "road"),
    ("road", "rev_at", "component"),
    ("road", "segment", "road"),
    ("crew", "at", "road"),
    ("road", "rev_at", "crew"),
)
#: edge types carrying ``edge_attr`` (EDGE_ATTR_DIM columns)
EDGE_ATTR_TYPES = (("road", "segment", "road"),)
SWITCH_EDGE = ("switch", "is", "component")


def node_batch(store) -> Tensor:
    """Graph index (N,) of each node of a node store (zeros for an unbatched graph)."""
    b = getattr(store, "batch", None)
    if b is not None:
        return b
    return torch.zeros(store.num_nodes, dtype=torch.long)


def node_counts(store, n_graphs: int) -> Tensor:
    """Nodes per graph (B,) of a node store (works for an unbatched graph too)."""
    ptr = getattr(store, "ptr", None)
    if ptr is not None:
        return ptr[1:] - ptr[:-1]
    return torch.full((n_graphs,), store.num_nodes, dtype=torch.long)


def collate(graphs: list[HeteroData]) -> Batch:
    """Batch decision graphs (any mix of feeders and crew counts)."""
    return Batch.from_data_list(graphs)


class GraphBuilder:
    """Turns observations of one feeder into :class:`HeteroData` decision graphs.

    Static edge tensors (and their reverses) are built once here; :meth:`build` only wraps the
    observation arrays and adds the crew-at-road edges.

    Args:
        graph_edges: ``env.unwrapped.graph_edges()`` (edge type -> (2, E) int64 array).
        n_crews: the crew count K of the env (checked against observations).
    """

    def __init__(self, graph_edges: dict, n_crews: int):
        ge = {tuple(k): torch.as_tensor(np.asarray(v, dtype=np.int64)).reshape(2, -1) for k, v in graph_edges.items()}
        cb = ge[("component", "on", "bus")]
        cr = ge[("component", "at", "road")]
        rr = ge[("road", "segment", "road")]
        sc = ge.get(SWITCH_EDGE, torch.zeros(2, 0, dtype=torch.long))
        if rr.shape[1] % 2:
            raise ValueError("road segment edges must list both directions (E, then E reversed)")
        self.n_crews = int(n_crews)
        self.n_road_edges = rr.shape[1] // 2
        self.n_switches = sc.shape[1]
        self.edges = {
            ("bus", "feeder", "bus"): ge[("bus", "feeder", "bus")].contiguous(),
            ("component", "on", "bus"): cb.contiguous(),
            ("bus", "rev_on", "component"): cb.flip(0).contiguous(),
            ("component", "at", "road"): cr.contiguous(),
            ("road", "rev_at", "component"): cr.flip(0).contiguous(),
            ("road", "segment", "road"): rr.contiguous(),
            SWITCH_EDGE: sc.contiguous(),
        }
        self.switch_comp = sc[1].numpy().copy()
        self.crew_arange = torch.arange(self.n_crews)

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}(n_crews={self.n_crews}, n_switches={self.n_switches}, "
                f"n_road_edges={self.n_road_edges})")

    def build(self, observation: dict, agent_index: int, action_mask=None) -> HeteroData:
        """One decision graph.

        Args:
            observation: the env's observation ``{"observation": {...}, "action_mask": ...}``,
                or the inner feature dict with ``action_mask`` given separately.
            agent_index: the acting crew ``k`` (0..K-1).
            action_mask: (n_actions,) mask when ``observation`` is the inner dict.
        """
        if "observation" in observation:
            action_mask = observation["action_mask"] if action_mask is None else action_mask
            observation = observation["observation"]
        if action_mask is None:
            raise ValueError("action_mask is required")
        o = observation
        comp = o["component"]
        n_c = comp.shape[0]
        cx = np.zeros((n_c, NODE_DIMS["component"]), np.float32)
        cx[:, :N_COMP_FEAT] = comp
        if self.n_switches:
            cx[self.switch_comp, N_COMP_FEAT:N_COMP_FEAT + SWITCH_DIM] = o["switch"]
            cx[self.switch_comp, -1] = 1.0
        crew = torch.from_numpy(np.ascontiguousarray(o["crew"], dtype=np.float32))
        K = crew.shape[0]
        if K != self.n_crews:
            raise ValueError(f"observation has {K} crews, builder expects {self.n_crews}")
        nodes = torch.from_numpy(np.asarray(o["crew_node"]).astype(np.int64))
        road_edge = torch.from_numpy(np.ascontiguousarray(o["road_edge"], dtype=np.float32))
        cra = torch.stack([self.crew_arange, nodes])

        d = HeteroData()
        d["bus"].x = torch.from_numpy(np.ascontiguousarray(o["bus"], dtype=np.float32))
        d["component"].x = torch.from_numpy(cx)
        d["road"].x = torch.from_numpy(np.ascontiguousarray(o["road"], dtype=np.float32))
        d["crew"].x = crew
        d["crew"].self_index = torch.tensor([int(agent_index)])
        d["switch"].x = torch.from_numpy(np.ascontiguousarray(o["switch"], dtype=np.float32).reshape(-1, SWITCH_DIM))
        for et, ei in self.edges.items():
            d[et].edge_index = ei
        d["road", "segment", "road"].edge_attr = torch.cat([road_edge, road_edge], 0)
        d["crew", "at", "road"].edge_index = cra
        d["road", "rev_at", "crew"].edge_index = cra.flip(0)
        d.global_x = torch.from_numpy(np.asarray(o["global"], dtype=np.float32).reshape(1, -1))
        d.action_mask = torch.from_numpy(np.asarray(action_mask).astype(bool))
        return d
