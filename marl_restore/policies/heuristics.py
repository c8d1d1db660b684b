"""Dispatch heuristics that read only the observation (and the static ``env_info``).

Every heuristic scores the feasible actions of the crew due now by *MW restored per hour* and
takes the best (ties: the lowest index, deterministic); HOLD when nothing scores above zero.
Critical loads count ``1 + critical_weight`` times.

``greedy-value``
    *Repairs* (line crews): the MW a repair restores alone now, plus ``blocked_weight`` times the MW
    its section's faults restore together (shared among them) and the dark load its section feeds
    (so a fault in a 0 kW section of the breaker zone ranks by the feeder it blacks out, not by
    its section's own load), per hour of travel plus the remaining
    work (the estimate until a crew has been on site). Joining the crew already on a job is worth
    the ``1 - join_factor`` by which it brings the job forward, per hour of ``join_factor`` of the
    remaining work. *Re-fusing* a blown fuse: the MW it
    restores per hour of travel plus the re-fuse. *Clearing* (tree crews): the repair value the
    tree blocks per hour of travel plus the clearing estimate; else the nearest tree-blocked road.
    *Patrols* (assessors first; line crews when nothing else pays): the dark, unpatrolled
    section with the most load per hour of travel plus the patrol.
``travel-aware``
    The same scores discounted by ``exp(-travel_h / travel_scale_h)`` so that long drives must pay
    for themselves, and halved for components that another on-shift crew is closer to.
``switch-greedy``
    ``greedy-value`` plus switching: a feasible switch operation is scored like a repair, by the MW
    it restores under the known damage per hour of travel plus operation (a SCADA switch: no
    travel); opening a switch that only pays off once a tie is closed behind it (isolate a fault,
    then back-feed) counts ``lookahead_weight`` of that two-step gain. Only switch operations that
    gain load are taken (the v2 rules also mask any that would drop it).

``greedy-value`` and ``travel-aware`` never switch.
"""

from __future__ import annotations

import numpy as np

from ..envs.observation import COLUMNS, SHIFT_SCALE_H, TRAVEL_SCALE_H
from ..sim.fleet import TYPE_NAMES
from .protocol import register

__all__ = ["GreedyValuePolicy", "TravelAwarePolicy", "SwitchGreedyPolicy", "value_rate", "switch_rate", "EXPERTS"]

#: heuristics the behaviour-cloning warm start can imitate
EXPERTS = ("switch-greedy", "greedy-value", "travel-aware")

_C, _K, _S = COLUMNS["component"], COLUMNS["crew"], COLUMNS["switch"]
_F, _P, _E = COLUMNS["fuse"], COLUMNS["section"], COLUMNS["road_edge"]
_TYPES = _K.prefix("type_")
#: the clearing time a tree crew plans with (the span-clearing median, hazards.access)
CLEAR_ESTIMATE_H = 2.0
#: every known fault is worth a little, so that faults that restore nothing yet are repaired eventually
MIN_VALUE_MW = 1e-3


def value_rate(comp: np.ndarray, critical_weight: float = 2.0, blocked_weight: float = 0.1,
               join_factor: float = 0.6) -> np.ndarray:
    """MW restored per hour of (travel + remaining repair) for every component row."""
    value = comp[:, _C.value_mw] + blocked_weight * (comp[:, _C.section_gain_mw] + comp[:, _C.blocked_mw])
    value = (value + MIN_VALUE_MW) * (1.0 + critical_weight * comp[:, _C.critical])
    work = comp[:, _C.work_left_12h] * SHIFT_SCALE_H
    joining = comp[:, _C.crews_on] > 0
    # a second crew only brings the job forward by (1 - join_factor) of its remaining work, at the
    # cost of join_factor of that work in its own time: its value is that advance
    value = np.where(joining, (1.0 - join_factor) * value, value)
    work = np.where(joining, join_factor * work, work)
    hours = comp[:, _C.travel_10h] * TRAVEL_SCALE_H + work
    return value / np.maximum(hours, 1e-3)


def switch_rate(sw: np.ndarray, switch_op_h, critical_weight: float = 2.0,
                lookahead_weight: float = 0.5) -> np.ndarray:
    """MW restored per hour of (travel + operation) for every switch row (two-step gains discounted)."""
    now = sw[:, _S.gain_mw] + critical_weight * sw[:, _S.gain_critical_mw]
    two = lookahead_weight * sw[:, _S.gain_two_step_mw]
    hours = sw[:, _S.travel_10h] * TRAVEL_SCALE_H + switch_op_h
    return np.maximum(now, two) / np.maximum(hours, 1e-3)


@register("greedy-value")
class GreedyValuePolicy:
    """Highest restored MW per hour among the feasible actions (see the module docstring)."""

    switches = False

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1):
        self.critical_weight = critical_weight
        self.blocked_weight = blocked_weight

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.info = env_info
        self.L = env_info["layout"]
        self.n_c = env_info["n_components"]
        self.hold = env_info["hold"]
        self.join_factor = float(env_info.get("join_factor", 0.6))

    def scores(self, observation: dict, agent: str) -> np.ndarray:
        """Repair value rates of the component rows (what ``travel-aware`` discounts)."""
        comp = observation["observation"]["component"]
        return value_rate(comp, self.critical_weight, self.blocked_weight, self.join_factor)

    def _score_all(self, observation: dict, agent: str) -> np.ndarray:
        obs = observation["observation"]
        mask = observation["action_mask"].astype(bool)
        L = self.L
        s = np.full(L.n_actions, -np.inf)
        crew = obs["crew"]
        me = int(np.argmax(crew[:, _K.self]))
        kind = TYPE_NAMES[int(np.argmax(crew[me, _TYPES]))]
        cw = self.critical_weight
        comp = obs["component"]
        if kind == "tree":  # clear the trees that block the most valuable repairs
            # MIN_VALUE_MW as for line crews: a blocked fault that restores nothing on its own yet is
            # still cleared eventually (without it, it scored 0, counted as infeasible, and line crews
            # could never reach it)
            blocked = (comp[:, _C.value_mw] + self.blocked_weight * comp[:, _C.section_gain_mw]
                       + comp[:, _C.blocked_mw] + MIN_VALUE_MW) * (1.0 + cw * comp[:, _C.critical])
            hours = comp[:, _C.travel_10h] * TRAVEL_SCALE_H + CLEAR_ESTIMATE_H
            s[L.block("repair")] = blocked / np.maximum(hours, 1e-3)
        else:
            s[L.block("repair")] = self.scores(observation, agent)
        if L.n_fuses:
            f = obs["fuse"]
            gain = f[:, _F.gain_mw] + cw * f[:, _F.gain_critical_mw]
            s[L.block("refuse")] = gain / np.maximum(f[:, _F.travel_10h] * TRAVEL_SCALE_H + self.info["refuse_h"], 1e-3)
        if L.n_sections:  # patrols: a small score, so that line crews patrol only when nothing else pays
            p = obs["section"]
            hours = p[:, _P.travel_10h] * TRAVEL_SCALE_H + p[:, _P.length_km] / self.info["patrol_speed_kmph"]
            rate = (p[:, _P.load_mw] + 0.01) / np.maximum(hours, 1e-3)
            s[L.block("patrol")] = rate if kind == "assess" else 1e-3 * rate
        if L.n_roads and kind == "tree":
            e = obs["road_edge"]
            s[L.block("clear_road")] = 1e-3 * (1.0 + e[:, _E.arterial]) / np.maximum(e[:, _E.length_km], 1e-3)
        if self.switches and L.n_switches:
            sw = obs["switch"]
            op_h = np.where(sw[:, _S.remote] > 0, self.info["remote_op_h"], self.info["switch_op_h"])
            r = switch_rate(sw, op_h, cw, self.lookahead_weight)
            s[L.block("switch")] = np.where(r > 0, r, -np.inf)
        s = np.where(mask, s, -np.inf)
        s[L.hold] = s[L.ret] = -np.inf
        return s

    def act(self, observation: dict, agent: str) -> int:
        s = self._score_all(observation, agent)
        s[~np.isfinite(s)] = -np.inf
        s[s <= 0] = -np.inf
        if not np.isfinite(s).any():
            return self.hold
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

    switches = True

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1, lookahead_weight: float = 0.5):
        super().__init__(critical_weight, blocked_weight)
        self.lookahead_weight = lookahead_weight
