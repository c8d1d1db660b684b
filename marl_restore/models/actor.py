"""The crew actor: pair scores over components, switches, fuses, sections and road segments plus HOLD / RETURN, and masking."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.distributions import Categorical

from . import rows
from .graph import EDGE_ATTR_DIM, NODE_DIMS, PAIR_COLUMNS, TARGET_KINDS

__all__ = ["CrewActor", "PairScorer", "assemble_actions", "masked_logits", "masked_distribution", "select_actions"]


class PairScorer(nn.Module):
    r"""MLP over ``[context_b, node_emb_i, pair_feat_i]`` -> one logit per node ``i`` of graph ``b``.

    The first layer is split into three linears (context, embedding, pair features) and summed,
    which equals one ``Linear`` over the concatenation but projects each graph's context once.

    Shapes: ``ctx`` (B, ctx_dim), ``emb`` (N, emb_dim), ``pair`` (N, pair_dim), ``batch`` (N,)
    -> (N,).
    """

    def __init__(self, ctx_dim: int, emb_dim: int, pair_dim: int, hidden: int = 64):
        super().__init__()
        self.ctx_dim, self.emb_dim, self.pair_dim, self.hidden = ctx_dim, emb_dim, pair_dim, hidden
        self.lin_ctx = nn.Linear(ctx_dim, hidden)
        self.lin_emb = nn.Linear(emb_dim, hidden, bias=False)
        self.lin_pair = nn.Linear(pair_dim, hidden, bias=False)
        self.lin2 = nn.Linear(hidden, hidden)
        self.out = nn.Linear(hidden, 1)
        self.reset_parameters()

    def reset_parameters(self) -> None:
        for m in (self.lin_ctx, self.lin_emb, self.lin_pair, self.lin2, self.out):
            m.reset_parameters()

    def forward(self, ctx: Tensor, emb: Tensor, pair: Tensor, batch: Tensor) -> Tensor:
        z = self.lin_ctx(ctx)[batch] + self.lin_emb(emb) + self.lin_pair(pair)
        z = torch.relu(self.lin2(torch.relu(z)))
        return self.out(z).squeeze(-1)

    def forward_stack(self, ctx: Tensor, emb: Tensor, pair: Tensor) -> Tensor:
        """Stacked form: ``ctx`` (B, ctx_dim), ``emb`` (N, B, emb_dim), ``pair`` (N, B, pair_dim) -> (N, B)."""
        z = (rows.linear(ctx, self.lin_ctx.weight, self.lin_ctx.bias)[None] + rows.linear(emb, self.lin_emb.weight)
             + rows.linear(pair, self.lin_pair.weight))
        z = rows.linear(z.relu_(), self.lin2.weight, self.lin2.bias).relu_()  # in place: fresh outputs
        return rows.linear(z, self.out.weight, self.out.bias).squeeze(-1)

    def __repr__(self) -> str:
        return (f"{self.__class__.__name__}(ctx={self.ctx_dim}, emb={self.emb_dim}, pair={self.pair_dim}, "
                f"hidden={self.hidden})")


class CrewActor(nn.Module):
    r"""Scores the acting crew's actions, in the env's action layout.

    * (crew, component): :class:`PairScorer` over [crew context, component embedding, the
      component's travel_10h, est_repair_12h, value_mw, critical, reachable].
    * (crew, switch), (crew, fuse), (crew, section): one :class:`PairScorer` per kind over [crew
      context, embedding of the target's component (zeros where it has none), the target's block
      with its has-a-component flag] (:data:`~.graph.TARGET_KINDS`: operate a switch, re-fuse a
      fuse, patrol a section).
    * (crew, road segment): a :class:`PairScorer` over [crew context, the raw features of the
      segment's two end nodes, the ``road_edge`` block] (clear the road).
    * HOLD, RETURN: an MLP on the crew context.

    The crew context is ``[acting crew embedding (H), its GRU state (G)]``.

    Shapes (one batch of B graphs): ``ctx`` (B, H + G); ``comp_emb`` (N_c, H), ``comp_x``
    (N_c, NODE_DIMS["component"]), ``comp_batch`` (N_c,); ``targets`` kind -> (emb (D, H), x (D, dim + 1),
    batch (D,)); ``segments`` (end features (E, 2 * road dim), x (E, EDGE_ATTR_DIM), batch (E,)) ->
    per-kind logits in the layout's order ``[components, switches, fuses, sections, segments]`` and
    ``special`` (B, 2).
    """

    def __init__(self, hidden: int = 64, ctx_dim: int | None = None, mlp_hidden: int | None = None):
        super().__init__()
        ctx_dim = ctx_dim if ctx_dim is not None else hidden
        mlp_hidden = mlp_hidden or hidden
        self.hidden, self.ctx_dim = hidden, ctx_dim
        self.register_buffer("pair_cols", torch.tensor(PAIR_COLUMNS), persistent=False)
        self.comp = PairScorer(ctx_dim, hidden, len(PAIR_COLUMNS), mlp_hidden)
        self.targets = nn.ModuleDict({kind: PairScorer(ctx_dim, hidden, dim + 1, mlp_hidden)
                                      for kind, _, dim in TARGET_KINDS})
        self.segment = PairScorer(ctx_dim, 2 * NODE_DIMS["road"], EDGE_ATTR_DIM, mlp_hidden)
        self.special = nn.Sequential(nn.Linear(ctx_dim, mlp_hidden), nn.ReLU(), nn.Linear(mlp_hidden, 2))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.comp.reset_parameters()
        self.segment.reset_parameters()
        for m in self.targets.values():
            m.reset_parameters()
        for m in self.special:
            if hasattr(m, "reset_parameters"):
                m.reset_parameters()

    def forward(self, ctx: Tensor, comp_emb: Tensor, comp_x: Tensor, comp_batch: Tensor, targets: dict,
                segments: tuple) -> tuple[list[Tensor], Tensor]:
        out = [self.comp(ctx, comp_emb, comp_x.index_select(1, self.pair_cols), comp_batch)]
        for kind, _, _ in TARGET_KINDS:
            emb, x, batch = targets[kind]
            out.append(self.targets[kind](ctx, emb, x, batch) if emb.shape[0] else comp_emb.new_zeros(0))
        ends, x, batch = segments
        out.append(self.segment(ctx, ends, x, batch) if ends.shape[0] else comp_emb.new_zeros(0))
        return out, self.special(ctx)

    def forward_stack(self, ctx: Tensor, comp_emb: Tensor, comp_x: Tensor, targets: dict, segments: tuple) -> Tensor:
        """Stacked form (one feeder): ``ctx`` (B, H + G), ``comp_emb`` (N_c, B, H), ``comp_x``
        (N_c, B, NODE_DIMS["component"]), ``targets`` kind -> (emb (D, B, H), x (D, B, dim + 1)),
        ``segments`` (ends (E, B, 2 * road dim), x (E, B, EDGE_ATTR_DIM)) -> logits (B, n_actions) in
        the env's action layout."""
        parts = [self.comp.forward_stack(ctx, comp_emb, comp_x.index_select(-1, self.pair_cols)).T]
        for kind, _, _ in TARGET_KINDS:
            emb, x = targets[kind]
            if emb.shape[0]:
                parts.append(self.targets[kind].forward_stack(ctx, emb, x).T)
        ends, x = segments
        if ends.shape[0]:
            parts.append(self.segment.forward_stack(ctx, ends, x).T)
        parts.append(rows.mlp(self.special, ctx))
        return torch.cat(parts, 1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, ctx_dim={self.ctx_dim})"


def _ptr(counts: Tensor) -> Tensor:
    return torch.cumsum(counts, 0) - counts


def assemble_actions(blocks: list[tuple[Tensor, Tensor, Tensor]], special: Tensor, flat_mask: Tensor | None = None
                     ) -> tuple[Tensor, Tensor, Tensor]:
    """Lay scores out per graph as the env's actions ``[block 0..., block 1..., ..., HOLD, RETURN]``.

    Args:
        blocks: per action kind in layout order, ``(logits (N,), batch (N,), counts (B,))`` with the
            nodes of each graph contiguous and in order.
        special: (B, 2) the HOLD and RETURN logits.
        flat_mask: (sum A_b,) the graphs' action masks concatenated.

    Returns ``logits`` (B, A_max) (padding 0), ``mask`` (B, A_max) bool (padding False; from
    ``flat_mask`` when given, else all real actions True) and ``lengths`` (B,) = A_b.
    """
    B = special.shape[0]
    lengths = sum((c for _, _, c in blocks), torch.zeros(B, dtype=torch.long)) + 2
    A = int(lengths.max()) if B else 0
    logits = special.new_zeros(B, A)
    offset = torch.zeros(B, dtype=torch.long)
    for lg, batch, counts in blocks:
        if batch.numel():
            local = torch.arange(batch.shape[0]) - _ptr(counts)[batch] + offset[batch]
            logits = logits.index_put((batch, local), lg)
        offset = offset + counts
    rows_ = torch.arange(B)
    logits = logits.index_put((rows_, offset), special[:, 0]).index_put((rows_, offset + 1), special[:, 1])
    mask = torch.zeros(B, A, dtype=torch.bool)
    r = torch.repeat_interleave(rows_, lengths)
    cols = torch.arange(r.shape[0]) - _ptr(lengths)[r]
    mask[r, cols] = True if flat_mask is None else flat_mask.to(torch.bool)
    return logits, mask, lengths


def masked_logits(logits: Tensor, mask: Tensor, temperature: float = 1.0) -> Tensor:
    """``logits / temperature`` with masked entries at ``finfo.min`` (probability exactly 0)."""
    if temperature <= 0:
        raise ValueError("temperature must be > 0 (use greedy selection for argmax)")
    z = logits / temperature if temperature != 1.0 else logits
    return z.masked_fill(~mask.to(torch.bool), torch.finfo(z.dtype).min)


def masked_distribution(logits: Tensor, mask: Tensor, temperature: float = 1.0) -> Categorical:
    """Categorical over the feasible actions. Shapes: ``logits``, ``mask`` (B, A)."""
    return Categorical(logits=masked_logits(logits, mask, temperature))


def select_actions(logits: Tensor, mask: Tensor, greedy: bool = False, temperature: float = 1.0,
                   generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
    """Actions (B,) long -- argmax when ``greedy``, else sampled (optionally with a generator) --
    and their log-probabilities (B,) under the tempered masked distribution."""
    z = masked_logits(logits, mask, temperature)
    logp = torch.log_softmax(z, -1)
    if greedy:
        a = z.argmax(-1)
    else:
        a = torch.multinomial(logp.exp(), 1, generator=generator).squeeze(-1)
    return a, logp.gather(-1, a[:, None]).squeeze(-1)
