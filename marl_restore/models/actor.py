"""The crew actor: pair scores over components and switches plus HOLD / RETURN, and masking."""

from __future__ import annotations

import torch
from torch import Tensor, nn
from torch.distributions import Categorical

from . import rows
from .graph import PAIR_COLUMNS, SWITCH_DIM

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
    r"""Scores the acting crew's actions.

    * (crew, component): :class:`PairScorer` over [crew context, component embedding, the
      component's travel_10h, est_repair_12h, value_mw, critical, reachable].
    * (crew, switch): a second :class:`PairScorer` over [crew context, embedding of the switch's
      component, the switch features (closed, operable, claimed, travel_10h and the gains of operating it)].
    * HOLD, RETURN: an MLP on the crew context.

    The crew context is ``[acting crew embedding (H), its GRU state (G)]``.

    Shapes: ``ctx`` (B, H + G); ``comp_emb`` (N_c, H), ``comp_x`` (N_c, 21), ``comp_batch`` (N_c,);
    ``sw_emb`` (N_s, H), ``sw_x`` (N_s, 7), ``sw_batch`` (N_s,) -> ``comp_logits`` (N_c,),
    ``sw_logits`` (N_s,), ``special`` (B, 2).
    """

    def __init__(self, hidden: int = 64, ctx_dim: int | None = None, mlp_hidden: int | None = None):
        super().__init__()
        ctx_dim = ctx_dim if ctx_dim is not None else hidden
        mlp_hidden = mlp_hidden or hidden
        self.hidden, self.ctx_dim = hidden, ctx_dim
        self.register_buffer("pair_cols", torch.tensor(PAIR_COLUMNS), persistent=False)
        self.comp = PairScorer(ctx_dim, hidden, len(PAIR_COLUMNS), mlp_hidden)
        self.switch = PairScorer(ctx_dim, hidden, SWITCH_DIM, mlp_hidden)
        self.special = nn.Sequential(nn.Linear(ctx_dim, mlp_hidden), nn.ReLU(), nn.Linear(mlp_hidden, 2))
        self.reset_parameters()

    def reset_parameters(self) -> None:
        self.comp.reset_parameters()
        self.switch.reset_parameters()
        for m in self.special:
            if hasattr(m, "reset_parameters"):
                m.reset_parameters()

    def forward(self, ctx: Tensor, comp_emb: Tensor, comp_x: Tensor, comp_batch: Tensor, sw_emb: Tensor,
                sw_x: Tensor, sw_batch: Tensor) -> tuple[Tensor, Tensor, Tensor]:
        comp_logits = self.comp(ctx, comp_emb, comp_x.index_select(1, self.pair_cols), comp_batch)
        sw_logits = self.switch(ctx, sw_emb, sw_x, sw_batch) if sw_emb.shape[0] else comp_emb.new_zeros(0)
        return comp_logits, sw_logits, self.special(ctx)

    def forward_stack(self, ctx: Tensor, comp_emb: Tensor, comp_x: Tensor, sw_emb: Tensor, sw_x: Tensor) -> Tensor:
        """Stacked form (one feeder): ``ctx`` (B, H + G), ``comp_emb`` (N_c, B, H), ``comp_x``
        (N_c, B, NODE_DIMS["component"]), ``sw_emb`` (S, B, H), ``sw_x`` (S, B, SWITCH_DIM) ->
        logits (B, N_c + S + 2) in the env's action layout ``[components..., switches..., HOLD, RETURN]``."""
        comp = self.comp.forward_stack(ctx, comp_emb, comp_x.index_select(-1, self.pair_cols))
        parts = [comp.T]
        if sw_emb.shape[0]:
            parts.append(self.switch.forward_stack(ctx, sw_emb, sw_x).T)
        parts.append(rows.mlp(self.special, ctx))
        return torch.cat(parts, 1)

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(hidden={self.hidden}, ctx_dim={self.ctx_dim})"


def _ptr(counts: Tensor) -> Tensor:
    return torch.cumsum(counts, 0) - counts


def assemble_actions(comp_logits: Tensor, comp_batch: Tensor, n_comp: Tensor, sw_logits: Tensor, sw_batch: Tensor,
                     n_sw: Tensor, special: Tensor, flat_mask: Tensor | None = None
                     ) -> tuple[Tensor, Tensor, Tensor]:
    """Lay scores out per graph as the env's actions ``[components..., switches..., HOLD, RETURN]``.

    Returns ``logits`` (B, A_max) (padding 0), ``mask`` (B, A_max) bool (padding False; from
    ``flat_mask`` (sum A_b,) when given, else all real actions True) and ``lengths`` (B,) = A_b.
    """
    B = special.shape[0]
    lengths = n_comp + n_sw + 2
    A = int(lengths.max()) if B else 0
    logits = special.new_zeros(B, A)
    c_local = torch.arange(comp_batch.shape[0]) - _ptr(n_comp)[comp_batch]
    logits = logits.index_put((comp_batch, c_local), comp_logits)
    if sw_batch.numel():
        s_local = torch.arange(sw_batch.shape[0]) - _ptr(n_sw)[sw_batch] + n_comp[sw_batch]
        logits = logits.index_put((sw_batch, s_local), sw_logits)
    rows = torch.arange(B)
    hold = n_comp + n_sw
    logits = logits.index_put((rows, hold), special[:, 0]).index_put((rows, hold + 1), special[:, 1])
    mask = torch.zeros(B, A, dtype=torch.bool)
    r = torch.repeat_interleave(rows, lengths)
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
