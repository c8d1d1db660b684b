"""PettingZoo AEC environment: each repair crew is an agent acting at event times.

Agents
    ``crew_0 .. crew_{K-1}`` (``possible_agents``). All stay in ``agents`` for the whole episode;
    crews off shift or busy are simply not selected.
Agent selection
    The simulator's due crews at the current event time, in crew order; when none is left the
    simulator advances to the next event where some crew is due.
Observation
    ``{"observation": Dict of fixed-shape float32 arrays, "action_mask": int8 (n_actions,)}``;
    see :mod:`marl_restore.envs.observation`. The static graph (edge indices per edge type) is
    ``env.graph_edges()``; ``state()`` / ``state_space`` serve a centralized critic.
Action
    ``Discrete(n_components + n_switches + 2)``: repair component ``c``, operate switch ``s``,
    ``HOLD`` (keep the current plan), ``RETURN`` (drive to the home depot). The layout is fixed
    per feeder (``env.layout``). A masked action raises ``ValueError`` unless the config says
    ``illegal_action="hold"`` (then it is HOLD plus a violation).
Reward
    The team reward ``-a ENS - b travel - c idle - e viol + k crit_restored - q crit_out`` (weights in
    ``EnvConfig.reward``), accrued while the simulator advances and given to every crew; the AEC
    cumulative reward of a crew is what accrued since its last decision.
Infos
    Numbers only (third-party clients build tensors from them): ``t_h`` (the event time),
    ``dt_h`` (time since that crew's last decision) and ``scenario_seed``; all deterministic. The
    scenario itself (family included) is ``env.unwrapped.scenario``.
Termination / truncation
    All crews terminate when all load is restored and no damage is left to confirm; all are
    truncated at the horizon.
An episode with nothing to do
    A scenario without damage is over before any crew is due. ``reset`` still returns live
    agents (PettingZoo requires it): the first agent gets a mask that allows only ``HOLD``, and
    that one step ends the episode (every crew terminated, reward 0).
Illegal actions
    A masked action raises ``ValueError``. Clients that sample without the mask (PettingZoo's
    ``parallel_seed_test``, SuperSuit's vector envs) should pass ``illegal_action="hold"``: a
    masked or out-of-range action then acts as ``HOLD`` and counts a violation (``-e`` in the
    reward). An action must be an integer (a non-integral float is refused in both modes).
"""

from __future__ import annotations

import functools
import operator
import warnings
from dataclasses import replace

import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from pettingzoo import AECEnv
from pettingzoo.utils import wrappers

from ..grid.loader import load_feeder
from ..hazards.families import MIXED_FAMILIES, SPLITS, check_family
from ..hazards.scenario import Scenario, sample_scenario
from ..sim.config import SimConfig
from ..sim.simulator import Simulator
from .config import EnvConfig
from .observation import ObservationBuilder
from .render import render_ansi, render_rgb

__all__ = ["RestorationEnv", "env", "raw_env", "make_config", "RESET_OPTIONS", "as_int"]


#: the keys ``reset(options=...)`` accepts
RESET_OPTIONS = frozenset({"scenario", "scenario_seed", "family", "record"})


def as_int(value, what: str) -> int:
    """``value`` as an int: ints, numpy integers, 0-d integer arrays and integral floats; else ValueError."""
    try:
        return operator.index(value)
    except TypeError:
        pass
    if isinstance(value, (str, bytes)):
        raise ValueError(f"{what} = {value!r} is not an integer")
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{what} = {value!r} is not an integer") from None
    if f != f or f in (float("inf"), float("-inf")) or f != int(f):
        raise ValueError(f"{what} = {value!r} is not an integer (non-integral values are refused, not truncated)")
    return int(f)


class RestorationEnv(AECEnv):
    metadata = {"render_modes": ["ansi", "rgb_array", "human"], "name": "marl_restore_v0", "is_parallelizable": False,
                "render_fps": 2}

    def __init__(self, config: EnvConfig | None = None, render_mode: str | None = None):
        super().__init__()
        self.config = (config or EnvConfig()).validate()
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not one of {self.metadata['render_modes']}")
        self.render_mode = render_mode
        self.feeder = load_feeder(self.config.feeder, protection=self.config.protection)
        self.sim = Simulator(self.feeder, self.config.sim)
        self.layout = self.sim.layout
        self.builder = ObservationBuilder(self.sim)
        self.possible_agents = [f"crew_{k}" for k in range(self.config.n_crews)]
        self.agent_index = {a: k for k, a in enumerate(self.possible_agents)}
        obs_space = self.builder.observation_space(self.layout.n_actions)
        self._obs_spaces = {a: obs_space for a in self.possible_agents}
        self._act_spaces = {a: spaces.Discrete(self.layout.n_actions) for a in self.possible_agents}
        self.state_space = spaces.Box(-np.inf, np.inf, shape=(self.builder.state_size(),), dtype=np.float32)
        self._np_random, _ = seeding.np_random(None)
        self.agents = []
        self.scenario: Scenario | None = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, agent):
        return self._obs_spaces[agent]

    def action_space(self, agent):
        return self._act_spaces[agent]

    @functools.cached_property
    def _graph(self):
        return self.builder.graph_edges()

    def graph_edges(self) -> dict:
        """Static edge indices per edge type (see :mod:`marl_restore.envs.observation`)."""
        return self._graph

    # ------------------------------------------------------------------ episode
    def _draw_scenario(self, options: dict | None) -> Scenario:
        options = options or {}
        if "scenario" in options:
            sc = options["scenario"]
            if not isinstance(sc, Scenario):
                raise TypeError("options['scenario'] must be a marl_restore Scenario")
            return sc
        family = options.get("family", self.config.family)
        check_family("reset option 'family'", family)
        if "scenario_seed" in options:
            seed = as_int(options["scenario_seed"], "reset option 'scenario_seed'")
            if seed < 0:
                raise ValueError(f"reset option 'scenario_seed' = {seed}: must be >= 0")
        else:
            lo, hi = SPLITS[self.config.split]
            seed = int(self._np_random.integers(lo, hi))
        if family == "mixed":
            family = MIXED_FAMILIES[int(self._np_random.integers(len(MIXED_FAMILIES)))]
        return sample_scenario(self.feeder, family, seed, horizon_h=self.config.sim.horizon_h,
                               shift_h=self.config.sim.shift_h)

    def reset(self, seed: int | None = None, options: dict | None = None):
        """Start an episode.

        Args:
            seed: seeds the environment's generator, which draws the scenario seed (from the
                configured split) and, for ``family="mixed"``, the family.
            options: ``{"scenario": Scenario}`` to run a given scenario, or
                ``{"scenario_seed": int, "family": str}`` to sample a given one.
        """
        unknown = sorted(map(str, set(options or {}) - RESET_OPTIONS))
        if unknown:  # a warning, not an error: PettingZoo's api_test resets with options={"options": 1}
            warnings.warn(f"reset: unknown option(s) {', '.join(map(repr, unknown))} ignored; known: "
                          f"{', '.join(sorted(RESET_OPTIONS))}", UserWarning, stacklevel=2)
        if seed is not None:
            self._np_random, _ = seeding.np_random(seed)
        self.scenario = self._draw_scenario(options)
        self.sim.reset(self.scenario, record=bool((options or {}).get("record", False)))
        self.over_at_reset = self.sim.done
        self.agents = list(self.possible_agents)
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self._last_decision_h = {a: 0.0 for a in self.agents}
        self.refresh_infos()
        if self.over_at_reset:  # live agents, HOLD only, one step ends it (module docstring)
            self.agent_selection = self.agents[0]
        else:
            self._select()

    def note_decision(self, agent: str) -> None:
        """Record that ``agent`` decided now (its next ``dt_h`` counts from here)."""
        self._last_decision_h[agent] = float(self.sim.t)

    def refresh_infos(self) -> None:
        """Set ``infos`` for the current simulation time."""
        t = float(self.sim.t)
        sc = self.scenario
        self.infos = {a: {"t_h": t, "dt_h": t - self._last_decision_h[a], "scenario_seed": int(sc.seed)}
                      for a in self.agents}

    def _select(self) -> None:
        if self.sim.done:
            self.terminations = {a: self.sim.terminated for a in self.agents}
            self.truncations = {a: self.sim.truncated and not self.sim.terminated for a in self.agents}
            self.agent_selection = self.agents[0] if self.agents else None
            return
        self.agent_selection = self.possible_agents[self.sim.due_crews()[0]]

    def observe(self, agent):
        return self.builder.observe(self.agent_index[agent])

    def state(self) -> np.ndarray:
        return self.builder.state()

    def step(self, action):
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            if self.agents:
                self.agent_selection = self.agents[0]
            return
        k = self.agent_index[agent]
        if action is None:
            raise ValueError(f"{agent}: action is None while the agent is live; pass an int in "
                             f"[0, {self.layout.n_actions})")
        action = as_int(action, f"{agent}: action")
        if self.over_at_reset:
            self._end_empty_episode(agent, action)
            return
        self.sim.apply(k, action)  # raises on a masked action (default config) before any change
        self._cumulative_rewards[agent] = 0.0
        self.note_decision(agent)
        acc = self.sim.advance() if not self.sim.due_crews() else None
        r = self.config.reward.reward(acc) if acc is not None else 0.0  # violations accrue until then
        self.rewards = {a: r for a in self.agents}
        self._accumulate_rewards()
        self.refresh_infos()
        self._select()
        if self.render_mode == "human":
            print(self.render_text())

    def _end_empty_episode(self, agent: str, action: int) -> None:
        """The one step of an episode that was over at reset: HOLD (or a counted violation)."""
        k = self.agent_index[agent]
        if action != self.layout.hold:
            if self.config.sim.illegal_action == "raise":
                raise ValueError(f"{agent}: action {action} is masked: this episode was over at reset (no damage); "
                                 f"only HOLD ({self.layout.hold}) is allowed")
            self.sim.count_violation(k, action)
        self.over_at_reset = False
        self._cumulative_rewards[agent] = 0.0
        penalty = -self.config.reward.violation * float(action != self.layout.hold)
        self.rewards = {a: penalty for a in self.agents}
        self._accumulate_rewards()
        self.refresh_infos()
        self._select()

    # ------------------------------------------------------------------ rendering
    def render_text(self) -> str:
        return render_ansi(self.sim) if self.scenario is not None else "(not reset)"

    def render(self):
        if self.render_mode is None:
            return None
        if self.render_mode == "ansi":
            return self.render_text()
        if self.render_mode == "rgb_array":
            if self.scenario is None:
                return np.zeros((520, 640, 3), np.uint8)
            return render_rgb(self.sim)
        print(self.render_text())
        return None

    def close(self):
        pass


def make_config(feeder: str = "ieee13", n_crews: int | None = None, family: str = "mixed", **kwargs) -> EnvConfig:
    """An :class:`EnvConfig` from keyword arguments: ``n_crews`` sets ``sim.n_crews``,
    ``illegal_action="hold"`` sets ``sim.illegal_action`` (see the module docstring); the other
    keywords are :class:`EnvConfig` fields (``split``, ``reward``, ``sim``)."""
    given = kwargs.pop("sim", None)
    illegal = kwargs.pop("illegal_action", None)
    if n_crews is not None and given is not None and given.n_crews != n_crews:
        raise ValueError(f"n_crews = {n_crews!r} and sim.n_crews = {given.n_crews!r} disagree: give the crew count once")
    sim = given or SimConfig()
    if n_crews is not None:
        sim = replace(sim, n_crews=n_crews)
    if illegal is not None:
        sim = replace(sim, illegal_action=illegal)
    return EnvConfig(feeder=str(feeder), family=family, sim=sim, **kwargs)


def raw_env(feeder: str = "ieee13", n_crews: int | None = None, family: str = "mixed",
            render_mode: str | None = None, config: EnvConfig | None = None, **kwargs) -> RestorationEnv:
    """The unwrapped AEC environment; see :func:`make_config` for the keyword arguments."""
    return RestorationEnv(config or make_config(feeder, n_crews, family, **kwargs), render_mode=render_mode)


def env(feeder: str = "ieee13", n_crews: int | None = None, family: str = "mixed", render_mode: str | None = None,
        config: EnvConfig | None = None, **kwargs) -> RestorationEnv:
    """The AEC environment (see the module docstring) under PettingZoo's order-enforcing wrapper.

    Same arguments as :func:`raw_env`.
    """
    return wrappers.OrderEnforcingWrapper(raw_env(feeder, n_crews, family, render_mode, config, **kwargs))
