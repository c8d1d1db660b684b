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

``switch-greedy``
    ``greedy-value`` plus switching: a feasible switch operation is scored like a repair, by the
    MW it restores under the known damage (critical MW weighted the same way) per hour of travel
    plus operation; opening a switch that only pays off once a tie is closed behind it (isolate a
    fault, then back-feed) counts ``lookahead_weight`` of that two-step gain. The crew takes the
    best of repairs and switch operations.

``greedy-value`` and ``travel-aware`` return HOLD when no repair is feasible: they never switch.
"""

from __future__ import annotations

import numpy as np

from ..envs.observation import COLUMNS, SHIFT_SCALE_H, TRAVEL_SCALE_H
from .protocol import register

__all__ = ["GreedyValuePolicy", "TravelAwarePolicy", "SwitchGreedyPolicy", "value_rate", "switch_rate", "EXPERTS"]

#: heuristics the behaviour-cloning warm start can imitate
EXPERTS = ("switch-greedy", "greedy-value", "travel-aware")

_C, _K, _S = COLUMNS["component"], COLUMNS["crew"], COLUMNS["switch"]


def value_rate(comp: np.ndarray, critical_weight: float = 2.0, blocked_weight: float = 0.1) -> np.ndarray:
    """MW restored per hour of (travel + expected repair) for every component row."""
    value = comp[:, _C.value_mw] + blocked_weight * comp[:, _C.blocked_mw]
    value = value * (1.0 + critical_weight * comp[:, _C.critical])
    hours = comp[:, _C.travel_10h] * TRAVEL_SCALE_H + comp[:, _C.est_repair_12h] * SHIFT_SCALE_H
    return value / np.maximum(hours, 1e-3)


def switch_rate(sw: np.ndarray, switch_op_h: float, critical_weight: float = 2.0,
                lookahead_weight: float = 0.5) -> np.ndarray:
    """MW restored per hour of (travel + operation) for every switch row (two-step gains discounted)."""
    now = sw[:, _S.gain_mw] + critical_weight * sw[:, _S.gain_critical_mw]
    two = lookahead_weight * sw[:, _S.gain_two_step_mw]
    hours = sw[:, _S.travel_10h] * TRAVEL_SCALE_H + switch_op_h
    return np.maximum(now, two) / np.maximum(hours, 1e-3)


@register("greedy-value")
class GreedyValuePolicy:
    """Highest marginal value per hour among feasible repairs (see the module docstring)."""

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1):
        self.critical_weight = critical_weight
        self.blocked_weight = blocked_weight

    def reset(self, env_info: dict, seed: int | None = None) -> None:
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

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        super().reset(env_info)
        self.comp_xy = np.asarray(env_info["component_xy_km"], float)
        self.across = float(env_info.get("territory_across_km", 1.0))

    def scores(self, observation: dict, agent: str) -> np.ndarray:
        obs = observation["observation"]
        comp, crew = obs["component"], obs["crew"]
        s = super().scores(observation, agent)
        travel_h = comp[:, _C.travel_10h] * TRAVEL_SCALE_H
        s = s * np.exp(-travel_h / self.travel_scale_h)
        me = int(np.argmax(crew[:, _K.self]))
        xy = crew[:, [_K.x, _K.y]] * self.across
        d = np.linalg.norm(self.comp_xy[:, None, :] - xy[None, :, :], axis=2)  # (n_c, K)
        others = crew[:, _K.on_shift] > 0
        others[me] = False
        if others.any():
            closer = d[:, others].min(axis=1) < d[:, me]
            s = np.where(closer, s * self.area_penalty, s)
        return s


@register("switch-greedy")
class SwitchGreedyPolicy(GreedyValuePolicy):
    """``greedy-value`` that also operates switches when that restores more per hour."""

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1, lookahead_weight: float = 0.5):
        super().__init__(critical_weight, blocked_weight)
        self.lookahead_weight = lookahead_weight

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        super().reset(env_info)
        self.n_s = env_info["n_switches"]
        self.switch_op_h = float(env_info["switch_op_h"])

    def act(self, observation: dict, agent: str) -> int:
        mask = observation["action_mask"].astype(bool)
        s = np.full(self.hold, -np.inf)
        s[: self.n_c] = np.where(mask[: self.n_c], self.scores(observation, agent), -np.inf)
        if self.n_s:
            sw = observation["observation"]["switch"]
            r = switch_rate(sw, self.switch_op_h, self.critical_weight, self.lookahead_weight)
            s[self.n_c:] = np.where(mask[self.n_c:self.hold] & (r > 0), r, -np.inf)
        if not np.isfinite(s).any():
            return self.hold
        return int(np.argmax(s))

