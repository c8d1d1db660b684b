"""policies.episode: run_episode (the one loop), its hooks, the timings kept out of the simulator's metrics."""

from __future__ import annotations

import math

import numpy as np
import pytest

from marl_restore.envs import EnvConfig, env
from marl_restore.policies import (METRIC, METRICS, TIMING_METRICS, EpisodeJob, env_info, make_policy, run_episode,
                                   run_episodes, timing_summary)
from marl_restore.policies import episode as episode_mod
from marl_restore.sim import SimConfig

OPTIONS = {"scenario_seed": 7, "family": "hurricane"}


@pytest.fixture()
def e():
    return env(config=EnvConfig(feeder="ieee13", family="hurricane", sim=SimConfig(n_crews=2, horizon_h=24.0)))


class Recording:
    """Random over feasible actions; records its reset and what it saw."""

    name = "recording"

    def __init__(self, env_):
        self.env = env_
        self.rng = np.random.default_rng(0)
        self.resets, self.acts = [], []

    def reset(self, env_info, seed=None):
        u = self.env.unwrapped
        self.resets.append((env_info["feeder"], seed, u.scenario.seed, float(u.sim.t)))
        self.rng = np.random.default_rng(seed)

    def act(self, observation, agent):
        self.acts.append((agent, float(self.env.unwrapped.sim.t)))
        return int(self.rng.choice(np.flatnonzero(observation["action_mask"])))


def test_metrics_table():
    names = [m.name for m in METRICS]
    assert len(set(names)) == len(names) and set(TIMING_METRICS) <= set(names)
    assert METRIC["ens_mwh"].header == "ENS (MWh)" and METRIC["decisions"].header == "Decisions"
    assert METRIC["crit_t95_min"].fmt.format(12.6) == "13"


def test_run_episode_returns_the_sim_summary_plus_timings(e):
    pol = Recording(e)
    out = run_episode(e, pol, options=OPTIONS, seed=5)
    sim = e.unwrapped.sim
    assert list(out) == [m.name for m in METRICS]  # every metric of the table, in its order
    summary = sim.metrics.summary()
    assert {k: out[k] for k in summary} == summary
    assert not set(TIMING_METRICS) & set(summary)    # the simulator's metrics hold no wall-clock data
    assert out["decisions"] == len(pol.acts) and out["replans"] == len({t for _, t in pol.acts})
    assert out["truncated"] is True and out["terminated"] is False and out["hours"] == 24.0
    # reset after the env's reset, with the episode seed; the scenario comes from the options
    # (the simulator already stands at the first decision point)
    assert pol.resets == [("ieee13", 5, 7, pol.acts[0][1])]


def test_timings_by_hand_with_a_fake_clock(e, monkeypatch):
    ticks = iter(np.arange(0.0, 1e4, 0.004))     # each call advances 4 ms: every act takes 4 ms
    monkeypatch.setattr(episode_mod.time, "perf_counter", lambda: float(next(ticks)))
    out = run_episode(e, make_policy("greedy-value"), options=OPTIONS, seed=5)
    assert out["runtime_ms_per_decision"] == pytest.approx(4.0)
    assert out["runtime_ms_per_replan"] == pytest.approx(4.0 * out["decisions"] / out["replans"])


def test_timing_does_not_change_the_episode(e, monkeypatch):
    fast = run_episode(e, make_policy("random", seed=1), options=OPTIONS, seed=5)
    ticks = iter(np.arange(0.0, 1e6, 37.0))      # a policy that takes 37 s per decision
    monkeypatch.setattr(episode_mod.time, "perf_counter", lambda: float(next(ticks)))
    slow = run_episode(e, make_policy("random", seed=1), options=OPTIONS, seed=5)
    det = [m.name for m in METRICS if m.name not in TIMING_METRICS]
    assert {k: slow[k] for k in det} == {k: fast[k] for k in det}
    assert slow["runtime_ms_per_decision"] == pytest.approx(37_000.0)
    assert e.unwrapped.sim.metrics.summary() == {k: slow[k] for k in e.unwrapped.sim.metrics.summary()}


def test_same_seed_same_episode(e):
    a = run_episode(e, make_policy("random"), options=None, seed=12)
    fp = e.unwrapped.scenario.fingerprint()
    b = run_episode(e, make_policy("random"), options=None, seed=12)
    assert e.unwrapped.scenario.fingerprint() == fp
    det = [m.name for m in METRICS if m.name not in TIMING_METRICS]
    assert {k: a[k] for k in det} == {k: b[k] for k in det}


def test_on_turn_and_on_step_hooks(e):
    turns, steps = [], []
    pol = Recording(e)
    out = run_episode(e, pol, options=OPTIONS, seed=5,
                      on_turn=lambda a, r, term, trunc, info: turns.append((a, r, term, trunc, dict(info))),
                      on_step=steps.append)
    live = [t for t in turns if not (t[2] or t[3])]
    dead = [t for t in turns if t[2] or t[3]]
    # one turn per live decision (before the act), then one dead step per agent at the end
    assert len(live) == len(pol.acts) == out["decisions"] == len(steps)
    assert [a for a, *_ in live] == [a for a, _ in pol.acts]
    assert sorted(a for a, *_ in dead) == ["crew_0", "crew_1"] and turns[-2:] == dead
    assert all(t[3] and not t[2] for t in dead)          # truncated at the 24 h horizon
    # on_turn sees the time of the decision; on_step sees the time after it
    assert [t[4]["t_h"] for t in live] == [t for _, t in pol.acts]
    assert steps == sorted(steps) and steps[-1] == 24.0 and all(s >= t for s, (_, t) in zip(steps, pol.acts))
    assert all(isinstance(t[1], float) and math.isfinite(t[1]) for t in turns)
    assert all(t[4]["scenario_seed"] == 7 for t in turns)


def test_timing_summary_by_hand():
    assert timing_summary([1.0, 2.0, 3.0], replans=2) == {"runtime_ms_per_decision": 2.0,
                                                          "runtime_ms_per_replan": 3.0}
    assert timing_summary([5.0], replans=0) == {"runtime_ms_per_decision": 5.0, "runtime_ms_per_replan": 5.0}
    empty = timing_summary([], replans=4)
    assert math.isnan(empty["runtime_ms_per_decision"]) and math.isnan(empty["runtime_ms_per_replan"])


def test_an_episode_over_at_reset(e):
    # no damage: over before any crew is due; the first agent gets one HOLD-only turn, the simulator no decision
    from marl_restore.hazards import handbuilt_scenario

    sc = handbuilt_scenario(e.unwrapped.feeder, {}, horizon_h=24.0)
    pol = make_policy("hold")
    masks = []
    act = pol.act
    pol.act = lambda obs, agent: masks.append(obs["action_mask"].copy()) or act(obs, agent)
    out = run_episode(e, pol, options={"scenario": sc})
    hold = env_info(e)["hold"]
    assert len(masks) == 1 and np.flatnonzero(masks[0]).tolist() == [hold]
    assert out["decisions"] == 0 and out["terminated"] is True and out["truncated"] is False
    assert out["ens_mwh"] == 0.0 and out["hours"] == 0.0


# ---------------------------------------------------------------- lockstep episodes (run_episodes)
def _envs(n):
    cfg = EnvConfig(feeder="ieee13", family="hurricane", sim=SimConfig(n_crews=2, horizon_h=24.0))
    return [env(config=cfg) for _ in range(n)]


def _det(m):
    return {k: v for k, v in m.items() if k not in TIMING_METRICS}


def test_lockstep_episodes_equal_episodes_played_alone():
    seeds = [5, 6, 7, 8, 9]
    alone = [run_episode(_envs(1)[0], make_policy("random", seed=s), options={"scenario_seed": s, "family": "hurricane"},
                         seed=s) for s in seeds]
    envs = _envs(3)
    jobs = [EpisodeJob(None, make_policy("random", seed=s), options={"scenario_seed": s, "family": "hurricane"}, seed=s)
            for s in seeds]
    got = dict(run_episodes(jobs, n_envs=3, env_for=lambda job, slot: envs[slot]))
    assert sorted(got) == list(range(5))
    assert [_det(got[i]) for i in range(5)] == [_det(m) for m in alone]
    # one env: jobs in order
    order = [i for i, _ in run_episodes([EpisodeJob(e, make_policy("hold")) for e in _envs(3)])]
    assert order == [0, 1, 2]


class Batched(Recording):
    """A BatchPolicy: act_batch must give what act gives; it records the batch sizes."""

    batches: list = []

    def batch_key(self):
        return "k"

    @classmethod
    def act_batch(cls, policies, observations, agents):
        cls.batches.append(len(policies))
        return [p.act(o, a) for p, o, a in zip(policies, observations, agents)]


def test_batch_policies_act_together_and_share_the_time(monkeypatch):
    envs = _envs(3)
    pols = [Batched(e) for e in envs]
    jobs = [EpisodeJob(e, p, options={"scenario_seed": 10 + i, "family": "hurricane"}, seed=i)
            for i, (e, p) in enumerate(zip(envs, pols))]
    ticks = iter(np.arange(0.0, 1e6, 0.006))  # every batched call takes 6 ms
    monkeypatch.setattr(episode_mod.time, "perf_counter", lambda: float(next(ticks)))
    Batched.batches = []
    got = dict(run_episodes(jobs, n_envs=3))
    assert max(Batched.batches) == 3 and sum(Batched.batches) == sum(len(p.acts) for p in pols)
    for i, m in got.items():
        alone = run_episode(_envs(1)[0], Recording(envs[i]), options=jobs[i].options, seed=i)
        assert _det(m) == _det(alone)
        assert m["runtime_ms_per_decision"] <= 6.0 + 1e-9  # a shared call's 6 ms split over its decisions


def test_running_episodes_may_not_share_an_env_or_a_policy():
    e = _envs(1)[0]
    with pytest.raises(ValueError, match="shares its env"):
        list(run_episodes([EpisodeJob(e, make_policy("hold")), EpisodeJob(e, make_policy("hold"))], n_envs=2))
    p = make_policy("hold")
    with pytest.raises(ValueError, match="shares its policy"):
        list(run_episodes([EpisodeJob(x, p) for x in _envs(2)], n_envs=2))
    with pytest.raises(ValueError, match="n_envs"):
        list(run_episodes([], n_envs=0))
