"""The hindsight incumbent: the bound's plan played through the real simulator.

``hindsight`` is not a dispatch policy a utility could run: it reads the true scenario (every
fault, hidden or not, with its true repair and clearing time) through :meth:`see_scenario`, which
:func:`~marl_restore.policies.episode.run_episode` calls for any policy with
``uses_hindsight = True``. Everything else goes through the env as for every other method: it
acts on observations, under the same masks and rules, so its ENS is an achievable one.

At reset it solves the hindsight model of :mod:`marl_restore.opt.hindsight` and keeps the plan's
completion time of every job. A crew then:

* operates a switch or re-fuses when that restores more MW per hour than its planned repair
  (``switch-greedy``'s rates);
* a line crew takes the known job that the plan completes first, counting its drive
  (``plan_h + travel_h``); it joins a job a crew already works only when no unclaimed planned job
  is as early (two crews on two jobs of one section do more than two on one);
* patrols the section of the earliest planned job that is still hidden, when that job comes
  before every job it could start (assessors patrol hidden planned damage first);
* a tree crew clears the spans in plan order;
* otherwise does what ``switch-greedy`` would.
"""

from __future__ import annotations

import numpy as np

from ..envs.observation import COLUMNS, SHIFT_SCALE_H, TRAVEL_SCALE_H
from ..sim.fleet import TYPE_NAMES
from .heuristics import SwitchGreedyPolicy, value_rate
from .protocol import register

__all__ = ["HindsightPolicy"]

_C, _K, _P = COLUMNS["component"], COLUMNS["crew"], COLUMNS["section"]
_TYPES = _K.prefix("type_")


@register("hindsight")
class HindsightPolicy(SwitchGreedyPolicy):
    """Follows the hindsight model's plan (see the module docstring)."""

    uses_hindsight = True

    def __init__(self, critical_weight: float = 2.0, blocked_weight: float = 0.1, lookahead_weight: float = 0.5,
                 integer: bool = False, time_limit_s: float = 30.0):
        super().__init__(critical_weight, blocked_weight, lookahead_weight)
        self.integer = integer
        self.time_limit_s = time_limit_s
        self.plan_h: np.ndarray | None = None
        self.result = None

    def see_scenario(self, scenario, feeder, sim_config) -> None:
        """The truth of this episode: solve the hindsight model and keep its plan."""
        from ..opt.hindsight import hindsight_bound

        self.result = hindsight_bound(feeder, sim_config, scenario, integer=self.integer,
                                      time_limit_s=self.time_limit_s)
        plan = np.full(feeder.components.n, np.inf)
        plan[self.result.jobs] = self.result.completion_h
        self.plan_h = plan
        self.damaged = np.asarray(scenario.damaged, bool).copy()
        self.seen = np.zeros_like(self.damaged)  # confirmed so far (known, or repaired since)
        self.comp_section = feeder.topology.comp_section

    def act(self, observation: dict, agent: str) -> int:
        if self.plan_h is None:
            raise RuntimeError("the hindsight policy needs see_scenario(...) before acting (run it with run_episode)")
        obs = observation["observation"]
        mask = observation["action_mask"].astype(bool)
        L = self.L
        comp, crew = obs["component"], obs["crew"]
        me = int(np.argmax(crew[:, _K.self]))
        kind = TYPE_NAMES[int(np.argmax(crew[me, _TYPES]))]
        greedy = self._score_all(observation, agent)  # switch-greedy's rates (MW per hour)
        rep = L.block("repair")
        can_rep = mask[rep]
        travel = comp[:, _C.travel_10h] * TRAVEL_SCALE_H
        known = comp[:, _C.known_damaged] > 0
        self.seen |= known
        left = comp[:, _C.work_left_12h] * SHIFT_SCALE_H
        plan = self.plan_h
        finite = np.isfinite(plan)
        # the crew's planned repair: earliest plan time plus drive, a join only when nothing as early is free
        joined = comp[:, _C.crews_on] > 0
        key = np.where(finite, plan, 1e6) + travel
        key = np.where(joined, key + self.join_factor * left, key)
        best = None
        if kind == "tree":
            clear_rows = can_rep & (comp[:, _C.needs_clearing] > 0)
            if clear_rows.any():
                best = int(np.flatnonzero(clear_rows)[np.argmin(np.where(clear_rows, key, np.inf)[clear_rows])])
        elif can_rep.any():
            rows = np.flatnonzero(can_rep)
            best = int(rows[np.argmin(key[rows])])
        # switching and re-fusing first when they restore more per hour than that repair
        other = greedy.copy()
        other[rep] = -np.inf
        if L.n_sections:
            other[L.block("patrol")] = -np.inf
        o = int(np.argmax(other))
        rate_best = value_rate(comp, self.critical_weight, self.blocked_weight, self.join_factor)[best] \
            if best is not None else 0.0
        if np.isfinite(other[o]) and other[o] > 0 and other[o] >= rate_best:
            return o
        # a hidden planned job that comes before anything this crew can start: patrol its section
        if L.n_sections and kind != "tree":
            hidden = self.damaged & ~self.seen & finite
            sec_rows = mask[L.block("patrol")]
            cand = [c for c in np.flatnonzero(hidden) if self.comp_section[c] >= 0 and sec_rows[self.comp_section[c]]]
            if cand:
                p = obs["section"]
                ptravel = p[:, _P.travel_10h] * TRAVEL_SCALE_H
                c = min(cand, key=lambda c: (plan[c] + ptravel[self.comp_section[c]], c))
                first = plan[c] + ptravel[self.comp_section[c]]
                if kind == "assess" or best is None or first < key[best]:
                    return int(L.block("patrol").start + self.comp_section[c])
        if best is not None and finite[best]:
            return int(rep.start + best)
        return super().act(observation, agent)
