"""From crews' observations to model input: one :class:`HeteroData` decision graph, or a
fixed-topology :class:`GraphStack` of many decisions on one feeder.

Node types (``x`` feature sizes in :data:`NODE_DIMS`):

* ``bus`` (n_buses, 4): the observation's ``bus`` block.
* ``component`` (n_components, .): the ``component`` block, then the ``switch`` features and an
  is-switch flag, then the ``fuse`` features and an is-fuse flag (zeros on components that stand
  for no device; a device's component is where its crew goes).
* ``road`` (n_road_nodes, 3): the ``road`` block.
* ``crew`` (K, .): the ``crew`` block; ``data["crew"].self_index`` (1,) is the acting crew.
* the action targets beside components, not embedded by the encoder (the actor scores them):
  ``switch`` (S, SWITCH_DIM + 1), ``fuse`` (F, FUSE_DIM + 1) and ``section`` (P, SECTION_DIM + 1):
  the block, then 1 where the target has a component (``(kind, "is", "component")`` maps each to
  it; the first component of a section, 0 and flag 0 where it has none); ``segment``
  (n_road_segments, EDGE_ATTR_DIM): the ``road_edge`` block, with ``("segment", "from", "road")``
  and ``("segment", "to", "road")`` to its end nodes. Kept as node types so that batching offsets
  the maps.

Edge types (all ``edge_index`` (2, E) int64): the static ones of ``graph_edges()`` plus reverses
``("bus", "rev_on", "component")`` and ``("road", "rev_at", "component")``; the dynamic
``("crew", "at", "road")`` and ``("road", "rev_at", "crew")`` from ``crew_node``.
``("road", "segment", "road")`` (both directions) carries ``edge_attr`` (E, 3) = the
``road_edge`` features (open, length_km, arterial), duplicated for both directions.

Graph level: ``global_x`` (1, GLOBAL_DIM) and ``action_mask`` (n_actions,) bool, in the env's
layout ``[components..., switches..., fuses..., sections..., road segments..., HOLD, RETURN]``
(:class:`~marl_restore.sim.crews.ActionLayout`). :meth:`torch_geometric.data.Batch.from_data_list`
concatenates both along dim 0 (``global_x`` -> (B, GLOBAL_DIM), ``action_mask`` -> (sum n_actions,)).

The fixed-topology batch (:meth:`GraphBuilder.stack`): the decisions of one feeder share their
structure (only node features, road-segment attributes and the crew-at-road edges change), so
a :class:`GraphStack` keeps the static edges once per feeder (:class:`Topology`, with the
sparse mean / sum operators of each edge type built on first use) and stacks the features
node-major, ``x[t]`` (N_t, B, NODE_DIMS[t]). Message passing over a static edge type is then one
sparse-dense product for the whole batch, and nothing per decision is built or collated but the
stacked arrays. Both formats hold the same numbers and give the same network outputs (to float
tolerance; ``tests/models/test_stack.py``).
"""

from __future__ import annotations

import hashlib
import warnings
from dataclasses import dataclass, field

import numpy as np
import torch
from torch import Tensor
from torch_geometric.data import Batch, HeteroData

from ..envs.observation import COLUMNS, FEATURES

__all__ = ["GraphBuilder", "GraphStack", "Topology", "NODE_DIMS", "MESSAGE_EDGE_TYPES", "EDGE_ATTR_TYPES", "CREW_EDGES",
           "PAIR_COLUMNS", "SWITCH_DIM", "FUSE_DIM", "SECTION_DIM", "TARGET_KINDS", "SEGMENT_EDGES", "GLOBAL_DIM", "EDGE_ATTR_DIM", "OBS_BLOCKS", "node_batch", "node_counts", "collate",
           "stack_observations", "builder_for"]

N_COMP_FEAT = len(FEATURES["component"])
SWITCH_DIM = len(FEATURES["switch"])
FUSE_DIM = len(FEATURES["fuse"])
SECTION_DIM = len(FEATURES["section"])
GLOBAL_DIM = len(FEATURES["global"])
EDGE_ATTR_DIM = len(FEATURES["road_edge"])
NODE_DIMS = {
    "bus": len(FEATURES["bus"]),
    "component": N_COMP_FEAT + SWITCH_DIM + 1 + FUSE_DIM + 1,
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
#: the action targets anchored on a component, in the action layout's order: (kind, map, feature size)
TARGET_KINDS = (("switch", SWITCH_EDGE, SWITCH_DIM), ("fuse", ("fuse", "is", "component"), FUSE_DIM),
                ("section", ("section", "is", "component"), SECTION_DIM))
#: road segment -> its two end nodes
SEGMENT_EDGES = (("segment", "from", "road"), ("segment", "to", "road"))
_SW0, _FU0 = N_COMP_FEAT, N_COMP_FEAT + SWITCH_DIM + 1
#: the dynamic edge types (crew k -- the road node ``crew_node[k]``); every other message edge type is static
CREW_EDGES = (("crew", "at", "road"), ("road", "rev_at", "crew"))
#: the observation blocks a decision graph is built from (``stack_observations`` stacks these)
OBS_BLOCKS = tuple(FEATURES) + ("crew_node",)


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


def stack_observations(observations: list[dict]) -> dict[str, np.ndarray]:
    """The blocks of B observations stacked batch-first: ``{block: (B, ...)}`` for every block of
    :data:`OBS_BLOCKS`, plus ``action_mask`` (B, n_actions) int8. Accepts the env's
    ``{"observation", "action_mask"}`` dicts."""
    inner = [o["observation"] for o in observations]
    out = {b: np.stack([o[b] for o in inner]) for b in OBS_BLOCKS}
    out["action_mask"] = np.stack([np.asarray(o["action_mask"], np.int8) for o in observations])
    return out


class Topology:
    """The static structure of one feeder's decision graphs, shared by all its :class:`GraphStack` s.

    Holds the static edge indices (as :attr:`GraphBuilder.edges`) and the node counts, and builds
    on first use, per edge type and device, the sparse (CSR) operators of the stacked message
    passing: the mean over in-neighbours ``(N_dst, N_src)`` (entries ``1 / in-degree``), the sum of
    edge messages into their destination ``(N_dst, E)``, and the node-major flattened edge index
    of B graphs for convolutions without a stacked form.

    Args:
        edges: static edge type -> (2, E) int64.
        n_nodes: node type -> count (bus, component, road, switch).
        valid: target kind -> (D,) float32, 1 where the target has a component (see :data:`TARGET_KINDS`).
    """

    def __init__(self, edges: dict, n_nodes: dict[str, int], valid: dict[str, Tensor] | None = None):
        self.edges = edges
        self.n_nodes = dict(n_nodes)
        none = torch.zeros(2, 0, dtype=torch.long)
        self.anchor = {kind: edges.get(et, none)[1].contiguous() for kind, et, _ in TARGET_KINDS}
        self.valid = dict(valid or {})
        self.switch_comp = self.anchor["switch"]
        self.segment_ends = tuple(edges.get(et, none)[1].contiguous() for et in SEGMENT_EDGES)
        self._ops: dict = {}

    @staticmethod
    def _csr(rows: Tensor, cols: Tensor, values: Tensor, shape: tuple[int, int]) -> Tensor:
        # coalesce sums repeated (row, col) entries: a repeated edge counts twice, as in PyG's scatter
        with warnings.catch_warnings():  # torch calls its CSR support "beta"; the products used here are stable
            warnings.simplefilter("ignore", UserWarning)
            coo = torch.sparse_coo_tensor(torch.stack([rows, cols]), values, shape, check_invariants=True)
            csr = coo.coalesce().to_sparse_csr()
            # int32 indices: the CPU kernel (MKL) takes them as they are instead of converting at every product
            return torch.sparse_csr_tensor(csr.crow_indices().to(torch.int32), csr.col_indices().to(torch.int32),
                                           csr.values(), shape, check_invariants=True)

    def _op(self, key, device, make):
        full = key + (str(device),)
        op = self._ops.get(full)
        if op is None:
            op = self._ops[full] = make().to(device)
        return op

    def mean_matrix(self, et, device="cpu", transpose: bool = False) -> Tensor:
        """(N_dst, N_src) CSR: row i averages node i's in-neighbours over edge type ``et`` (its
        transpose, for the backward pass, with ``transpose``)."""
        def make():
            src, dst = self.edges[et]
            deg = torch.bincount(dst, minlength=self.n_nodes[et[2]]).clamp(min=1).to(torch.float32)
            shape = (self.n_nodes[et[2]], self.n_nodes[et[0]])
            if transpose:
                return self._csr(src, dst, 1.0 / deg[dst], shape[::-1])
            return self._csr(dst, src, 1.0 / deg[dst], shape)
        return self._op(("mean", et, transpose), device, make)

    def sum_matrix(self, et, device="cpu", transpose: bool = False) -> Tensor:
        """(N_dst, E) CSR of ones: row i sums the messages of the edges into node i (its transpose
        with ``transpose``)."""
        def make():
            dst = self.edges[et][1]
            E = dst.shape[0]
            if transpose:
                return self._csr(torch.arange(E), dst, torch.ones(E), (E, self.n_nodes[et[2]]))
            return self._csr(dst, torch.arange(E), torch.ones(E), (self.n_nodes[et[2]], E))
        return self._op(("sum", et, transpose), device, make)

    def flat_edge_index(self, et, n_graphs: int, device="cpu") -> Tensor:
        """(2, E * B) edge index of B stacked graphs flattened node-major (node n of graph b is row
        ``n * B + b``), edges ordered edge-major (edge e of graph b is column ``e * B + b``)."""
        flat = [k for k in self._ops if k[0] == "flat"]
        if len(flat) > 64:  # bounded: batch sizes vary
            for k in flat:
                del self._ops[k]
        return self._op(("flat", et, n_graphs), device,
                        lambda: (self.edges[et][:, :, None] * n_graphs + torch.arange(n_graphs)).reshape(2, -1))


@dataclass
class GraphStack:
    """B decision graphs of one feeder and crew count, node features stacked node-major.

    Attributes:
        topology: the feeder's static structure.
        x: node type -> (N_t, B, NODE_DIMS[t]) float32 (bus, component, road, crew), as
            :meth:`GraphBuilder.build` lays out ``x`` of each node type.
        targets: target kind -> (D, B, dim + 1): the ``switch``, ``fuse`` and ``section`` blocks
            with their has-a-component flag, as :meth:`GraphBuilder.build` lays out their ``x``.
        segment_attr: (n_road_segments, B, EDGE_ATTR_DIM): the ``road_edge`` block; the
            ``("road", "segment", "road")`` edge e and its reverse e + n_road_segments share row e.
        crew_node: (K, B) int64 road node of each crew (the ``("crew", "at", "road")`` edges).
        self_index: (B,) int64 the acting crew of each decision.
        global_x: (B, GLOBAL_DIM).
        action_mask: (B, n_actions) bool, in the env's action layout.
    """

    topology: Topology
    x: dict
    targets: dict
    segment_attr: Tensor
    crew_node: Tensor
    self_index: Tensor
    global_x: Tensor
    action_mask: Tensor
    _memo: dict = field(default_factory=dict, repr=False, compare=False)

    @property
    def switch_x(self) -> Tensor:
        """(S, B, SWITCH_DIM + 1) the switch targets."""
        return self.targets["switch"]

    @property
    def num_graphs(self) -> int:
        return int(self.global_x.shape[0])

    @property
    def n_crews(self) -> int:
        return int(self.crew_node.shape[0])

    def crew_road_rows(self) -> Tensor:
        """(K * B,) row ``crew_node[k, b] * B + b`` of each crew's road node in the node-major
        flattened road features (crew k of graph b is row ``k * B + b`` of the crew features)."""
        r = self._memo.get("rows")
        if r is None:
            B = self.num_graphs
            r = self._memo["rows"] = (self.crew_node * B + torch.arange(B, device=self.crew_node.device)).reshape(-1)
        return r

    def crews_per_road_row(self) -> Tensor:
        """(N_road * B,) float32 crews at each road node of each graph, at least 1 (the mean's divisor)."""
        c = self._memo.get("count")
        if c is None:
            n = self.topology.n_nodes["road"] * self.num_graphs
            c = self._memo["count"] = torch.bincount(self.crew_road_rows(), minlength=n).clamp(min=1).to(torch.float32)
        return c

    def to(self, device) -> "GraphStack":
        """A copy on ``device`` (the topology builds its operators per device on first use)."""
        mv = lambda t: t.to(device, non_blocking=True)  # noqa: E731
        return GraphStack(self.topology, {k: mv(v) for k, v in self.x.items()},
                          {k: mv(v) for k, v in self.targets.items()},
                          mv(self.segment_attr), mv(self.crew_node), mv(self.self_index), mv(self.global_x),
                          mv(self.action_mask))


def _node_major(a: np.ndarray) -> Tensor:
    """(B, N, F) -> (N, B, F) contiguous float32 tensor."""
    return torch.from_numpy(np.ascontiguousarray(np.asarray(a, np.float32).transpose(1, 0, 2)))


_BUILDERS: dict = {}


def builder_for(graph_edges: dict, n_crews: int) -> "GraphBuilder":
    """A :class:`GraphBuilder` for these edges and crew count, shared by every caller with equal edges
    (so that a feeder's :class:`Topology` is built once per process, not once per episode)."""
    h = hashlib.blake2b(digest_size=16)
    for k in sorted(graph_edges):
        h.update(repr(k).encode())
        h.update(np.ascontiguousarray(np.asarray(graph_edges[k], dtype=np.int64)).tobytes())
    key = (h.hexdigest(), int(n_crews))
    b = _BUILDERS.get(key)
    if b is None:
        if len(_BUILDERS) >= 32:
            _BUILDERS.pop(next(iter(_BUILDERS)))
        b = _BUILDERS[key] = GraphBuilder(graph_edges, n_crews)
    return b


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
        if rr.shape[1] % 2:
            raise ValueError("road segment edges must list both directions (E, then E reversed)")
        self.n_crews = int(n_crews)
        self.n_road_edges = E = rr.shape[1] // 2
        self.targets, self.valid = {}, {}
        for kind, et, _ in TARGET_KINDS:
            m = ge.get(et, torch.zeros(2, 0, dtype=torch.long))
            self.valid[kind] = (m[1] >= 0).to(torch.float32)
            self.targets[kind] = torch.stack([torch.arange(m.shape[1]), m[1].clamp(min=0)])
        sc = self.targets["switch"]
        self.n_switches = sc.shape[1]
        seg = torch.arange(E)
        self.edges = {
            ("bus", "feeder", "bus"): ge[("bus", "feeder", "bus")].contiguous(),
            ("component", "on", "bus"): cb.contiguous(),
            ("bus", "rev_on", "component"): cb.flip(0).contiguous(),
            ("component", "at", "road"): cr.contiguous(),
            ("road", "rev_at", "component"): cr.flip(0).contiguous(),
            ("road", "segment", "road"): rr.contiguous(),
            **{et: self.targets[kind].contiguous() for kind, et, _ in TARGET_KINDS},
            SEGMENT_EDGES[0]: torch.stack([seg, rr[0, :E]]),
            SEGMENT_EDGES[1]: torch.stack([seg, rr[1, :E]]),
        }
        self.switch_comp = sc[1].numpy().copy()
        self.anchor_np = {kind: self.targets[kind][1].numpy().copy() for kind in self.targets}
        self.valid_np = {kind: v.numpy().astype(bool) for kind, v in self.valid.items()}
        self.crew_arange = torch.arange(self.n_crews)
        self._topology: Topology | None = None

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}(n_crews={self.n_crews}, n_switches={self.n_switches}, "
                f"n_fuses={self.valid['fuse'].shape[0]}, n_sections={self.valid['section'].shape[0]}, "
                f"n_road_edges={self.n_road_edges})")

    def _component_x(self, comp: np.ndarray, blocks: dict) -> np.ndarray:
        """The component node features, (..., n_c, NODE_DIMS["component"]) for ``comp`` (..., n_c, .)
        and the ``switch`` / ``fuse`` blocks (..., D, .) of the same leading shape."""
        cx = np.zeros(comp.shape[:-1] + (NODE_DIMS["component"],), np.float32)
        cx[..., :N_COMP_FEAT] = comp
        for kind, start, dim in (("switch", _SW0, SWITCH_DIM), ("fuse", _FU0, FUSE_DIM)):
            ok = self.valid_np[kind]
            if ok.any():
                at = self.anchor_np[kind][ok]
                cx[..., at, start:start + dim] = np.asarray(blocks[kind], np.float32)[..., ok, :]
                cx[..., at, start + dim] = 1.0
        return cx

    def _target_x(self, kind: str, dim: int, block) -> np.ndarray:
        """(..., D, dim + 1): a target block and its has-a-component flag."""
        a = np.asarray(block, np.float32)
        D = self.valid_np[kind].shape[0]
        if a.size == 0:
            a = a.reshape(a.shape[:-2] + (0, dim)) if a.ndim >= 2 else a.reshape(0, dim)
        if a.shape[-2] != D:
            raise ValueError(f"observation has {a.shape[-2]} {kind} rows, the feeder's graph has {D}")
        flag = np.broadcast_to(self.valid_np[kind][:, None], a.shape[:-1] + (1,)).astype(np.float32)
        return np.concatenate([a, flag], -1)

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
        comp = np.asarray(o["component"], np.float32)
        targets = {kind: self._target_x(kind, dim, o[kind]) for kind, _, dim in TARGET_KINDS}
        cx = self._component_x(comp, o)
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
        for kind, a in targets.items():
            d[kind].x = torch.from_numpy(a)
        d["segment"].x = road_edge
        for et, ei in self.edges.items():
            d[et].edge_index = ei
        d["road", "segment", "road"].edge_attr = torch.cat([road_edge, road_edge], 0)
        d["crew", "at", "road"].edge_index = cra
        d["road", "rev_at", "crew"].edge_index = cra.flip(0)
        d.global_x = torch.from_numpy(np.asarray(o["global"], dtype=np.float32).reshape(1, -1))
        d.action_mask = torch.from_numpy(np.asarray(action_mask).astype(bool))
        return d

    def topology(self, n_nodes: dict[str, int]) -> Topology:
        """The feeder's :class:`Topology` (built once; ``n_nodes`` from the observation's block shapes)."""
        t = self._topology
        if t is None or t.n_nodes != n_nodes:
            t = self._topology = Topology(self.edges, n_nodes, self.valid)
        return t

    def stack(self, observations: list[dict], agent_indices) -> GraphStack:
        """B decisions as one :class:`GraphStack` (the env's observations and the acting crews)."""
        return self.stack_arrays(stack_observations(observations), agent_indices)

    def stack_arrays(self, blocks: dict[str, np.ndarray], agent_indices) -> GraphStack:
        """A :class:`GraphStack` from observation blocks stacked batch-first (:func:`stack_observations`)."""
        comp = np.asarray(blocks["component"], np.float32)
        B, n_c = comp.shape[0], comp.shape[1]
        crew = blocks["crew"]
        if crew.shape[1] != self.n_crews:
            raise ValueError(f"observation has {crew.shape[1]} crews, builder expects {self.n_crews}")
        tb = {kind: np.asarray(blocks[kind], np.float32).reshape(B, self.valid_np[kind].shape[0], dim)
              for kind, _, dim in TARGET_KINDS}
        cx = np.ascontiguousarray(self._component_x(comp, tb).transpose(1, 0, 2))
        targets = {kind: _node_major(self._target_x(kind, dim, tb[kind])) for kind, _, dim in TARGET_KINDS}
        x = {"bus": _node_major(blocks["bus"]), "component": torch.from_numpy(cx), "road": _node_major(blocks["road"]),
             "crew": _node_major(crew)}
        n_nodes = {"bus": x["bus"].shape[0], "component": n_c, "road": x["road"].shape[0], "switch": self.n_switches}
        mask = np.asarray(blocks["action_mask"])
        return GraphStack(
            topology=self.topology(n_nodes), x=x, targets=targets,
            segment_attr=_node_major(blocks["road_edge"]),
            crew_node=torch.from_numpy(np.ascontiguousarray(np.asarray(blocks["crew_node"]).T.astype(np.int64))),
            self_index=torch.as_tensor(np.asarray(agent_indices, dtype=np.int64).reshape(B)),
            global_x=torch.from_numpy(np.ascontiguousarray(np.asarray(blocks["global"], np.float32).reshape(B, -1))),
            action_mask=torch.from_numpy(mask.astype(bool)))
