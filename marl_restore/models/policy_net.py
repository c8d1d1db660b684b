"""The full restoration policy: encoder + per-crew GRU memory + actor + centralized critic.

A forward pass runs in three parts: the encoder (node embeddings; it does not depend on the GRU
state), one GRU step per decision, and the actor and critic heads. On a fixed-topology
:class:`~.graph.GraphStack` they are exposed separately (:meth:`RestorationPolicyNet.encode`,
:meth:`~RestorationPolicyNet.step_memory`, :meth:`~RestorationPolicyNet.decode`) so that a learner
encodes a whole minibatch once, scans the GRU over the recurrent chunks, then runs the heads once.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
from torch import Tensor, nn
from torch_geometric.data import Batch, HeteroData

from . import rows
from .actor import CrewActor, assemble_actions, masked_distribution, select_actions
from .critic import CRITICS, make_critic
from .encoder import ENCODERS, make_encoder
from .graph import GLOBAL_DIM, SEGMENT_EDGES, TARGET_KINDS, GraphStack, node_batch, node_counts
from .memory import MEMORIES, CrewMemory

__all__ = ["Encoding", "PolicyOutput", "RestorationPolicyNet", "ACTOR_TYPES", "ENCODERS", "MEMORIES", "CRITICS"]

#: the node types whose final embeddings the actor reads (the critic pools every type)
ACTOR_TYPES = ("component", "crew")


class PolicyOutput(NamedTuple):
    """``logits`` (B, A_max) raw (padding 0), ``mask`` (B, A_max) bool (masked and padding False),
    ``lengths`` (B,) actions per graph, ``value`` (B,), ``h`` (B, G) the acting crews' new GRU states."""

    logits: Tensor
    mask: Tensor
    lengths: Tensor
    value: Tensor
    h: Tensor


class Encoding(NamedTuple):
    """The GRU-independent part of a forward pass over a :class:`~.graph.GraphStack` of B decisions.

    ``comp_emb`` (N_c, B, H), ``comp_x`` (N_c, B, NODE_DIMS["component"]), ``targets`` kind ->
    (embedding of its component (D, B, H), features (D, B, dim + 1)) for the switch, fuse and section
    targets, ``segments`` (end-node features (E, B, 2 * road dim), ``road_edge`` block (E, B, .)),
    ``crew_self`` (B, H) the acting crew's embedding, ``global_x``
    (B, GLOBAL_DIM), ``pooled`` (B, 4H) the critic's mean embeddings, ``mask`` (B, n_actions) bool.
    An actor-only encoding (``encode(s, value=False)``) has ``pooled`` None and keeps in ``rest``
    what :meth:`RestorationPolicyNet.value_of` needs to finish it.
    """

    comp_emb: Tensor
    comp_x: Tensor
    targets: dict
    segments: tuple
    crew_self: Tensor
    global_x: Tensor
    pooled: Tensor | None
    mask: Tensor
    rest: tuple | None = None

    @property
    def memory_input(self) -> Tensor:
        """The GRU input ``[crew_self, global_x]`` (B, H + GLOBAL_DIM)."""
        return torch.cat([self.crew_self, self.global_x], -1)


class RestorationPolicyNet(nn.Module):
    r"""Actor-critic over decision graphs; one set of weights for any feeder and crew count.

    Per decision ``b`` (acting crew ``k_b``): node embeddings from :class:`HeteroEncoder`; the GRU
    input is ``[crew embedding of k_b, global_x]``; the actor context is
    ``[crew embedding of k_b, new GRU state]``; the critic sees the pooled graph, global_x, the
    crew embedding and the new GRU state.

    Args:
        hidden: encoder / MLP width H.
        layers: message-passing rounds.
        conv: ``"sage"`` or ``"gatv2"``.
        gru_hidden: GRU state size G.
        heads: GATv2 heads.
        encoder: ``"gnn"`` (:class:`~.encoder.HeteroEncoder`, the default) or ``"mlp"``
            (:class:`~.encoder.NodeMLPEncoder`: each node from its own features, no message passing).
        memory: ``"gru"`` (the default) or ``"none"`` (a feed-forward layer of the same width: no
            memory of the crew's past decisions).
        critic: ``"central"`` (MAPPO's, over the pooled graph; the default) or ``"local"`` (IPPO's:
            the acting crew's embedding, memory and the global features only).

    Shapes: ``forward(batch, h)`` with a :class:`HeteroData` or :class:`Batch` of B graphs (any mix
    of feeders), or a :class:`~.graph.GraphStack` of B decisions on one feeder, and ``h`` (B, G) ->
    :class:`PolicyOutput`. On a stack every op is row-stable (:mod:`.rows`): a decision gets the
    same bits whichever other decisions share its batch.
    """

    def __init__(self, hidden: int = 64, layers: int = 2, conv: str = "sage", gru_hidden: int = 128, heads: int = 1,
                 encoder: str = "gnn", memory: str = "gru", critic: str = "central"):
        super().__init__()
        self.hidden, self.layers, self.conv, self.gru_hidden, self.heads = hidden, layers, conv, gru_hidden, heads
        self.encoder_kind, self.memory_kind, self.critic_kind = encoder, memory, critic
        self.encoder = make_encoder(encoder, hidden, layers, conv, heads)
        self.memory = CrewMemory(hidden + GLOBAL_DIM, gru_hidden, memory)
        self.actor = CrewActor(hidden, ctx_dim=hidden + gru_hidden)
        self.critic = make_critic(critic, hidden, gru_hidden)

    def reset_parameters(self) -> None:
        for m in (self.encoder, self.memory, self.actor, self.critic):
            m.reset_parameters()

    def config(self) -> dict:
        c = {"hidden": self.hidden, "layers": self.layers, "conv": self.conv, "gru_hidden": self.gru_hidden,
             "heads": self.heads}
        # the ablations' keys only where they differ: the default network's config (and checkpoints) as before
        for key, value, default in (("encoder", self.encoder_kind, "gnn"), ("memory", self.memory_kind, "gru"),
                                    ("critic", self.critic_kind, "central")):
            if value != default:
                c[key] = value
        return c

    @classmethod
    def from_config(cls, config: dict) -> "RestorationPolicyNet":
        return cls(**config)

    def initial_state(self, n_crews: int, device=None) -> Tensor:
        """Zeros (n_crews, G): every crew's memory at episode start."""
        return self.memory.initial_state(n_crews, device)

    def embed(self, data: HeteroData | Batch) -> dict[str, Tensor]:
        """Node embeddings {t: (N_t, H)}."""
        return self.encoder(data.x_dict, data.edge_index_dict, data.edge_attr_dict)

    # ------------------------------------------------------------------ fixed-topology stacks
    def encode(self, s: GraphStack, value: bool = True) -> Encoding:
        """Everything of a forward pass over ``s`` that does not depend on the GRU state; without
        ``value``, only what the actor needs (the critic's part is left for :meth:`value_of`)."""
        emb, prev = self.encoder.forward_stack(s, None if value else ACTOR_TYPES)
        B = s.num_graphs
        crew_self = emb["crew"][s.self_index, torch.arange(B, device=s.self_index.device)]
        return Encoding(emb["component"], s.x["component"], _stack_targets(s, emb["component"]), _stack_segments(s),
                        crew_self,
                        s.global_x, self.critic.pool_stack(emb) if value else None, s.action_mask,
                        None if value else (s, emb, prev))

    def value_of(self, enc: Encoding, new_h: Tensor) -> Tensor:
        """The critic's values (B,) of an encoding (finishing an actor-only one: the last round of the
        node types the actor does not read, then the pooling)."""
        pooled = enc.pooled
        if pooled is None:
            s, emb, prev = enc.rest
            missing = tuple(t for t in self.encoder.node_types if t not in ACTOR_TYPES)
            pooled = self.critic.pool_stack(self.encoder.finish_stack(s, emb, prev, missing))
        return self.critic.head(pooled, enc.global_x, enc.crew_self, new_h)

    def step_memory(self, x: Tensor, h: Tensor) -> Tensor:
        """One GRU step (row-stable): ``x`` (B, H + GLOBAL_DIM), ``h`` (B, G) -> (B, G)."""
        return self.memory.step(x, h)

    def decode(self, enc: Encoding, new_h: Tensor) -> tuple[Tensor, Tensor | None]:
        """Actor logits (B, n_actions) (raw; mask with ``enc.mask``) and critic values (B,) (None for
        an actor-only encoding) given the new GRU states ``new_h`` (B, G)."""
        ctx = torch.cat([enc.crew_self, new_h], -1)
        logits = self.actor.forward_stack(ctx, enc.comp_emb, enc.comp_x, enc.targets, enc.segments)
        value = self.critic.head(enc.pooled, enc.global_x, enc.crew_self, new_h) if enc.pooled is not None else None
        return logits, value

    def _forward_stack(self, s: GraphStack, h: Tensor, value: bool = True) -> PolicyOutput:
        enc = self.encode(s, value)
        new_h = self.step_memory(enc.memory_input, h)
        logits, value = self.decode(enc, new_h)
        B, A = logits.shape
        return PolicyOutput(logits, enc.mask, torch.full((B,), A, dtype=torch.long), value, new_h)

    # ------------------------------------------------------------------ forward
    def forward(self, data: HeteroData | Batch | GraphStack, h: Tensor, value: bool = True) -> PolicyOutput:
        """The policy's outputs; ``value=False`` skips the critic (``value`` None) and the last round's
        messages into the node types the actor does not read."""
        if isinstance(data, GraphStack):
            return self._forward_stack(data, h, value)
        if not value:
            return self.policy(data, h)
        emb = self.embed(data)
        gx = data.global_x
        B = gx.shape[0]
        crew = data["crew"]
        self_idx = crew.self_index + (crew.ptr[:-1] if getattr(crew, "ptr", None) is not None else 0)
        crew_self = emb["crew"][self_idx]
        new_h = self.memory(torch.cat([crew_self, gx], -1), h)
        ctx = torch.cat([crew_self, new_h], -1)
        logits, mask, lengths = self._actions(data, emb["component"], ctx, B)
        batch = {t: node_batch(data[t]) for t in ("bus", "component", "road", "crew")}
        value = self.critic(emb, batch, gx, crew_self, new_h)
        return PolicyOutput(logits, mask, lengths, value, new_h)

    def policy(self, data: HeteroData | Batch, h: Tensor) -> PolicyOutput:
        """The actor alone (``value`` is None): the same logits as :meth:`forward` with the critic and
        the last round's messages into bus and road nodes skipped."""
        x = data.x_dict
        emb = self.encoder(x, data.edge_index_dict, data.edge_attr_dict, out_types=ACTOR_TYPES)
        gx = data.global_x
        B = gx.shape[0]
        crew = data["crew"]
        self_idx = crew.self_index + (crew.ptr[:-1] if getattr(crew, "ptr", None) is not None else 0)
        crew_self = emb["crew"][self_idx]
        new_h = self.memory(torch.cat([crew_self, gx], -1), h)
        ctx = torch.cat([crew_self, new_h], -1)
        logits, mask, lengths = self._actions(data, emb["component"], ctx, B)
        return PolicyOutput(logits, mask, lengths, None, new_h)

    def _actions(self, data: HeteroData | Batch, comp_emb: Tensor, ctx: Tensor, B: int):
        """The actor's logits, mask and lengths on a (batched) decision graph."""
        comp = data["component"]
        cb = node_batch(comp)
        targets = {}
        for kind, et, _ in TARGET_KINDS:  # targets are numbered 0..D-1 per graph, in order
            t = data[kind]
            emb = comp_emb[data[et].edge_index[1]] * t.x[:, -1:]
            targets[kind] = (emb, t.x, node_batch(t))
        seg, road = data["segment"], data["road"].x
        ends = torch.cat([road[data[SEGMENT_EDGES[0]].edge_index[1]], road[data[SEGMENT_EDGES[1]].edge_index[1]]], -1)
        logits, special = self.actor(ctx, comp_emb, comp.x, cb, targets, (ends, seg.x, node_batch(seg)))
        blocks = [(logits[0], cb, node_counts(comp, B))]
        for (kind, _, _), lg in zip(TARGET_KINDS, logits[1:-1]):
            blocks.append((lg, targets[kind][2], node_counts(data[kind], B)))
        blocks.append((logits[-1], node_batch(seg), node_counts(seg, B)))
        return assemble_actions(blocks, special, data.action_mask)

    @torch.no_grad()
    def act(self, data: HeteroData | Batch | GraphStack, h: Tensor, greedy: bool = False, temperature: float = 1.0,
            generator: torch.Generator | None = None, value: bool = True) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Actions (B,), their log-probs (B,), values (B,) (None with ``value=False``) and new GRU states (B, G)."""
        out = self(data, h, value)
        a, logp = select_actions(out.logits, out.mask, greedy, temperature, generator)
        return a, logp, out.value, out.h

    def evaluate(self, data: HeteroData | Batch | GraphStack, h: Tensor, actions: Tensor, temperature: float = 1.0
                 ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """For training: log-probs (B,), entropies (B,), values (B,) and new GRU states (B, G)."""
        out = self(data, h)
        dist = masked_distribution(out.logits, out.mask, temperature)
        return dist.log_prob(actions), dist.entropy(), out.value, out.h

    def __repr__(self) -> str:
        c = self.config()
        return f"{self.__class__.__name__}(" + ", ".join(f"{k}={v!r}" for k, v in c.items()) + ")"


def _stack_targets(s: GraphStack, comp_emb: Tensor) -> dict:
    """kind -> (embedding of each target's component, zeros where it has none (D, B, H), features (D, B, dim + 1))."""
    out = {}
    dev = comp_emb.device
    for kind, _, _ in TARGET_KINDS:
        x = s.targets[kind]
        emb = comp_emb[s.topology.anchor[kind].to(dev)]
        out[kind] = (emb * x[:, :, -1:], x)
    return out


def _stack_segments(s: GraphStack) -> tuple:
    """(the raw features of each road segment's two end nodes (E, B, 2 * road dim), its road_edge block)."""
    road = s.x["road"]
    u, v = (e.to(road.device) for e in s.topology.segment_ends)
    return torch.cat([road[u], road[v]], -1), s.segment_attr
