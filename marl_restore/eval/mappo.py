"""The trained MAPPO policy (``make_policy("mappo")``), loaded from a checkpoint.

Checkpoint resolution, first match wins: the ``checkpoint=`` argument, the environment variable
``MARL_RESTORE_CHECKPOINT``, then the shipped ``marl_restore/models/pretrained/<feeder>.pt``
(package data, chosen at :meth:`MappoPolicy.reset` from the episode's feeder).
"""

from __future__ import annotations

import os
from importlib import resources
from pathlib import Path

import numpy as np
import torch

from ..models.actor import masked_distribution
from ..models.graph import GraphBuilder
from ..train.checkpoint import load_checkpoint, model_from_checkpoint
from .policy import register

__all__ = ["MappoPolicy", "pretrained_path", "ENV_VAR"]

ENV_VAR = "MARL_RESTORE_CHECKPOINT"


def pretrained_path(feeder: str) -> Path | None:
    """The shipped checkpoint for ``feeder``, or None when the package has none."""
    try:
        p = resources.files("marl_restore.models") / "pretrained" / f"{feeder}.pt"
        return Path(str(p)) if p.is_file() else None
    except (ModuleNotFoundError, FileNotFoundError):
        return None


@register("mappo")
class MappoPolicy:
    """Greedy (or tempered sampling) actions of a trained :class:`RestorationPolicyNet`.

    One GRU state per crew, zeroed at :meth:`reset`. :meth:`explain` returns the action
    probabilities and the value of a decision and caches them so that a following
    :meth:`act` on the same observation does not run the network again.

    Args:
        checkpoint: a checkpoint path (see the module docstring for the fallbacks).
        greedy: argmax actions (default); else sample at ``temperature``.
        temperature: softmax temperature for sampling (and for the probabilities of ``explain``).
        seed: seeds the sampling generator.
    """

    def __init__(self, checkpoint: str | os.PathLike | None = None, greedy: bool = True, temperature: float = 1.0,
                 seed: int = 0):
        self.checkpoint = checkpoint if checkpoint is not None else os.environ.get(ENV_VAR) or None
        self.greedy, self.temperature = bool(greedy), float(temperature)
        self.generator = torch.Generator().manual_seed(int(seed))
        self.net = None
        self._loaded_from: Path | None = None
        self.value_norm = {"mean": 0.0, "var": 1.0}
        self.builder: GraphBuilder | None = None
        self.h = None
        self._cache = None  # (agent, observation, probs tensor, value, new h)
        if self.checkpoint is not None:
            self._load(Path(self.checkpoint))

    def _load(self, path: Path) -> None:
        ck = load_checkpoint(path)
        self.net = model_from_checkpoint(ck, path).eval()
        self.value_norm = dict(ck.get("extra", {}).get("value_norm", self.value_norm))
        self.reward_scale = float(ck.get("extra", {}).get("reward_scale", 1.0))
        self._loaded_from = path

    def reset(self, env_info: dict) -> None:
        if self.net is None:
            p = pretrained_path(str(env_info["feeder"]))
            if p is None:
                raise FileNotFoundError(
                    f"mappo: no checkpoint for feeder {env_info['feeder']!r}: pass checkpoint=PATH, set "
                    f"{ENV_VAR}, or ship marl_restore/models/pretrained/{env_info['feeder']}.pt")
            self._load(p)
        K = int(env_info["n_crews"])
        self.builder = GraphBuilder(env_info["graph_edges"], K)
        self.h = self.net.initial_state(K)
        self._cache = None

    def _forward(self, observation: dict, agent: str):
        c = self._cache
        if c is not None and c[0] == agent and c[1] is observation:
            return c
        k = int(str(agent).rsplit("_", 1)[-1])
        with torch.no_grad():
            out = self.net(self.builder.build(observation, k), self.h[k:k + 1])
            dist = masked_distribution(out.logits, out.mask, self.temperature)
        std = float(np.sqrt(max(self.value_norm.get("var", 1.0), 1e-8)))
        value = (float(out.value[0]) * std + float(self.value_norm.get("mean", 0.0))) / getattr(self, "reward_scale", 1.0)
        n = int(out.lengths[0])
        self._cache = (agent, observation, dist.probs[0, :n], value, out.h[0], k)
        return self._cache

    def explain(self, observation: dict, agent: str) -> dict:
        """``{"probs": (n_actions,) float array, "value": float}`` (value in reward units)."""
        _, _, probs, value, _, _ = self._forward(observation, agent)
        return {"probs": probs.numpy().astype(np.float64), "value": value}

    def act(self, observation: dict, agent: str) -> int:
        _, _, probs, _, new_h, k = self._forward(observation, agent)
        self._cache = None
        self.h[k] = new_h
        if self.greedy:
            return int(torch.argmax(probs))
        return int(torch.multinomial(probs, 1, generator=self.generator)[0])

    def __repr__(self) -> str:
        return f"{self.__class__.__name__}(checkpoint={str(self._loaded_from or self.checkpoint)!r}, greedy={self.greedy})"
