"""The learned-policy adapter: a :class:`~marl_restore.models.RestorationPolicyNet` as a Policy.

``make_policy("mappo")`` (or :class:`LearnedPolicy` directly) takes the network from, first match
wins: the ``net=`` argument, the ``checkpoint=`` path, then the checkpoint shipped for the
episode's feeder in ``marl_restore/models/pretrained/<feeder>.pt`` (chosen at :meth:`reset`).

Decisions run through the fixed-topology path (:meth:`~marl_restore.models.GraphBuilder.stack`):
one decision alone, or the pending decisions of several episodes in one batched forward
(:meth:`LearnedPolicy.act_batch`, called by :func:`~marl_restore.policies.run_episodes`). The
network is row-stable on that path, so a decision's probabilities are the same bits either way.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..models.actor import masked_distribution
from ..models.checkpoint import load_checkpoint, model_from_checkpoint
from ..models.graph import GraphBuilder, builder_for
from ..models.policy_net import RestorationPolicyNet
from .pretrained import shipped_feeders, shipped_policy
from .protocol import register

__all__ = ["LearnedPolicy", "ImitationPolicy", "forward_groups", "Decisions"]


class Decisions(NamedTuple):
    """One forward over the decisions of one feeder: ``logits``, ``mask`` (B, n_actions), the new GRU
    states ``h`` (B, G) and ``values``: (B,) critic values, or a :class:`LazyValues`."""

    logits: torch.Tensor
    mask: torch.Tensor
    values: object
    h: torch.Tensor


class LazyValues:
    """The critic's values of an actor-only forward, computed (for the whole batch) on first access."""

    def __init__(self, net: RestorationPolicyNet, enc, new_h: torch.Tensor):
        self._args, self._v = (net, enc, new_h), None

    def __getitem__(self, j) -> torch.Tensor:
        if self._v is None:
            net, enc, new_h = self._args
            with torch.no_grad():
                self._v = net.value_of(enc, new_h)
            self._args = None
        return self._v[j]


def forward_groups(net: RestorationPolicyNet, builders: list[GraphBuilder], observations: list[dict],
                   agent_indices: list[int], h: torch.Tensor, value: bool = True) -> list[tuple[list[int], Decisions]]:
    """One forward per feeder over B decisions: decision i is ``observations[i]`` of crew
    ``agent_indices[i]``, built by ``builders[i]``, with GRU state ``h[i]`` (B, G).

    Returns ``[(positions, decisions)]``: the decisions of one builder (one feeder), in their order,
    and the network's outputs over them (no gradient). Without ``value`` the critic runs only if
    someone reads a value (:class:`LazyValues`; the actor's part of the forward is not repeated).
    """
    groups: dict[int, list[int]] = {}
    for i, b in enumerate(builders):
        groups.setdefault(id(b), []).append(i)
    out = []
    with torch.no_grad():
        for idx in groups.values():
            stack = builders[idx[0]].stack([observations[i] for i in idx], [agent_indices[i] for i in idx])
            enc = net.encode(stack, value)
            new_h = net.step_memory(enc.memory_input, h[idx])
            logits, v = net.decode(enc, new_h)
            out.append((idx, Decisions(logits, enc.mask, v if value else LazyValues(net, enc, new_h), new_h)))
    return out


_LOADED: dict = {}


def _loaded(path: Path) -> tuple[RestorationPolicyNet, float, float, float]:
    """The network and value statistics of a checkpoint, loaded once per process and file version:
    the policies of one checkpoint share one network, so that they can act in one batched forward."""
    if not path.is_file():
        load_checkpoint(path)  # raises, saying why
    st = path.stat()
    key = (str(path.resolve()), st.st_mtime_ns, st.st_size)
    if key not in _LOADED:
        ck = load_checkpoint(path)
        net = model_from_checkpoint(ck, path).eval()
        extra = ck.get("extra", {})
        vn = extra.get("value_norm", {})
        if len(_LOADED) >= 8:
            _LOADED.pop(next(iter(_LOADED)))
        _LOADED[key] = (net, float(vn.get("mean", 0.0)), float(np.sqrt(max(float(vn.get("var", 1.0)), 1e-8))),
                        float(extra.get("reward_scale", 1.0)))
    return _LOADED[key]


class _Forward(NamedTuple):
    """One forward pass for one decision (kept until the next one)."""

    agent: str
    observation: dict
    probs: torch.Tensor  # (n_actions,)
    values: object  # the forward's critic values (LazyValues: computed when explain() asks)
    row: int  # this decision's row in them
    h: torch.Tensor  # the crew's new GRU state


@register("mappo")
class LearnedPolicy:
    """Greedy (or tempered sampling) actions of a trained :class:`RestorationPolicyNet`.

    One GRU state per crew, zeroed at :meth:`reset`. :meth:`explain` returns the action
    probabilities and the value of a decision; it reuses the forward pass of an :meth:`act` (or
    of the :meth:`act_batch` that included it) on the same observation object, and vice versa,
    so recording a learned policy costs no extra network call.

    Args:
        checkpoint: a checkpoint path (see the module docstring for the fallback).
        net: a network to use directly (no checkpoint; values are in normalised units).
        greedy: argmax actions (default); else sample at ``temperature``.
        temperature: softmax temperature for sampling (and for the probabilities of ``explain``).
        seed: seeds the sampling generator (``reset(..., seed)`` re-seeds it).
    """

    def __init__(self, checkpoint: str | os.PathLike | None = None, net: RestorationPolicyNet | None = None,
                 greedy: bool = True, temperature: float = 1.0, seed: int = 0):
        if checkpoint is not None and net is not None:
            raise ValueError("LearnedPolicy: give a checkpoint or a net, not both")
        self.checkpoint = checkpoint
        self.greedy, self.temperature = bool(greedy), float(temperature)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.net = net.eval() if net is not None else None
        self.loaded_from: Path | None = None
        self.value_mean, self.value_std, self.reward_scale = 0.0, 1.0, 1.0
        self.builder: GraphBuilder | None = None
        self.h = None
        self.index: dict[str, int] = {}
        self._last: _Forward | None = None
        if checkpoint is not None:
            self._load(Path(checkpoint))

    def _load(self, path: Path) -> None:
        self.net, self.value_mean, self.value_std, self.reward_scale = _loaded(path)
        self.loaded_from = path

    #: which shipped checkpoints it falls back to (:mod:`.pretrained`)
    shipped_kind = "mappo"

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        if self.net is None:
            kind = self.shipped_kind
            p = shipped_policy(str(env_info["feeder"]), kind)  # the feeder's own, else multi.pt
            if p is None:
                raise FileNotFoundError(
                    f"{kind}: no checkpoint for feeder {env_info['feeder']!r}: give one (checkpoint=PATH, or "
                    f"--checkpoint PATH on the command line); policies ship for "
                    f"{', '.join(shipped_feeders(kind)) or 'no feeder'}")
            self._load(p)
        agents = env_info["agents"]
        self.index = {a: k for k, a in enumerate(agents)}
        self.builder = builder_for(env_info["graph_edges"], len(agents))
        self.h = self.net.initial_state(len(agents))
        self._last = None
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def _forward(self, observation: dict, agent: str) -> _Forward:
        last = self._last
        if last is not None and last.agent == agent and last.observation is observation:
            return last
        self._last = self._forward_many([self], [observation], [agent])[0]
        return self._last

    @staticmethod
    def _forward_many(policies: list["LearnedPolicy"], observations: list[dict], agents: list[str]) -> list[_Forward]:
        """The forward passes of several policies' decisions (same network and temperature), batched."""
        ks = [p.index[a] for p, a in zip(policies, agents)]
        h = torch.stack([p.h[k] for p, k in zip(policies, ks)])
        out: list = [None] * len(policies)
        temperature = policies[0].temperature
        for idx, o in forward_groups(policies[0].net, [p.builder for p in policies], observations, ks, h, value=False):
            with torch.no_grad():
                probs = masked_distribution(o.logits, o.mask, temperature).probs
            for j, i in enumerate(idx):
                out[i] = _Forward(agents[i], observations[i], probs[j], o.values, j, o.h[j])
        return out

    def batch_key(self):
        """Policies with the same network and temperature act in one batched forward."""
        return id(self.net), self.temperature

    @classmethod
    def act_batch(cls, policies: list["LearnedPolicy"], observations: list[dict], agents: list[str]) -> list[int]:
        """``[p.act(o, a) for ...]`` with one forward for all (each policy keeps it for :meth:`explain`)."""
        for p, f in zip(policies, cls._forward_many(policies, observations, agents)):
            p._last = f
        return [p.act(o, a) for p, o, a in zip(policies, observations, agents)]

    def action_probs(self, observation: dict, agent: str) -> np.ndarray:
        """The (n_actions,) masked softmax at ``temperature`` of this decision (no critic value)."""
        return self._forward(observation, agent).probs.numpy()

    def explain(self, observation: dict, agent: str) -> dict:
        """``{"probs": (n_actions,) float array, "value": float}`` (value in reward units)."""
        f = self._forward(observation, agent)
        value = (float(f.values[f.row]) * self.value_std + self.value_mean) / self.reward_scale
        return {"probs": self.action_probs(observation, agent).astype(np.float64), "value": value}

    def act(self, observation: dict, agent: str) -> int:
        f = self._forward(observation, agent)
        self.h[self.index[agent]] = f.h
        if self.greedy:
            return int(torch.argmax(f.probs))
        return int(torch.multinomial(f.probs, 1, generator=self.generator)[0])

    def __repr__(self) -> str:
        src = self.loaded_from or self.checkpoint or ("net" if self.net is not None else None)
        return f"{self.__class__.__name__}(checkpoint={str(src)!r}, greedy={self.greedy})"



@register("imitation")
class ImitationPolicy(LearnedPolicy):
    """The same network and adapter as ``mappo``, falling back to the shipped behaviour clone of the
    rolling MILP (``marl_restore/models/pretrained/imitation/<feeder>.pt``; trained with
    ``marl-restore train --algo bc --expert milp --dagger``)."""

    shipped_kind = "imitation"
