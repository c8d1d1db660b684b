"""Run one episode of a policy on the AEC environment, timing the policy outside the env."""

from __future__ import annotations

import time
from typing import Callable

from .policy import Policy, env_info

__all__ = ["run_episode"]


def run_episode(env, policy: Policy, options: dict | None = None, seed: int | None = None,
                on_step: Callable[[float], None] | None = None) -> dict:
    """Run ``policy`` for one episode and return the episode metrics (with policy runtime).

    ``on_step(t_h)`` is called after each decision (for progress bars).
    """
    env.reset(seed=seed, options=options)
    policy.reset(env_info(env))
    sim = env.unwrapped.sim
    for agent in env.agent_iter():
        obs, _, term, trunc, _ = env.last()
        if term or trunc:
            env.step(None)
            continue
        t0 = time.perf_counter()
        action = policy.act(obs, agent)
        sim.metrics.runtime_ms.append(1000.0 * (time.perf_counter() - t0))
        env.step(action)
        if on_step is not None:
            on_step(sim.t)
    out = sim.metrics.summary()
    out.update(terminated=bool(sim.terminated), truncated=bool(sim.truncated and not sim.terminated))
    return out
