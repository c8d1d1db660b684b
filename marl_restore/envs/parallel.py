"""Parallel view: every live crew acts at once at each event time where some crew is due.

Crews that are not due get a mask allowing only ``HOLD``. The due crews' actions are applied
in crew order; if two crews pick the same repair (both masks allowed it), the later one is
deferred: it stays due and the next ``step`` happens at the same event time for it alone.
Every action is checked before any is applied: an action outside the mask it was given raises
``ValueError`` and changes nothing (default) or, with ``illegal_action="hold"``, becomes HOLD and
counts a violation. Actions for agents that are not live are refused. An episode with nothing to
do (no damage) ends at its first step, as in the AEC env.
"""

from __future__ import annotations

import numpy as np
from pettingzoo import ParallelEnv

from .config import EnvConfig
from .restore_env import RestorationEnv, as_int, make_config

__all__ = ["RestorationParallelEnv", "parallel_env"]


class RestorationParallelEnv(ParallelEnv):
    metadata = {"render_modes": ["ansi", "rgb_array", "human"], "name": "marl_restore_parallel_v0", "render_fps": 2}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None):
        self.aec = RestorationEnv(config, render_mode=render_mode)
        self.config = self.aec.config
        self.sim = self.aec.sim
        self.layout = self.aec.layout
        self.render_mode = render_mode
        self.possible_agents = list(self.aec.possible_agents)
        self.state_space = self.aec.state_space
        self.agents = []
        self._masks: dict[str, np.ndarray] = {}

    def observation_space(self, agent):
        return self.aec.observation_space(agent)

    def action_space(self, agent):
        return self.aec.action_space(agent)

    def graph_edges(self) -> dict:
        return self.aec.graph_edges()

    def state(self) -> np.ndarray:
        return self.aec.state()

    def _observe_all(self) -> dict:
        obs = {a: self.aec.observe(a) for a in self.agents}
        self._masks = {a: o["action_mask"] for a, o in obs.items()}
        return obs

    def _infos(self) -> dict:
        self.aec.refresh_infos()
        return {a: dict(self.aec.infos[a]) for a in self.agents}

    def reset(self, seed: int | None = None, options: dict | None = None):
        self.aec.reset(seed=seed, options=options)
        self.agents = list(self.possible_agents)
        return self._observe_all(), self._infos()

    def step(self, actions: dict):
        sim = self.sim
        hold = self.layout.hold
        unknown = sorted(set(actions) - set(self.agents), key=str)
        if unknown:
            raise ValueError(f"parallel step: action(s) for {', '.join(map(repr, unknown))}, which are not live agents "
                             f"({', '.join(self.agents) or 'none: the episode is over'})")
        # every action is checked before any is applied: a bad one changes nothing
        acts, illegal = {}, []
        for agent in self.agents:
            if agent not in actions:
                raise ValueError(f"parallel step: no action for live agent {agent}")
            a = acts[agent] = as_int(actions[agent], f"{agent}: action")
            if not 0 <= a < self.layout.n_actions or not self._masks[agent][a]:
                illegal.append((agent, a))
        if illegal and self.config.sim.illegal_action == "raise":
            agent, a = illegal[0]
            meaning = sim.describe(a) if 0 <= a < self.layout.n_actions else "out of range"
            raise ValueError(f"{agent}: action {a} ({meaning}) is masked as infeasible at t={sim.t:.3f} h")
        if self.aec.over_at_reset:  # the one HOLD step of an episode with nothing to do
            for agent, a in illegal:
                sim.count_violation(self.aec.agent_index[agent], a)
            self.aec.over_at_reset = False
            return self._finish(-self.config.reward.violation * len(illegal))
        bad = {agent for agent, _ in illegal}
        due = set(sim.due_crews())
        for agent in self.agents:
            k = self.aec.agent_index[agent]
            a = acts[agent]
            if agent in bad:
                if k in due:
                    sim.apply(k, a)  # the simulator counts the violation and acts as HOLD
                    self.aec.note_decision(agent)
                else:
                    sim.count_violation(k, a)
                continue
            if k not in due:
                continue  # HOLD for a crew that is not due: nothing to do
            if a != hold and not sim.mask(k)[a]:
                continue  # taken by an earlier crew in this joint step: stays due
            sim.apply(k, a)
            self.aec.note_decision(agent)
        acc = sim.advance() if not sim.due_crews() else None
        return self._finish(self.config.reward.reward(acc) if acc is not None else 0.0)

    def _finish(self, r: float):
        sim = self.sim
        rewards = {a: r for a in self.agents}
        done = sim.done
        terms = {a: bool(done and sim.terminated) for a in self.agents}
        truncs = {a: bool(done and sim.truncated and not sim.terminated) for a in self.agents}
        obs = self._observe_all()
        infos = self._infos()
        if done:
            self.agents = []
        if self.render_mode == "human":
            print(self.aec.render_text())
        return obs, rewards, terms, truncs, infos

    def render(self):
        return self.aec.render()

    def close(self):
        self.aec.close()


def parallel_env(feeder: str = "ieee13", n_crews: int | None = None, family: str = "mixed",
                 render_mode: str | None = None, config: EnvConfig | None = None, **kwargs) -> RestorationParallelEnv:
    """The parallel environment; see :func:`~.restore_env.make_config` for the keyword arguments."""
    return RestorationParallelEnv(config or make_config(feeder, n_crews, family, **kwargs), render_mode=render_mode)
