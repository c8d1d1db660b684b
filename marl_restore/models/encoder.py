"""Shared heterogeneous GNN encoder over the decision graph."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch_geometric.nn import GATv2Conv, GINEConv, HeteroConv, SAGEConv

from .graph import EDGE_ATTR_DIM, EDGE_ATTR_TYPES, MESSAGE_EDGE_TYPES, NODE_DIMS

__all__ = ["HeteroEncoder"]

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

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, layers={self.layers}, conv={self.conv!r})"
