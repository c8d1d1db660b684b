"""Shared heterogeneous GNN encoder over the decision graph (a :class:`HeteroData` / :class:`Batch`,
or a fixed-topology :class:`~.graph.GraphStack`)."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor, nn
from torch_geometric.nn import GATv2Conv, GINEConv, HeteroConv, SAGEConv

from . import rows
from .graph import CREW_EDGES, EDGE_ATTR_DIM, EDGE_ATTR_TYPES, MESSAGE_EDGE_TYPES, NODE_DIMS, GraphStack

__all__ = ["HeteroEncoder", "NodeMLPEncoder", "ENCODERS", "make_encoder"]

CONVS = ("sage", "gatv2")


class HeteroEncoder(nn.Module):
    r"""Embeds every node of a decision graph.

    Per node type an input ``Linear(NODE_DIMS[t], hidden)``, then ``layers`` rounds of
    ``HeteroConv({edge_type: conv}, aggr="sum")`` over :data:`MESSAGE_EDGE_TYPES` with a residual,
    ReLU and a per-type ``LayerNorm``: ``h_t <- LayerNorm(h_t + ReLU(conv(h)_t))``.

    ``conv="sage"``: ``SAGEConv`` (mean aggregation; the root weight only on the first edge type
    into each node type, since the summed convs would repeat it) on edges without attributes, ``GINEConv``
    (edge_dim 3) on road segments so that closed roads are seen. ``conv="gatv2"``: ``GATv2Conv``
    (``add_self_loops=False``, ``edge_dim=3`` on road segments) on every edge type.

    Nothing depends on the node counts: one set of weights runs on any feeder and crew count.

    :meth:`forward_stack` computes the same embeddings for a :class:`~.graph.GraphStack` with the
    same parameters: SAGE means and GINE sums as sparse-dense products over the whole batch (the
    SAGE linear maps into one node type accumulated into one output), any other convolution through
    PyG on the node-major flattened batch with the topology's cached edge index.

    Args:
        hidden: embedding size H.
        layers: message-passing rounds.
        conv: ``"sage"`` or ``"gatv2"``.
        heads: attention heads for ``"gatv2"`` (concatenated to H, so H % heads == 0).

    Shapes:
        input: ``x_dict`` {t: (N_t, NODE_DIMS[t])}, ``edge_index_dict`` {et: (2, E)},
        ``edge_attr_dict`` {road segment: (E, 3)}. output: {t: (N_t, H)} for
        t in bus, component, road, crew.
    """

    node_types = tuple(NODE_DIMS)

    def __init__(self, hidden: int = 64, layers: int = 2, conv: str = "sage", heads: int = 1):
        super().__init__()
        if conv not in CONVS:
            raise ValueError(f"conv must be one of {CONVS}, got {conv!r}")
        if hidden % heads:
            raise ValueError("hidden must be divisible by heads")
        self.hidden, self.layers, self.conv, self.heads = hidden, layers, conv, heads
        self.inp = nn.ModuleDict({t: nn.Linear(d, hidden) for t, d in NODE_DIMS.items()})
        self.convs = nn.ModuleList()
        self.norms = nn.ModuleList()
        for _ in range(layers):
            seen: set[str] = set()
            convs = {}
            for et in MESSAGE_EDGE_TYPES:  # SAGE: one root weight per destination type is enough
                convs[et] = self._make_conv(et, root=et[2] not in seen)
                seen.add(et[2])
            self.convs.append(HeteroConv(convs, aggr="sum"))
            self.norms.append(nn.ModuleDict({t: nn.LayerNorm(hidden) for t in NODE_DIMS}))
        self.reset_parameters()

    def _make_conv(self, edge_type, root: bool = True):
        h = self.hidden
        has_attr = edge_type in EDGE_ATTR_TYPES
        if self.conv == "gatv2":
            return GATv2Conv((h, h), h // self.heads, heads=self.heads, add_self_loops=False,
                             edge_dim=EDGE_ATTR_DIM if has_attr else None)
        if has_attr:
            return GINEConv(nn.Sequential(nn.Linear(h, h), nn.ReLU(), nn.Linear(h, h)), train_eps=True,
                            edge_dim=EDGE_ATTR_DIM)
        return SAGEConv((h, h), h, root_weight=root)

    def reset_parameters(self) -> None:
        for lin in self.inp.values():
            lin.reset_parameters()
        for hc, norms in zip(self.convs, self.norms):
            hc.reset_parameters()
            for n in norms.values():
                n.reset_parameters()

    def forward(self, x_dict: dict[str, Tensor], edge_index_dict: dict, edge_attr_dict: dict | None = None,
                out_types: tuple[str, ...] | None = None) -> dict[str, Tensor]:
        """Embeddings of every node type; with ``out_types``, only those types are exact after the
        last round (its messages into the other types are skipped: an actor that needs component
        and crew embeddings only saves about a quarter of the work on a large feeder)."""
        h = {t: torch.relu(self.inp[t](x_dict[t])) for t in self.node_types}
        ei = {et: edge_index_dict[et] for et in MESSAGE_EDGE_TYPES if et in edge_index_dict}
        ea = {et: edge_attr_dict[et] for et in EDGE_ATTR_TYPES if edge_attr_dict and et in edge_attr_dict}
        for i, (hc, norms) in enumerate(zip(self.convs, self.norms)):
            if out_types is not None and i == len(self.convs) - 1:
                out = self._last_round(hc, h, ei, ea, out_types)
            else:
                out = hc(h, ei, edge_attr_dict=ea) if ea else hc(h, ei)
            h = {t: norms[t](h[t] + torch.relu(out[t])) if t in out else h[t] for t in self.node_types}
        return h

    @staticmethod
    def _last_round(hc: HeteroConv, h: dict, ei: dict, ea: dict, out_types) -> dict[str, Tensor]:
        """``hc(h, ei)`` restricted to the edge types into ``out_types`` (HeteroConv's sum aggregation)."""
        parts: dict[str, list[Tensor]] = {}
        for et, conv in hc.convs.items():
            src, _, dst = et
            if dst not in out_types or et not in ei:
                continue
            x = h[src] if src == dst else (h[src], h[dst])
            y = conv(x, ei[et], edge_attr=ea[et]) if et in ea else conv(x, ei[et])
            parts.setdefault(dst, []).append(y)
        return {t: torch.stack(v).sum(0) if len(v) > 1 else v[0] for t, v in parts.items()}

    def forward_stack(self, s: GraphStack, last: tuple[str, ...] | None = None) -> tuple[dict, dict]:
        """Node embeddings {t: (N_t, B, H)} of a :class:`~.graph.GraphStack` (same math as :meth:`forward`).

        Per destination type, the SAGE convolutions into it give ``sum_i W_i mean_i(x) + W_root x_dst
        + sum of biases``, HeteroConv's sum of ``lin_l(mean) + lin_r(x_dst)``, with each ``W_i`` applied
        on the side of its mean with fewer nodes.

        Args:
            last: the node types the last round updates (default all); the others keep the previous
                round's embeddings until :meth:`finish_stack` (the actor needs only component and
                crew embeddings, the critic all of them).

        Returns:
            The embeddings, and the last round's input (for :meth:`finish_stack`).
        """
        plan = self._stack_plan()
        h = {t: rows.linear(s.x[t], w, b).relu_() for t, w, b in plan["inp"]}  # in place: a fresh output
        prev = h
        for i, layer in enumerate(plan["layers"]):
            prev = h
            types = last if last is not None and i == len(plan["layers"]) - 1 else None
            h = self._round(layer, h, s, types)
        return h, prev

    def finish_stack(self, s: GraphStack, h: dict, prev: dict, types: tuple[str, ...]) -> dict:
        """``h`` of a :meth:`forward_stack` with ``last`` given, with the last round of ``types`` done too."""
        done = self._round(self._stack_plan()["layers"][-1], prev, s, types)
        return {t: done[t] if t in types else h[t] for t in self.node_types}

    def _round(self, layer: dict, h: dict, s: GraphStack, types) -> dict:
        """One message-passing round (of the destination types ``types``; None: all)."""
        out = {dst: _into_stack(d, h, s) for dst, d in layer["into"].items() if types is None or dst in types}
        # out[t] is a fresh sum that no backward reads: ReLU in place
        return {t: F.layer_norm(h[t] + out[t].relu_(), (self.hidden,), *layer["norm"][t]) if t in out else h[t]
                for t in self.node_types}

    def _apply(self, fn, *args, **kwargs):
        self.__dict__.pop("_plan", None)  # parameters may be new objects after a move
        return super()._apply(fn, *args, **kwargs)

    def _stack_plan(self) -> dict:
        """The stacked forward's program, built once: the parameters it reads (plain tensors, no module
        lookups per call) and, per layer and destination type, the SAGE means with their weights and
        the other convolutions."""
        plan = self.__dict__.get("_plan")
        if plan is not None:
            return plan
        plan = {"inp": [(t, self.inp[t].weight, self.inp[t].bias) for t in self.node_types], "layers": []}
        for hc, norms in zip(self.convs, self.norms):
            into: dict[str, _Into] = {}
            for et, conv in hc.convs.items():
                d = into.setdefault(et[2], _Into(et[2]))
                et = tuple(et)
                if _plain_sage(conv):
                    d.means.append((et, conv.lin_l.weight, conv.lin_r.weight if conv.root_weight else None))
                    d.biases.append(conv.lin_l.bias)
                elif isinstance(conv, GINEConv) and et in EDGE_ATTR_TYPES and conv.lin is not None:
                    layers = [(m.weight, m.bias) if isinstance(m, nn.Linear) else None for m in conv.nn]
                    if not all(isinstance(m, (nn.Linear, nn.ReLU)) for m in conv.nn):
                        d.others.append(("generic", et, conv))
                    else:
                        d.others.append(("gine", et, (conv.lin.weight, conv.lin.bias, conv.eps, layers)))
                else:
                    d.others.append(("generic", et, conv))
            plan["layers"].append({"into": into, "norm": {t: (n.weight, n.bias, n.eps) for t, n in norms.items()}})
        self.__dict__["_plan"] = plan
        return plan

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, layers={self.layers}, conv={self.conv!r})"


class NodeMLPEncoder(nn.Module):
    r"""The ablation of :class:`HeteroEncoder` without the graph: every node is embedded from its own
    features only, by the same input layer and ``layers`` residual rounds of a per-type MLP instead
    of message passing, ``h_t <- LayerNorm(h_t + ReLU(Linear_t(h_t)))``.

    The actor still scores each component, switch, fuse, section and road segment from that
    target's own embedding and the acting crew's context, so the network runs on any feeder, as the
    GNN does; what it lacks is every relation between nodes (which bus feeds which, where a crew
    stands on the roads, which crews share a node). The critic's pooled means are its only view of
    the whole state.

    Shapes: as :class:`HeteroEncoder` (the edges are accepted and not read).
    """

    node_types = tuple(NODE_DIMS)

    def __init__(self, hidden: int = 64, layers: int = 2):
        super().__init__()
        self.hidden, self.layers = hidden, layers
        self.inp = nn.ModuleDict({t: nn.Linear(d, hidden) for t, d in NODE_DIMS.items()})
        self.mlps = nn.ModuleList(nn.ModuleDict({t: nn.Linear(hidden, hidden) for t in NODE_DIMS}) for _ in range(layers))
        self.norms = nn.ModuleList(nn.ModuleDict({t: nn.LayerNorm(hidden) for t in NODE_DIMS}) for _ in range(layers))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for m in self.modules():
            if m is not self and hasattr(m, "reset_parameters"):
                m.reset_parameters()

    def _rounds(self, h: dict, lin) -> dict:
        for mlps, norms in zip(self.mlps, self.norms):
            h = {t: F.layer_norm(h[t] + lin(h[t], mlps[t]).relu(), (self.hidden,), norms[t].weight, norms[t].bias,
                                 norms[t].eps) for t in self.node_types}
        return h

    def forward(self, x_dict: dict[str, Tensor], edge_index_dict: dict | None = None, edge_attr_dict: dict | None = None,
                out_types: tuple[str, ...] | None = None) -> dict[str, Tensor]:
        h = {t: torch.relu(self.inp[t](x_dict[t])) for t in self.node_types}
        return self._rounds(h, lambda x, m: m(x))

    def forward_stack(self, s: GraphStack, last: tuple[str, ...] | None = None) -> tuple[dict, dict]:
        """Embeddings {t: (N_t, B, H)} of a :class:`~.graph.GraphStack` (row-stable), all of them
        final (``last`` is accepted for :class:`HeteroEncoder`'s interface)."""
        h = {t: rows.linear(s.x[t], self.inp[t].weight, self.inp[t].bias).relu() for t in self.node_types}
        h = self._rounds(h, lambda x, m: rows.linear(x, m.weight, m.bias))
        return h, h

    def finish_stack(self, s: GraphStack, h: dict, prev: dict, types: tuple[str, ...]) -> dict:
        return h

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, layers={self.layers})"


#: ``"gnn"``: :class:`HeteroEncoder`; ``"mlp"``: :class:`NodeMLPEncoder` (no message passing)
ENCODERS = ("gnn", "mlp")


def make_encoder(kind: str, hidden: int, layers: int, conv: str, heads: int) -> nn.Module:
    if kind not in ENCODERS:
        raise ValueError(f"encoder must be one of {ENCODERS}, got {kind!r}")
    return HeteroEncoder(hidden, layers, conv, heads) if kind == "gnn" else NodeMLPEncoder(hidden, layers)


# ---------------------------------------------------------------------------------------------- stacked convs
def _mean(et, x: Tensor, s: GraphStack) -> Tensor:
    """Mean over in-neighbours along ``et`` of source features ``x`` (N_src, B, F) -> (N_dst, B, F)."""
    if et == CREW_EDGES[0]:  # crew -> its road node: mean over the crews at each road node
        rows_, count = s.crew_road_rows(), s.crews_per_road_row()
        total = x.new_zeros(count.shape[0], x.shape[-1]).index_add(0, rows_, x.reshape(-1, x.shape[-1]))
        return (total / count[:, None]).reshape(-1, s.num_graphs, x.shape[-1])
    if et == CREW_EDGES[1]:  # road node -> each crew on it: exactly one neighbour
        return x.reshape(-1, x.shape[-1])[s.crew_road_rows()].reshape(s.n_crews, s.num_graphs, x.shape[-1])
    t = s.topology
    return rows.spmm(t.mean_matrix(et, x.device), x, t.mean_matrix(et, x.device, True) if x.requires_grad else None)


def _plain_sage(conv: nn.Module) -> bool:
    return (isinstance(conv, SAGEConv) and not conv.project and not conv.normalize and str(conv.aggr) == "mean"
            and conv.lin_l.bias is not None and (not conv.root_weight or conv.lin_r.bias is None))


class _Into:
    """The convolutions into one node type of one layer: SAGE means and the others."""

    def __init__(self, dst: str):
        self.dst = dst
        self.means: list = []  # (edge type, W_l, W_r or None)
        self.biases: list = []
        self.others: list = []  # ("gine" | "generic", edge type, parameters or module)

    def bias(self) -> Tensor:
        b = self.biases[0]
        for x in self.biases[1:]:
            b = b + x
        return b


def _into_stack(d: _Into, h: dict, s: GraphStack) -> Tensor:
    """The sum over the edge types into ``d.dst`` of their convolutions' outputs (N_dst, B, H):
    ``sum_i W_i mean_i(x) + W_root x_dst + sum of biases``. Each linear map goes to whichever side
    of its mean has fewer nodes (``W mean(x) = mean(W x)``); the maps applied after the means are
    GEMMs accumulating into one output."""
    out = None
    if d.means:
        feats, weights, later = [], [], []
        n_dst = _n_nodes(d.dst, s)
        for et, w_l, w_r in d.means:
            if _n_nodes(et[0], s) < n_dst:
                later.append((et, w_l))
            else:
                feats.append(_mean(et, h[et[0]], s))
                weights.append(w_l)
            if w_r is not None:
                feats.append(h[d.dst])
                weights.append(w_r)
        if feats:
            out = rows.linear_sum(feats, weights, d.bias())
        for et, w in later:
            y = _mean(et, rows.linear(h[et[0]], w), s)
            out = y + d.bias() if out is None else out + y
    for kind, et, p in d.others:
        y = _gine_stack(p, et, h, s) if kind == "gine" else _generic_stack(p, et, h, s)
        out = y if out is None else out + y
    return out


def _n_nodes(t: str, s: GraphStack) -> int:
    return s.n_crews if t == "crew" else s.topology.n_nodes[t]


def _gine_stack(params, et, h: dict, s: GraphStack) -> Tensor:
    """GINE on road segments: ``nn((1 + eps) x_i + sum_j relu(x_j + lin(e_ji)))``. Edge e and its
    reverse e + n_segments share segment e's attributes: one broadcast add over both halves."""
    lin_w, lin_b, eps, layers = params
    half = rows.linear(s.segment_attr, lin_w, lin_b)  # (n_segments, B, H)
    src, dst = s.topology.edges[et]
    x_src = h[et[0]]
    msg = (x_src[src].reshape(2, *half.shape) + half).relu_().reshape(-1, *half.shape[1:])
    t = s.topology
    out = rows.spmm(t.sum_matrix(et, msg.device), msg, dst.to(msg.device) if msg.requires_grad else None)
    x = torch.addcmul(out, h[et[2]], 1 + eps)
    for layer in layers:
        x = x.relu_() if layer is None else rows.linear(x, *layer)
    return x


def _flat_crew_edges(et, s: GraphStack) -> Tensor:
    B = s.num_graphs
    crew_rows = torch.arange(s.n_crews * B, device=s.crew_node.device)
    road_rows = s.crew_road_rows()
    return torch.stack([crew_rows, road_rows] if et == CREW_EDGES[0] else [road_rows, crew_rows])


def _generic_stack(conv: nn.Module, et, h: dict, s: GraphStack) -> Tensor:
    """Any PyG convolution on the node-major flattened batch (node n of graph b is row n * B + b)."""
    x_src, x_dst = h[et[0]], h[et[2]]
    B = s.num_graphs
    ei = _flat_crew_edges(et, s) if et in CREW_EDGES else s.topology.flat_edge_index(et, B, x_src.device)
    args = [(x_src.reshape(-1, x_src.shape[-1]), x_dst.reshape(-1, x_dst.shape[-1])), ei]
    if et in EDGE_ATTR_TYPES:
        ea = torch.cat([s.segment_attr, s.segment_attr], 0)
        args.append(ea.reshape(-1, ea.shape[-1]))
    return conv(*args).reshape(x_dst.shape[0], B, -1)

