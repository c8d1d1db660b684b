"""The Policy protocol shared by heuristics and learned policies, the registry, and ``env_info``.

A policy sees what a crew sees: the env's static information (:func:`env_info`) and each
observation. It never reads the simulator's private state.
"""

from __future__ import annotations

import importlib
from typing import Callable, Protocol, runtime_checkable

import numpy as np

__all__ = ["Policy", "BatchPolicy", "register", "make_policy", "policy_class", "available_policies", "env_info", "policy_module",
           "RandomPolicy", "HoldPolicy"]


@runtime_checkable
class Policy(Protocol):
    """``reset(env_info, seed)`` at episode start, then ``act(observation, agent) -> action``.

    ``seed`` is the episode's seed (the scenario seed in evaluation), or None to keep the
    policy's own random stream; deterministic policies ignore it.
    """

    name: str

    def reset(self, env_info: dict, seed: int | None = None) -> None: ...

    def act(self, observation: dict, agent: str) -> int: ...


@runtime_checkable
class BatchPolicy(Policy, Protocol):
    """A :class:`Policy` whose instances can act together (one per episode, several episodes at once).

    :func:`~.episode.run_episodes` groups the pending decisions of its running episodes by
    ``(type(policy), policy.batch_key())`` and calls ``type(policy).act_batch(policies,
    observations, agents)`` once per group, e.g. one batched network forward. The actions must be
    those each ``policy.act(observation, agent)`` would return (batching is a speed-up, never a
    change of behaviour), and each policy's state must advance as if it had acted alone.
    """

    def batch_key(self): ...

    @classmethod
    def act_batch(cls, policies: list, observations: list[dict], agents: list[str]) -> list[int]: ...


_REGISTRY: dict[str, Callable[..., Policy]] = {}
#: policies registered by modules imported on first use (they load torch)
_LAZY: dict[str, str] = {"mappo": "marl_restore.policies.learned", "imitation": "marl_restore.policies.learned",
                         "milp": "marl_restore.policies.milp"}


def register(name: str):
    """Class decorator: make a policy constructible by name (``make_policy(name, **kw)``)."""

    def deco(cls):
        _REGISTRY[name] = cls
        cls.name = name
        return cls

    return deco


def available_policies() -> tuple[str, ...]:
    return tuple(sorted(set(_REGISTRY) | set(_LAZY)))


def policy_module(name: str) -> str:
    """The module that defines policy ``name`` (so worker processes can import and register it)."""
    if name in _LAZY:
        return _LAZY[name]
    cls = _REGISTRY.get(name)
    return getattr(cls, "__module__", "") if cls is not None else ""


def policy_class(name: str) -> type:
    """The class registered as ``name`` (importing its module on first use)."""
    if name not in _REGISTRY and name in _LAZY:
        importlib.import_module(_LAZY[name])  # registers it (loads torch)
    if name not in _REGISTRY:
        raise ValueError(f"unknown method {name!r}; available: {', '.join(available_policies())}")
    return _REGISTRY[name]


def make_policy(name: str, **kwargs) -> Policy:
    """A new policy by registered name; ``kwargs`` go to its constructor."""
    return policy_class(name)(**kwargs)


def env_info(env) -> dict:
    """Static, non-privileged information a policy may read: layout, graph, feeder facts."""
    u = env.unwrapped if hasattr(env, "unwrapped") else env
    return {
        "feeder": u.feeder.name,
        "agents": tuple(u.possible_agents),
        "n_crews": len(u.possible_agents),
        "n_components": u.layout.n_components,
        "n_switches": u.layout.n_switches,
        "layout": u.layout,
        "hold": u.layout.hold,
        "ret": u.layout.ret,
        "graph_edges": u.graph_edges(),
        "component_xy_km": u.feeder.components.xy_km,
        "component_class": u.feeder.components.cls,
        "road_xy_km": u.feeder.roads.xy_km,
        "component_road_node": u.feeder.roads.component_node,
        "territory_across_km": u.feeder.settings.territory_across_km,
        "switch_op_h": u.sim.config.switch_op_h,
        "remote_op_h": u.sim.config.remote_op_h,
        "refuse_h": u.sim.config.refuse_h,
        "patrol_speed_kmph": u.sim.config.patrol_speed_kmph,
        "join_factor": u.sim.config.join_factor,
        # the static structure a utility's dispatcher has in its GIS: the feeder's sections and
        # protection (which load blocks each fault and each switching plan restores), the road map,
        # the fleet's speeds and the shift rules (read by the rolling MILP)
        "topology": u.feeder.topology,
        "roads": u.feeder.roads,
        "crew_speed_kmph": u.sim.fleet.speed_kmph.copy(),
        "horizon_h": u.sim.config.horizon_h,
        "shift_h": u.sim.config.shift_h,
        "rest_h": u.sim.config.rest_h,
        "max_crews_per_job": u.sim.config.max_crews_per_job,
    }


@register("random")
class RandomPolicy:
    """Uniform over the feasible actions; ``reset(..., seed)`` re-seeds it."""

    def __init__(self, seed: int = 0):
        self.seed = seed
        self.rng = np.random.default_rng(seed)

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        if seed is not None:
            self.rng = np.random.default_rng(seed)

    def act(self, observation: dict, agent: str) -> int:
        return int(self.rng.choice(np.flatnonzero(observation["action_mask"])))


@register("hold")
class HoldPolicy:
    """Never dispatches anyone (the do-nothing reference)."""

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.hold = env_info["hold"]

    def act(self, observation: dict, agent: str) -> int:
        return self.hold
