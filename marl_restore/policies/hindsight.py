"""The hindsight incumbent: schedules from the hindsight model played through the real simulator.

``hindsight`` is not a dispatch policy a utility could run: it reads the true scenario (every
fault, hidden or not, with its true repair and clearing time) through :meth:`see_scenario`, which
:func:`~marl_restore.policies.episode.run_episode` calls for any policy with
``uses_hindsight = True``. Everything else goes through the env as for every other method: it
acts on observations, under the same masks and rules, so its ENS is an achievable one.

At reset it solves the hindsight model of :mod:`marl_restore.opt.hindsight` (the bound) and
sequences the model's jobs (:func:`~marl_restore.opt.hindsight.restoration_order`: Horn's rule
on the forest of faulted sections). A :class:`PlanFollower` plays that sequence:

* it operates a switch or re-fuses when that restores more MW per hour than its next repair
  (``switch-greedy``'s rates);
* a line crew takes the known job earliest in the sequence (plus its drive in hours); it joins a
  job another crew has only when no free job comes within ``join_slack`` places (two crews on
  two jobs of one section do more than two on one);
* it patrols the section of the earliest hidden job when that job comes before every job it could
  start (assessors patrol hidden planned damage first);
* a tree crew clears the spans in sequence order; otherwise it does what ``switch-greedy`` would.

In hindsight the incumbent then plays, on a private copy of the env with the same scenario, the
follower with two join rules and the heuristics ``switch-greedy``, ``greedy-value`` and
``travel-aware``, and keeps the schedule with the least ENS: never worse than a heuristic, and the
sequence wherever it pays. ``hindsight-milp`` compares the rolling MILP (1 s cap) too, so it is
never worse than the MILP either, also on feeders where the sequence followers lose to the MILP
(ieee123).
"""

from __future__ import annotations

import numpy as np

from ..envs.observation import COLUMNS, TRAVEL_SCALE_H
from ..envs.restore_env import env as make_env
from ..opt.hindsight import hindsight_bound, restoration_order
from ..sim.fleet import TYPE_NAMES
from .episode import run_episode
from .heuristics import SwitchGreedyPolicy, value_rate
from .protocol import make_policy, register

__all__ = ["HindsightMilpPolicy", "HindsightPolicy", "PlanFollower"]

_C, _K, _P = COLUMNS["component"], COLUMNS["crew"], COLUMNS["section"]
_TYPES = _K.prefix("type_")
#: the schedules the incumbent compares in hindsight (besides the sequence followers)
HEURISTICS = ("switch-greedy", "greedy-value", "travel-aware")


class PlanFollower(SwitchGreedyPolicy):
    """Plays a job sequence (see the module docstring); ``damaged`` is the true damage."""

    def __init__(self, order: np.ndarray, damaged: np.ndarray, comp_section: np.ndarray, join_slack: float = 3.0,
                 travel_weight: float = 1.0, critical_weight: float = 2.0, blocked_weight: float = 0.1,
                 lookahead_weight: float = 0.5):
        super().__init__(critical_weight, blocked_weight, lookahead_weight)
        self.pos = np.full(len(damaged), np.inf)
        self.pos[np.asarray(order, np.int64)] = np.arange(len(order), dtype=float)
        self.damaged = np.asarray(damaged, bool).copy()
        self.comp_section = comp_section
        self.join_slack = join_slack
        self.travel_weight = travel_weight

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        super().reset(env_info, seed)
        self.seen = np.zeros_like(self.damaged)  # confirmed so far (known, or repaired since)

    def act(self, observation: dict, agent: str) -> int:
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
        self.seen |= comp[:, _C.known_damaged] > 0
        pos = self.pos
        planned = np.isfinite(pos)
        taken = (comp[:, _C.crews_on] > 0) | (comp[:, _C.claimed_other] > 0)
        key = np.where(planned, pos, 1e6) + self.travel_weight * travel + np.where(taken, self.join_slack, 0.0)
        rows = can_rep & (comp[:, _C.needs_clearing] > 0) if kind == "tree" else can_rep
        best = None
        if rows.any():
            idx = np.flatnonzero(rows)
            best = int(idx[np.argmin(key[idx])])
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
        # hidden damage earlier in the sequence than anything this crew can start: patrol its section
        if L.n_sections and kind != "tree":
            hidden = self.damaged & ~self.seen & planned
            sec_rows = mask[L.block("patrol")]
            cand = [c for c in np.flatnonzero(hidden) if self.comp_section[c] >= 0 and sec_rows[self.comp_section[c]]]
            if cand:
                ptravel = obs["section"][:, _P.travel_10h] * TRAVEL_SCALE_H
                c = min(cand, key=lambda c: (pos[c] + self.travel_weight * ptravel[self.comp_section[c]], c))
                first = pos[c] + self.travel_weight * ptravel[self.comp_section[c]]
                if kind == "assess" or best is None or first < key[best]:
                    return int(L.block("patrol").start + self.comp_section[c])
        if best is not None and planned[best]:
            return int(rep.start + best)
        return super().act(observation, agent)


@register("hindsight")
class HindsightPolicy:
    """The hindsight incumbent (see the module docstring). After a run, ``result`` holds the bound
    and ``chosen`` the name of the schedule it played."""

    uses_hindsight = True

    #: the other schedules it compares in hindsight when ``heuristics`` is not given
    default_heuristics: tuple[str, ...] = HEURISTICS

    def __init__(self, integer: bool = False, time_limit_s: float = 60.0, join_slacks=(3.0, 10.0),
                 heuristics: tuple[str, ...] | None = None):
        self.integer = integer
        self.time_limit_s = time_limit_s
        self.join_slacks = tuple(join_slacks)
        self.heuristics = tuple(self.default_heuristics if heuristics is None else heuristics)
        self.policy = None
        self.result = None
        self.chosen = None
        self.candidates: dict[str, float] = {}

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.info = env_info
        self.seed = seed
        self.policy = None

    def see_scenario(self, scenario, feeder, sim_config, env_config=None) -> None:
        """The truth of this episode: solve the model, build the candidate schedules, play each on a
        private env with this scenario and keep the best."""
        self.result = hindsight_bound(feeder, sim_config, scenario, integer=self.integer,
                                      time_limit_s=self.time_limit_s)
        order = restoration_order(feeder, sim_config, scenario)
        topo = feeder.topology

        def make(name):
            if name.startswith("sequence"):
                return PlanFollower(order, scenario.damaged, topo.comp_section, join_slack=float(name.split("=")[1]))
            return make_policy(name)

        names = [f"sequence/join_slack={js:g}" for js in self.join_slacks] + list(self.heuristics)
        if env_config is None or len(names) == 1:
            self.chosen = names[0]
        else:
            private = make_env(config=env_config)
            self.candidates = {}
            for name in names:
                m = run_episode(private, make(name), options={"scenario": scenario}, seed=self.seed)
                self.candidates[name] = float(m["ens_mwh"])
            self.chosen = min(names, key=lambda n: (self.candidates[n], names.index(n)))
        self.policy = make(self.chosen)
        self.policy.reset(self.info, self.seed)

    def act(self, observation: dict, agent: str) -> int:
        if self.policy is None:
            raise RuntimeError("the hindsight policy needs see_scenario(...) after reset (run it with run_episode)")
        return self.policy.act(observation, agent)


@register("hindsight-milp")
class HindsightMilpPolicy(HindsightPolicy):
    """The hindsight incumbent that also plays the rolling MILP on its private env and keeps it on
    the storms where it had the least ENS (a privileged expert for ``--expert hindsight-milp``)."""

    default_heuristics = HEURISTICS + ("milp",)
