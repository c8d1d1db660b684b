"""Agent-level episode recording: an AEC env wrapper that works with any policy.

``RecordingEnv(env, path_or_dir)`` records every simulator event and every decision:
time, crew, position, status and remaining shift, the number of feasible actions, the chosen
action with its meaning (component, class, location), ETA and expected repair time, the
marginal value, the reward since the crew's last decision, the greedy-value choice in the same
state (a counterfactual), and -- for policies that expose them through
``explain(observation, agent) -> {"probs": array, "value": float}`` -- the top-k action
probabilities and the critic's value. When the episode ends the file is written atomically.

Besides the simulator's events, a file holds one ``trip`` event per drive (crew, task, target,
road ``nodes``, effective ``pre_km`` before the first node, ``post_km`` after the last, arrival
``t_end_h``), from which the viewer places crews along their routes; the header lists the roads
closed from the start (``roads_closed_at_0``) and each crew's depot (``crew_depots``). Files
written before these were added have neither and still load.
"""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path

import numpy as np
from pettingzoo.utils.wrappers import BaseWrapper

from .. import __version__
from .._atomic import inside, safe_name
from ..grid.components import CLASS_NAMES
from ..policies import GreedyValuePolicy, env_info, run_episode
from ..sim.crews import CrewStatus
from .format import write_episode

__all__ = ["RecordingEnv", "record_episode", "TOP_K"]

TOP_K = 5


class RecordingEnv(BaseWrapper):
    """Wrap an AEC env (from :func:`marl_restore.envs.env`) and record each episode.

    Args:
        env: the environment.
        target: a ``.jsonl`` file path, or a folder (one file per episode, named
            ``{feeder}_{family}_{seed}_{label}.jsonl``).
        label: a name for the run (e.g. the method), used in the header and file name.
    """

    def __init__(self, env, target: str | Path, label: str = "run"):
        super().__init__(env)
        self.target = Path(target)
        self.label = label
        self._explainer = None
        self.written: list[Path] = []
        self._greedy = GreedyValuePolicy()
        self._last_obs: tuple[str, dict] | None = None

    def set_explainer(self, policy) -> None:
        """Use ``policy.explain(observation, agent)`` for probabilities and values, if it has one."""
        self._explainer = policy if hasattr(policy, "explain") else None

    # ------------------------------------------------------------------ episode
    def reset(self, seed=None, options=None):
        options = dict(options or {})
        options["record"] = True
        self.env.reset(seed=seed, options=options)
        u = self.env.unwrapped
        self._greedy.reset(env_info(u))
        self._last_obs = None
        self._decisions: list[dict] = []
        self._reward_since = {a: 0.0 for a in u.possible_agents}
        self._written = False

    def observe(self, agent):
        obs = self.env.observe(agent)
        self._last_obs = (agent, obs)  # the very object the policy sees: its explain() reuses the forward
        return obs

    @property
    def _sim(self):
        return self.env.unwrapped.sim

    def step(self, action):
        u = self.env.unwrapped
        agent = u.agent_selection
        live = not (u.terminations.get(agent, True) or u.truncations.get(agent, True))
        if live and action is not None:
            self._decisions.append(self._decision_record(agent, int(action)))
        self.env.step(action)
        for a, r in u.rewards.items():
            self._reward_since[a] = self._reward_since.get(a, 0.0) + float(r)
        if self._sim.done and not self._written:
            self.flush()

    def _decision_record(self, agent: str, action: int) -> dict:
        u = self.env.unwrapped
        sim = self._sim
        k = u.agent_index[agent]
        last = self._last_obs
        obs = last[1] if last is not None and last[0] == agent else u.observe(agent)
        mask = obs["action_mask"]
        kind, i = u.layout.decode(action)
        node, _, _ = sim.origin(k)
        rec = {
            "type": "decision", "t_h": round(float(sim.t), 6), "crew": agent,
            "x_km": float(sim.roads.xy_km[node][0]), "y_km": float(sim.roads.xy_km[node][1]),
            "status": CrewStatus(int(sim.status[k])).name.lower(), "remaining_shift_h": sim.remaining_shift_h(k),
            "n_feasible": int(mask.sum()), "action": action, "kind": kind, "meaning": sim.describe(action),
            "reward_since_last": self._reward_since.get(agent, 0.0),
        }
        self._reward_since[agent] = 0.0
        comps = u.feeder.components
        if kind == "repair":
            t_comp = sim.component_travel_h(k)
            rec.update(component=comps.names[i], cls=CLASS_NAMES[int(comps.cls[i])],
                       location_km=[float(v) for v in comps.xy_km[i]], eta_h=float(sim.t + t_comp[i]),
                       expected_repair_h=float(sim.scenario.repair_estimate_h[comps.cls[i]]),
                       marginal_value_kw=float(sim.net.marginal_value_kw()[i]))
        elif kind == "switch":
            c = int(sim.switch_comp[i])
            rec.update(switch=u.feeder.topology.switch_names[i], location_km=[float(v) for v in comps.xy_km[c]],
                       eta_h=float(sim.t + sim.component_travel_h(k)[c]))
        g = self._greedy.act(obs, agent)
        rec["greedy_action"] = int(g)
        rec["greedy_meaning"] = sim.describe(g)
        rec["agrees_with_greedy"] = bool(g == action)
        if self._explainer is not None:
            ex = self._explainer.explain(obs, agent) or {}
            probs = np.asarray(ex.get("probs", []), float)
            if probs.size:
                top = np.argsort(-probs)[:TOP_K]
                rec["top_k"] = [[int(a), float(probs[a]), sim.describe(int(a))] for a in top if probs[a] > 0]
            if "value" in ex:
                rec["value"] = float(ex["value"])
            if "solve" in ex:  # an optimising policy's replan record (status, wall time, gap, ...)
                rec["solve"] = ex["solve"]
        return rec

    def flush(self) -> Path | None:
        """Write the episode file now (called automatically when the episode ends)."""
        if self._written:
            return None
        u = self.env.unwrapped
        sim, sc = self._sim, u.scenario
        events = [{"type": "event", **e} for e in sim.log if e.get("event") != "decision"]
        records = sorted(events + self._decisions, key=lambda r: (r["t_h"], 0 if r["type"] == "event" else 1))
        header = {
            "feeder": u.feeder.name, "family": sc.family, "scenario_seed": sc.seed, "label": self.label,
            "library_version": __version__, "fingerprint": sc.fingerprint(), "config": asdict(u.config),
            "n_crews": len(u.possible_agents), "total_kw": float(sim.net.total_kw),
            "load_multiplier": [float(v) for v in sc.load_multiplier],
            "critical_loads": [ld.name for ld in u.feeder.critical_loads],
            "component_names": list(u.feeder.components.names),
            "damaged": [int(i) for i in sc.damaged_indices],
            "known_at_0": [int(i) for i in sc.initial_known],
            # for the viewer (files without them still load): roads shut from the start, each crew's depot
            "roads_closed_at_0": [int(e) for e in np.flatnonzero(sc.road_closed & (sc.road_close_h <= 0.0))],
            "crew_depots": [int(d) for d in sim.depot_of],
        }
        summary = sim.metrics.summary()
        summary.update(terminated=bool(sim.terminated), truncated=bool(sim.truncated and not sim.terminated))
        path = self.target
        if path.suffix != ".jsonl":
            path = inside(path, "_".join(safe_name(p) for p in (u.feeder.name, sc.family, sc.seed, self.label))
                          + ".jsonl")
        write_episode(path, header, records, summary)
        self._written = True
        self.written.append(path)
        return path


def record_episode(env, policy, target, label: str, options: dict | None = None, on_step=None) -> tuple[dict, Path]:
    """Run and record one episode of ``policy``; returns ``(metrics, path)``."""
    rec = RecordingEnv(env, target, label)
    rec.set_explainer(policy)
    metrics = run_episode(rec, policy, options=options, on_step=on_step)
    rec.flush()
    return metrics, rec.written[-1]
