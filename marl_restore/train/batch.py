"""The learner's batch: every decision of an update, stored as stacked observation blocks per
(feeder, K), and the batched evaluation of recurrent chunks.

:func:`build_batch` turns the rollout results into a :class:`RolloutBatch`: semi-MDP GAE per crew
trajectory, the recurrent chunks (``chunk_len`` consecutive decisions of one crew), and the
observations of each (feeder, K) group concatenated batch-first (:class:`DecisionGroup`), so that
a minibatch's decision graphs are one fancy-index and one :meth:`~marl_restore.models.GraphBuilder.stack_arrays`
per group -- no per-decision :class:`~torch_geometric.data.HeteroData` is built or collated.

:func:`evaluate_chunks` evaluates a minibatch of chunks as the per-step path would (the GRU re-run
from each chunk's stored start state, one step per decision), in three passes: the encoder once
over every decision of the minibatch (grouped by feeder), the GRU scanned over at most
``chunk_len`` steps on (chunks, G) tensors, then the actor and critic heads once per group.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..models.actor import masked_distribution
from ..models.graph import OBS_BLOCKS, GraphBuilder, builder_for
from ..models.policy_net import RestorationPolicyNet
from .gae import compute_gae

__all__ = ["DecisionGroup", "RolloutBatch", "build_batch", "evaluate_chunks", "BLOCK_KEYS", "ENCODE_BYTES"]

#: the per-decision observation arrays a trajectory carries (``trajectory["blocks"][key]``, (T, ...))
BLOCK_KEYS = OBS_BLOCKS + ("action_mask",)
#: the encoder runs on at most this many bytes per intermediate tensor (graphs per pass chosen so):
#: glibc serves blocks under 32 MB from its heap once freed ones were that large, while larger ones
#: are fresh ``mmap`` s whose pages fault in again at every use -- several times slower on a VM
ENCODE_BYTES = 16 * 2**20


@dataclass
class DecisionGroup:
    """The decisions of one (feeder, K): its graph builder and observation blocks, each (n, ...)."""

    builder: GraphBuilder
    blocks: dict
    agent: np.ndarray  # (n,) acting crew


@dataclass
class RolloutBatch:
    """Flat arrays over all decisions of an update, the decision groups and the recurrent chunks.

    Decision ``i`` is row ``row[i]`` of ``groups[group[i]]``; ``chunks`` are arrays of decision
    indices, consecutive decisions of one crew (so one group each).
    """

    groups: list
    group: np.ndarray
    row: np.ndarray
    actions: torch.Tensor
    expert: torch.Tensor
    old_logp: torch.Tensor
    old_value: torch.Tensor  # normalised, as predicted at collection
    h_in: torch.Tensor
    active: torch.Tensor
    advantages: torch.Tensor
    returns: torch.Tensor  # unnormalised (reward-scaled) returns
    values_real: np.ndarray
    chunks: list
    #: (n, A_max) the expert's action distribution per decision, zero-padded past each group's
    #: action count (soft targets); None unless every trajectory carries ``expert_probs``
    expert_probs: torch.Tensor | None = None

    def __len__(self) -> int:
        return int(self.group.shape[0])

    def to(self, device) -> "RolloutBatch":
        """The per-decision tensors on ``device`` (observation blocks stay in host memory)."""
        mv = {k: getattr(self, k).to(device) for k in ("actions", "expert", "old_logp", "old_value", "h_in", "active",
                                                       "advantages", "returns")}
        probs = None if self.expert_probs is None else self.expert_probs.to(device)
        return RolloutBatch(self.groups, self.group, self.row, values_real=self.values_real, chunks=self.chunks,
                            expert_probs=probs, **mv)


def build_batch(results: list[dict], cfg, vnorm, graph_edges) -> RolloutBatch:
    """GAE per crew trajectory (values de-normalised first), decision groups, chunks.

    Args:
        results: rollout results (``{"trajectories": [...]}`` each, see :mod:`.rollout`).
        cfg: the :class:`~.config.TrainConfig` (gamma, gae_lambda, chunk_len).
        vnorm: the value normaliser (its ``denormalize``).
        graph_edges: ``graph_edges(feeder, K)`` -> the static edges of that env.
    """
    keys: dict[tuple, int] = {}
    parts: list[dict] = []
    group, row, chunks = [], [], []
    cols = {k: [] for k in ("action", "expert", "logp", "value", "h_in", "active")}
    advs, rets, vreal, soft = [], [], [], []
    n = 0
    for res in results:
        for tr in res["trajectories"]:
            key = (tr["feeder"], int(tr["n_crews"]))
            if key not in keys:
                keys[key] = len(parts)
                parts.append({"key": key, "blocks": {b: [] for b in BLOCK_KEYS}, "agent": [], "n": 0})
            g = keys[key]
            part = parts[g]
            T = len(tr["action"])
            for b in BLOCK_KEYS:
                part["blocks"][b].append(tr["blocks"][b])
            part["agent"].append(np.full(T, int(tr["agent"]), np.int64))
            group.append(np.full(T, g, np.int64))
            row.append(np.arange(part["n"], part["n"] + T))
            part["n"] += T
            v = vnorm.denormalize(tr["value"].astype(np.float64))
            adv, ret = compute_gae(tr["reward"], v, tr["done"], tr["dt_h"], 0.0, cfg.gamma, cfg.gae_lambda)
            advs.append(adv), rets.append(ret), vreal.append(v)
            for k in cols:
                cols[k].append(tr[k])
            soft.append(tr.get("expert_probs"))
            chunks.extend(np.arange(n + s, n + min(s + cfg.chunk_len, T)) for s in range(0, T, cfg.chunk_len))
            n += T
    groups = [DecisionGroup(builder_for(graph_edges(*p["key"]), p["key"][1]),
                            {b: np.concatenate(v) for b, v in p["blocks"].items()}, np.concatenate(p["agent"]))
              for p in parts]
    cat = {k: np.concatenate(v) if v else np.zeros(0) for k, v in cols.items()}
    G = int(cat["h_in"].shape[-1]) if n else 0
    probs = None
    if soft and all(p is not None for p in soft):
        probs = torch.zeros(n, max(p.shape[1] for p in soft))
        start = 0
        for p in soft:
            probs[start:start + len(p), :p.shape[1]] = torch.as_tensor(p, dtype=torch.float32)
            start += len(p)
    return RolloutBatch(
        groups=groups, group=np.concatenate(group) if group else np.zeros(0, np.int64),
        row=np.concatenate(row) if row else np.zeros(0, np.int64),
        actions=torch.as_tensor(cat["action"], dtype=torch.long), expert=torch.as_tensor(cat["expert"], dtype=torch.long),
        old_logp=torch.as_tensor(cat["logp"], dtype=torch.float32),
        old_value=torch.as_tensor(cat["value"], dtype=torch.float32),
        h_in=torch.as_tensor(cat["h_in"], dtype=torch.float32).reshape(n, G),
        active=torch.as_tensor(cat["active"], dtype=torch.bool),
        advantages=torch.as_tensor(np.concatenate(advs) if advs else np.zeros(0), dtype=torch.float32),
        returns=torch.as_tensor(np.concatenate(rets) if rets else np.zeros(0), dtype=torch.float32),
        values_real=np.concatenate(vreal) if vreal else np.zeros(0), chunks=chunks, expert_probs=probs)


def _graphs_per_pass(grp: DecisionGroup, net: RestorationPolicyNet) -> int:
    """Graphs per encoder pass so that its largest tensor, about (3 n_components or 2 n_segments) x H
    floats per graph, stays under :data:`ENCODE_BYTES`."""
    rows = max(3 * grp.blocks["component"].shape[1], 2 * grp.blocks["road_edge"].shape[1], 1)
    return max(1, ENCODE_BYTES // (rows * net.hidden * 4))


def evaluate_chunks(net: RestorationPolicyNet, batch: RolloutBatch, chunk_ids, actions: torch.Tensor,
                    temperature: float = 1.0, targets: torch.Tensor | None = None) -> tuple[torch.Tensor, ...]:
    """Re-run the policy over chunks from their stored start states (encode once, scan the GRU, heads once).

    Returns decision indices (N,) and their log-probs, entropies and (normalised) values (N,); the
    same numbers (to float tolerance) as stepping through each chunk one decision at a time.
    ``actions`` (all decisions) and ``batch`` may live on the network's device. With ``targets``
    ((n, A_max) distributions over all decisions, zero-padded, e.g. ``batch.expert_probs``) a fifth
    tensor (N,) follows: ``sum_a targets(a) log p(a)``, the negative cross-entropy of each target.
    """
    device = batch.h_in.device
    chunks = [batch.chunks[c] for c in chunk_ids]
    C = len(chunks)
    T = max(len(ch) for ch in chunks)
    dec = np.concatenate(chunks)
    step = np.concatenate([np.arange(len(ch)) for ch in chunks])
    chunk = np.repeat(np.arange(C), [len(ch) for ch in chunks])
    pos = step * C + chunk  # (T * C) slot of each decision in the time-major scan
    groups = batch.group[dec]
    # 1. the encoder, once per decision group (a feeder and crew count)
    order, encs, xs = [], [], []
    for g in np.unique(groups):
        grp = batch.groups[int(g)]
        sel_g = np.flatnonzero(groups == g)
        for i in range(0, len(sel_g), _graphs_per_pass(grp, net)):
            sel = sel_g[i:i + _graphs_per_pass(grp, net)]
            rows = batch.row[dec[sel]]
            stack = grp.builder.stack_arrays({b: grp.blocks[b][rows] for b in BLOCK_KEYS}, grp.agent[rows])
            enc = net.encode(stack.to(device) if device.type != "cpu" else stack)
            order.append(sel), encs.append(enc), xs.append(enc.memory_input)
    # 2. the GRU over the chunks, time-major (padding steps at a chunk's end never feed a real one)
    order_all = np.concatenate(order)
    x = torch.cat(xs)
    X = x.new_zeros(T * C, x.shape[1]).index_copy(0, torch.as_tensor(pos[order_all], device=device), x)
    X = X.reshape(T, C, -1)
    h = batch.h_in[torch.as_tensor(np.array([int(ch[0]) for ch in chunks]), device=device)]
    hs = []
    for t in range(T):
        h = net.step_memory(X[t], h)
        hs.append(h)
    H = torch.stack(hs).reshape(T * C, -1)
    # 3. the heads, once per group
    logp, ent, val, tll = [], [], [], []
    for sel, enc in zip(order, encs):
        new_h = H[torch.as_tensor(pos[sel], device=device)]
        logits, value = net.decode(enc, new_h)
        dist = masked_distribution(logits, enc.mask, temperature)
        rows = torch.as_tensor(dec[sel], device=device)
        logp.append(dist.log_prob(actions[rows]))
        ent.append(dist.entropy())
        val.append(value)
        if targets is not None:
            p = targets[rows, :logits.shape[1]]
            tll.append(torch.where(p > 0, p * dist.logits, torch.zeros_like(p)).sum(-1))
    idx = torch.as_tensor(dec[order_all], device=device)
    out = (idx, torch.cat(logp), torch.cat(ent), torch.cat(val))
    return out + (torch.cat(tll),) if targets is not None else out
