"""The learned-policy adapter: a :class:`~marl_restore.models.RestorationPolicyNet` as a Policy.

``make_policy("mappo")`` (or :class:`LearnedPolicy` directly) takes the network from, first match
wins: the ``net=`` argument, the ``checkpoint=`` path, then the checkpoint shipped for the
episode's feeder in ``marl_restore/models/pretrained/<feeder>.pt`` (chosen at :meth:`reset`).
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import NamedTuple

import numpy as np
import torch

from ..models.actor import masked_distribution
from ..models.checkpoint import load_checkpoint, model_from_checkpoint
from ..models.graph import GraphBuilder
from ..models.policy_net import RestorationPolicyNet
from .pretrained import pretrained_path, shipped_feeders
from .protocol import register

__all__ = ["LearnedPolicy"]


class _Forward(NamedTuple):
    """One forward pass for one decision (kept until the next one)."""

    agent: str
    observation: dict
    probs: torch.Tensor  # (n_actions,)
    value: float  # in reward units
    h: torch.Tensor  # the crew's new GRU state


@register("mappo")
class LearnedPolicy:
    """Greedy (or tempered sampling) actions of a trained :class:`RestorationPolicyNet`.

    One GRU state per crew, zeroed at :meth:`reset`. :meth:`explain` returns the action
    probabilities and the value of a decision; it reuses the forward pass of an :meth:`act` on
    the same observation object (and vice versa), so recording a learned policy costs no extra
    network call.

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
        ck = load_checkpoint(path)
        self.net = model_from_checkpoint(ck, path).eval()
        extra = ck.get("extra", {})
        vn = extra.get("value_norm", {})
        self.value_mean = float(vn.get("mean", 0.0))
        self.value_std = float(np.sqrt(max(float(vn.get("var", 1.0)), 1e-8)))
        self.reward_scale = float(extra.get("reward_scale", 1.0))
        self.loaded_from = path

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        if self.net is None:
            p = pretrained_path(str(env_info["feeder"]))
            if p is None:
                raise FileNotFoundError(
                    f"mappo: no checkpoint for feeder {env_info['feeder']!r}: give one (checkpoint=PATH, or "
                    f"--checkpoint PATH on the command line); policies ship for "
                    f"{', '.join(shipped_feeders()) or 'no feeder'}")
            self._load(p)
        agents = env_info["agents"]
        self.index = {a: k for k, a in enumerate(agents)}
        self.builder = GraphBuilder(env_info["graph_edges"], len(agents))
        self.h = self.net.initial_state(len(agents))
        self._last = None
        if seed is not None:
            self.generator.manual_seed(int(seed))

    def _forward(self, observation: dict, agent: str) -> _Forward:
        last = self._last
        if last is not None and last.agent == agent and last.observation is observation:
            return last
        k = self.index[agent]
        with torch.no_grad():
            out = self.net(self.builder.build(observation, k), self.h[k:k + 1])
            dist = masked_distribution(out.logits, out.mask, self.temperature)
        value = (float(out.value[0]) * self.value_std + self.value_mean) / self.reward_scale
        self._last = _Forward(agent, observation, dist.probs[0, :int(out.lengths[0])], value, out.h[0])
        return self._last

    def explain(self, observation: dict, agent: str) -> dict:
        """``{"probs": (n_actions,) float array, "value": float}`` (value in reward units)."""
        f = self._forward(observation, agent)
        return {"probs": f.probs.numpy().astype(np.float64), "value": f.value}

    def act(self, observation: dict, agent: str) -> int:
        f = self._forward(observation, agent)
        self.h[self.index[agent]] = f.h
        if self.greedy:
            return int(torch.argmax(f.probs))
        return int(torch.multinomial(f.probs, 1, generator=self.generator)[0])

    def __repr__(self) -> str:
        src = self.loaded_from or self.checkpoint or ("net" if self.net is not None else None)
        return f"{self.__class__.__name__}(checkpoint={str(src)!r}, greedy={self.greedy})"

