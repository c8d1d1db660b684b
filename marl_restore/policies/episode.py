"""The one episode loop (:func:`run_episodes`, and :func:`run_episode` for one episode) and the
table of episode metrics.

:func:`run_episodes` plays several episodes in lockstep: it advances every running environment to
its next live decision, then lets the policies act on all of them at once -- policies that
implement :class:`~.protocol.BatchPolicy` (the learned ones) in one call per batch key (one
batched network forward), the others one by one -- and steps each environment with its action.
Each episode sees exactly the sequence of calls :func:`run_episode` makes for it alone (its env
and its policy are its own), so its result does not depend on what it shared the lockstep with.

The loop times the policy itself (wall clock, outside the env); a batched call's time is shared
equally by its decisions. The timings go into the returned metrics only, never into the
simulator's (deterministic) accounting.
"""

from __future__ import annotations

import time
from collections import deque
from dataclasses import dataclass
from typing import Any, Callable, Iterable, Iterator, NamedTuple

import numpy as np

from .protocol import Policy, env_info

__all__ = ["run_episode", "run_episodes", "EpisodeJob", "reveal_truth", "Metric", "METRICS", "METRIC",
           "TIMING_METRICS", "timing_summary"]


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
    Metric("crit_out_h", "Crit. out", "load-h", "{:.1f}"),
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


@dataclass
class EpisodeJob:
    """One episode for :func:`run_episodes`.

    Attributes:
        env: the AEC env to play it in -- or, when :func:`run_episodes` is given ``env_for``,
            anything that function turns into an env.
        policy: its policy (one instance per running episode: a policy holds per-episode state).
        options: the env's reset options (e.g. ``{"scenario_seed": 7, "family": "flood"}``).
        seed: seeds the env's reset and is passed to the policy's reset.
        on_step: called with the simulation time after each live decision (progress bars).
        on_turn: called at every turn with ``(agent, reward, terminated, truncated, info)`` from
            ``env.last()``, before the agent acts (trainers collect rewards here).
    """

    env: Any
    policy: Policy
    options: dict | None = None
    seed: int | None = None
    on_step: Callable[[float], None] | None = None
    on_turn: Callable[[str, float, bool, bool, dict], None] | None = None


class _Running:
    """An episode in progress: its job, env and policy timings."""

    def __init__(self, index: int, job: EpisodeJob, env):
        self.index, self.job, self.env = index, job, env
        self.sim = env.unwrapped.sim
        self.runtime_ms: list[float] = []
        env.reset(seed=job.seed, options=job.options)
        job.policy.reset(env_info(env), seed=job.seed)
        reveal_truth(env, job.policy)
        self.turns = iter(env.agent_iter())

    def next_decision(self):
        """Advance to the next live turn: ``(observation, agent)``, or None when the episode is over."""
        env, job = self.env, self.job
        for agent in self.turns:  # resumed where the last call returned
            obs, reward, term, trunc, info = env.last()
            if job.on_turn is not None:
                job.on_turn(agent, reward, term, trunc, info)
            if term or trunc:
                env.step(None)
                continue
            return obs, agent
        return None

    def step(self, action: int) -> None:
        self.env.step(action)
        if self.job.on_step is not None:
            self.job.on_step(self.sim.t)

    def summary(self) -> dict:
        sim = self.sim
        out = sim.metrics.summary()
        out.update(timing_summary(self.runtime_ms, out["replans"]))
        stats = getattr(self.job.policy, "episode_stats", None)
        if callable(stats):  # a policy's own counters (the MILP's solves)
            out.update(stats())
        out.update(terminated=bool(sim.terminated), truncated=bool(sim.truncated and not sim.terminated))
        return out


def _act(requests: list) -> list[int]:
    """Actions for ``[(running, observation, agent), ...]``: batched per :class:`BatchPolicy` key, timed."""
    actions: list = [None] * len(requests)
    groups: dict = {}
    for i, (run, _, _) in enumerate(requests):
        p = run.job.policy
        key = (type(p), p.batch_key()) if callable(getattr(p, "act_batch", None)) else ("single", i)
        groups.setdefault(key, []).append(i)
    for key, idx in groups.items():
        t0 = time.perf_counter()
        if key[0] == "single":
            run, obs, agent = requests[idx[0]]
            out = [run.job.policy.act(obs, agent)]
        else:
            out = key[0].act_batch([requests[i][0].job.policy for i in idx], [requests[i][1] for i in idx],
                                   [requests[i][2] for i in idx])
        ms = 1000.0 * (time.perf_counter() - t0) / len(idx)
        for i, a in zip(idx, out):
            actions[i] = a
            requests[i][0].runtime_ms.append(ms)
    return actions


def run_episodes(jobs: Iterable[EpisodeJob], n_envs: int = 1,
                 env_for: Callable[[EpisodeJob, int], Any] | None = None) -> Iterator[tuple[int, dict]]:
    """Play ``jobs``, up to ``n_envs`` of them at once in lockstep; yields ``(job index, metrics)``
    as each episode ends (in job order when ``n_envs`` is 1).

    Args:
        jobs: the episodes (see :class:`EpisodeJob`).
        n_envs: episodes running at once; their pending decisions are acted on together.
        env_for: ``env_for(job, slot)`` -> the env to play ``job`` in, where ``slot`` (0..n_envs-1)
            is the place it runs in: episodes running at once never share a slot, so an env kept
            per slot is never used by two of them. Default: ``job.env``.

    Yields:
        The job's index and its metrics, as :func:`run_episode` returns them.
    """
    if n_envs < 1:
        raise ValueError(f"run_episodes: n_envs = {n_envs!r} must be >= 1")
    queue = deque(enumerate(jobs))
    running: dict[int, _Running] = {}
    in_use: set[int] = set()

    def start(slot: int) -> None:
        i, job = queue.popleft()
        env = env_for(job, slot) if env_for is not None else job.env
        for obj, what in ((env, "env"), (job.policy, "policy")):
            if id(obj) in in_use:
                raise ValueError(f"run_episodes: job {i} shares its {what} with an episode still running; "
                                 "give each running episode its own (or pass env_for)")
        in_use.update((id(env), id(job.policy)))
        running[slot] = _Running(i, job, env)

    for slot in range(min(n_envs, len(queue))):
        start(slot)
    while running:
        requests = []
        for slot in sorted(running):
            while slot in running:
                run = running[slot]
                nxt = run.next_decision()
                if nxt is not None:
                    requests.append((run, *nxt))
                    break
                del running[slot]
                in_use.difference_update((id(run.env), id(run.job.policy)))
                yield run.index, run.summary()
                if queue:
                    start(slot)
        for (run, _, _), a in zip(requests, _act(requests)):
            run.step(a)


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
    job = EpisodeJob(env, policy, options=options, seed=seed, on_step=on_step, on_turn=on_turn)
    return next(run_episodes([job]))[1]
