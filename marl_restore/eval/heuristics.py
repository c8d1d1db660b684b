"""Dispatch heuristics that read only the observation (and the static ``env_info``).

``greedy-value``
    For the crew due now, the feasible repair with the highest marginal restoration value per
    hour of travel plus expected repair; critical loads are weighted by ``critical_weight``.
    Where no single repair restores anything yet (several faults in one section), the load
    blocked behind a component breaks the tie, scaled down by ``blocked_weight``.
``travel-aware``
    The same value rate, discounted by ``exp(-travel_h / travel_scale_h)`` so that long drives
    must pay for themselves, and halved for components that another on-shift crew is closer to,
    which keeps each crew working in its own area.

Both return HOLD when no repair is feasible (switching is left to learned policies and the MILP).
"""

from __future__ import annotations

import numpy as np

from ..envs.observation import FEATURES
from .policy import register

__all__ = ["GreedyValuePolicy", "TravelAwarePolicy", "value_rate"]

_C = {name: i for i, name in enumerate(FEATURES["component"])}
_K = {name: i for i, name in enumerate(FEATURES["crew"])}


def value_rate(comp: np.ndarray, critical_weight: float = 2.0, blocked_weight: float = 0.1) -> np.ndarray:
    """MW restored per hour of (travel + expected repair) for every component row."""
    value = comp[:, _C["value_mw"]] + blocked_weight * comp[:, _C["blocked_mw"]]
    value = value * (1.0 + critical_weight * comp[:, _C["critical"]])
    hours = comp[:, _C["travel_10h"]] * 10.0 + comp[:, _C["est_repair_12h"]] * 12.0
    return value / np.maximum(hours, 1e-3)


@register("greedy-value")
class GreedyValuePolicy:
    """Highest marginal value per hour among feasible repairs (see the module docstring)."""

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1):
        self.critical_weight = critical_weight
        self.blocked_weight = blocked_weight

    def reset(self, env_info: dict) -> None:
        self.n_c = env_info["n_components"]
        self.hold = env_info["hold"]

    def scores(self, observation: dict, agent: str) -> np.ndarray:
        comp = observation["observation"]["component"]
        return value_rate(comp, self.critical_weight, self.blocked_weight)

    def act(self, observation: dict, agent: str) -> int:
        mask = observation["action_mask"][: self.n_c].astype(bool)
        if not mask.any():
            return self.hold
        s = np.where(mask, self.scores(observation, agent), -np.inf)
        return int(np.argmax(s))  # ties: lowest index, deterministic


@register("travel-aware")
class TravelAwarePolicy(GreedyValuePolicy):
    """Value rate discounted by travel, preferring components in the crew's own area."""

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1, travel_scale_h: float = 0.5,
                 area_penalty: float = 0.5):
        super().__init__(critical_weight, blocked_weight)
        self.travel_scale_h = travel_scale_h
        self.area_penalty = area_penalty

    def reset(self, env_info: dict) -> None:
        super().reset(env_info)
        self.comp_xy = np.asarray(env_info["component_xy_km"], float)
        self.across = float(env_info.get("territory_across_km", 1.0))

    def scores(self, observation: dict, agent: str) -> np.ndarray:
        obs = observation["observation"]
        comp, crew = obs["component"], obs["crew"]
        s = super().scores(observation, agent)
        travel_h = comp[:, _C["travel_10h"]] * 10.0
        s = s * np.exp(-travel_h / self.travel_scale_h)
        me = int(np.argmax(crew[:, _K["self"]]))
        xy = crew[:, :2] * self.across
        d = np.linalg.norm(self.comp_xy[:, None, :] - xy[None, :, :], axis=2)  # (n_c, K)
        others = crew[:, _K["on_shift"]] > 0
        others[me] = False
        if others.any():
            closer = d[:, others].min(axis=1) < d[:, me]
            s = np.where(closer, s * self.area_penalty, s)
        return s
