"""The one episode loop (:func:`run_episode`) and the table of episode metrics.

The loop times the policy itself (wall clock, outside the env); the timings go into the returned
metrics only, never into the simulator's (deterministic) accounting.
"""

from __future__ import annotations

import time
from typing import Callable, NamedTuple

import numpy as np

from .protocol import Policy, env_info

__all__ = ["run_episode", "reveal_truth", "Metric", "METRICS", "METRIC", "TIMING_METRICS", "timing_summary"]


class Metric(NamedTuple):
    """One episode metric: its key in the metrics dict, a label, the unit and a format."""

    name: str
    label: str
    unit: str
    fmt: str

    @property
    def header(self) -> str:
        """``"ENS (MWh)"``: the label with its unit, for tables and axes."""
        return f"{self.label} ({self.unit})" if self.unit else self.label


#: every metric of :func:`run_episode`, in report order (the one table of names, labels and units)
METRICS: tuple[Metric, ...] = (
    Metric("ens_mwh", "ENS", "MWh", "{:.2f}"),
    Metric("crit_t95_min", "Crit. t95", "min", "{:.0f}"),
    Metric("travel_km", "Travel", "km", "{:.1f}"),
    Metric("idle_h", "Idle", "crew-h", "{:.1f}"),
    Metric("decisions", "Decisions", "", "{}"),
    Metric("events", "Events", "", "{}"),
    Metric("replans", "Replans", "", "{}"),
    Metric("violations", "Violations", "", "{}"),
    Metric("reroutes", "Re-routes", "", "{}"),
    Metric("switch_ops", "Switch operations", "", "{}"),
    Metric("patrols", "Patrols", "", "{}"),
    Metric("refuses", "Re-fuses", "", "{}"),
    Metric("joins", "Joined jobs", "", "{}"),
    Metric("clearings", "Tree clearings", "", "{}"),
    Metric("repairs", "Repairs", "", "{}"),
    Metric("hours", "Episode length", "h", "{:.1f}"),
    Metric("runtime_ms_per_decision", "Runtime/decision", "ms", "{:.3f}"),
    Metric("runtime_ms_per_replan", "Runtime/replan", "ms", "{:.3f}"),
    Metric("terminated", "All restored", "", "{}"),
    Metric("truncated", "Truncated", "", "{}"),
)
METRIC = {m.name: m for m in METRICS}
#: wall-clock metrics: the only ones that differ between two runs of the same episode
TIMING_METRICS = ("runtime_ms_per_decision", "runtime_ms_per_replan")


def timing_summary(runtime_ms: list[float], replans: int) -> dict:
    """Mean policy time per decision and total per replan (NaN when the policy never acted)."""
    rt = np.asarray(runtime_ms, float)
    if not len(rt):
        return {"runtime_ms_per_decision": float("nan"), "runtime_ms_per_replan": float("nan")}
    return {"runtime_ms_per_decision": float(rt.mean()), "runtime_ms_per_replan": float(rt.sum() / max(replans, 1))}


def reveal_truth(env, policy) -> None:
    """Give a hindsight policy (``uses_hindsight = True``) the episode's true scenario, after its
    reset; every other policy sees only observations."""
    if getattr(policy, "uses_hindsight", False):
        u = env.unwrapped
        policy.see_scenario(u.scenario, u.feeder, u.sim.config, u.config)


def run_episode(env, policy: Policy, options: dict | None = None, seed: int | None = None,
                on_step: Callable[[float], None] | None = None,
                on_turn: Callable[[str, float, bool, bool, dict], None] | None = None) -> dict:
    """Run ``policy`` for one episode of the AEC ``env`` and return the episode metrics.

    Args:
        env: an AEC env from :func:`marl_restore.envs.env` (wrappers allowed).
        policy: any :class:`~.protocol.Policy`; ``reset(env_info, seed)`` is called after the env's reset.
        options: the env's reset options (e.g. ``{"scenario_seed": 7, "family": "flood"}``).
        seed: seeds the env's reset and is passed to the policy's reset.
        on_step: called with the simulation time after each live decision (progress bars).
        on_turn: called at every turn with ``(agent, reward, terminated, truncated, info)`` from
            ``env.last()``, before the agent acts (trainers collect rewards here).

    Returns:
        The simulator's metrics summary, the policy timings (:data:`TIMING_METRICS`) and
        ``terminated`` / ``truncated``.
    """
    env.reset(seed=seed, options=options)
    policy.reset(env_info(env), seed=seed)
    reveal_truth(env, policy)
    sim = env.unwrapped.sim
    runtime_ms: list[float] = []
    for agent in env.agent_iter():
        obs, reward, term, trunc, info = env.last()
        if on_turn is not None:
            on_turn(agent, reward, term, trunc, info)
        if term or trunc:
            env.step(None)
            continue
        t0 = time.perf_counter()
        action = policy.act(obs, agent)
        runtime_ms.append(1000.0 * (time.perf_counter() - t0))
        env.step(action)
        if on_step is not None:
            on_step(sim.t)
    out = sim.metrics.summary()
    out.update(timing_summary(runtime_ms, out["replans"]))
    out.update(terminated=bool(sim.terminated), truncated=bool(sim.truncated and not sim.terminated))
    return out
