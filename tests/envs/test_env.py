"""Environment behaviour: spaces, rewards, infos, illegal actions, config validation, parallel view."""

import numpy as np
import pytest

from marl_restore.envs import EnvConfig, RewardWeights, env, parallel_env
from marl_restore.envs.observation import FEATURES
from marl_restore.hazards import sample_scenario
from marl_restore.sim import SimConfig


def _run_random(e, seed=0, steps=400):
    rng = np.random.default_rng(seed)
    for agent in e.agent_iter(steps):
        obs, r, term, trunc, info = e.last()
        if term or trunc:
            e.step(None)
            continue
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))


def test_observation_shapes_and_space():
    e = env("ieee123", 6, "combined")
    e.reset(seed=3)
    agent = e.agent_selection
    obs = e.observe(agent)
    space = e.observation_space(agent)
    assert space.contains(obs)
    o = obs["observation"]
    n_c = e.unwrapped.feeder.components.n
    assert o["component"].shape == (n_c, len(FEATURES["component"]))
    assert o["crew"].shape == (6, len(FEATURES["crew"]))
    assert obs["action_mask"].dtype == np.int8 and obs["action_mask"][e.unwrapped.layout.hold] == 1
    for arr in o.values():
        assert arr.dtype == np.float32 and np.all(np.isfinite(arr))
    st = e.unwrapped.state()
    assert e.unwrapped.state_space.contains(st)
    assert e.observation_space(agent) is e.observation_space(agent)
    assert e.action_space(agent) is e.action_space(agent)


def test_component_features_follow_the_simulator():
    e = env("ieee13", 3, "hurricane")
    sc = next(s for s in (sample_scenario("ieee13", "hurricane", k) for k in range(50)) if len(s.initial_known) >= 2)
    e.reset(options={"scenario": sc})
    k = e.unwrapped.agent_index[e.agent_selection]
    comp = e.observe(e.agent_selection)["observation"]["component"]
    sim = e.unwrapped.sim
    assert np.array_equal(comp[:, 0] > 0, sim.net.known)
    t = sim.component_travel_h(k)
    assert np.allclose(comp[np.isfinite(t), 2], t[np.isfinite(t)] / 10.0, atol=1e-5)
    assert np.allclose(comp[:, 4], sim.net.marginal_value_kw() / 1000.0, atol=1e-6)


def test_graph_edges_static():
    e = env("ieee13", 3)
    g = e.unwrapped.graph_edges()
    f = e.unwrapped.feeder
    assert g[("bus", "feeder", "bus")].shape == (2, 2 * f.n_branches)
    assert g[("component", "at", "road")].shape == (2, f.components.n)
    assert g[("road", "segment", "road")].shape == (2, 2 * f.roads.n_edges)
    for arr in g.values():
        assert arr.dtype == np.int64


def test_infos_deterministic_time():
    e = env("ieee13", 3, "hurricane")
    e.reset(seed=5)
    last = {}
    for agent in e.agent_iter(200):
        obs, r, term, trunc, info = e.last()
        assert set(info) >= {"t_h", "dt_h"}
        assert info["dt_h"] >= 0 and info["t_h"] >= last.get(agent, 0.0)
        last[agent] = info["t_h"]
        if term or trunc:
            e.step(None)
            continue
        e.step(e.unwrapped.layout.hold if obs["action_mask"].sum() == 1 else int(np.flatnonzero(obs["action_mask"])[0]))


def test_reward_is_team_reward_of_accruals():
    w = RewardWeights(ens_per_mwh=2.0, travel_per_km=0.5, idle_per_crew_h=0.1, crit_restored=3.0, crit_out_per_h=0.7)
    e = env("ieee13", 3, "combined", reward=w)
    e.reset(seed=2)
    total = 0.0
    rng = np.random.default_rng(0)
    while e.agents:
        agent = e.agent_selection
        obs, r, term, trunc, info = e.last()
        if term or trunc:
            e.step(None)
            continue
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        total += e.unwrapped.rewards["crew_0"]
    m = e.unwrapped.sim.metrics
    n_crit_restored = int(np.sum(~np.isnan(m.crit_restored_at)))
    assert m.crit_out_h > 0  # the storm leaves critical loads out: the shaping term is exercised
    expected = -2.0 * m.ens_mwh - 0.5 * m.travel_km - 0.1 * m.idle_h + 3.0 * n_crit_restored - 0.7 * m.crit_out_h
    assert total == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_illegal_action_raises_by_default():
    e = env("ieee13", 3, "hurricane")
    e.reset(seed=0)
    mask = e.observe(e.agent_selection)["action_mask"]
    bad = int(np.flatnonzero(mask == 0)[0])
    with pytest.raises(ValueError, match=r"crew_\d+: action \d+ \(.*\) is masked as infeasible"):
        e.step(bad)
    # nothing lost: the same agent can still act
    e.step(e.unwrapped.layout.hold)


def test_illegal_action_as_hold_counts_violation():
    e = env("ieee13", 3, "hurricane", sim=SimConfig(illegal_action="hold"))
    e.reset(seed=0)
    mask = e.observe(e.agent_selection)["action_mask"]
    e.step(int(np.flatnonzero(mask == 0)[0]))
    assert e.unwrapped.sim.metrics.violations == 1


def test_reset_options_pin_the_scenario():
    e1, e2 = env("ieee13", 3), env("ieee13", 3)
    e1.reset(options={"scenario_seed": 2_000_005, "family": "flood"})
    e2.reset(seed=99, options={"scenario_seed": 2_000_005, "family": "flood"})
    assert e1.unwrapped.scenario == e2.unwrapped.scenario
    assert e1.unwrapped.scenario.family == "flood"


@pytest.mark.parametrize("kwargs,match", [
    (dict(family="tornado"), "EnvConfig.family"),
    (dict(split="dev"), "EnvConfig.split"),
    (dict(sim=SimConfig(n_crews=0)), "SimConfig.n_crews"),
    (dict(reward=RewardWeights(travel_per_km=float("nan"))), "RewardWeights.travel_per_km"),
    (dict(sim=SimConfig(crew_speed_kmph=float("inf"))), "SimConfig.crew_speed_kmph"),
    (dict(reward=RewardWeights(ens_per_mwh=-1)), "RewardWeights.ens_per_mwh"),
    (dict(sim=SimConfig(shift_h=0)), "SimConfig.shift_h"),
])
def test_config_validation(kwargs, match):
    with pytest.raises(ValueError, match=match):
        EnvConfig(**kwargs).validate()


def test_parallel_due_crews_act_jointly_and_others_hold():
    pe = parallel_env("ieee123", 6, "hurricane")
    obs, infos = pe.reset(seed=4)
    sim = pe.sim
    due = set(sim.due_crews())
    for k, agent in enumerate(pe.agents):
        m = obs[agent]["action_mask"]
        if k not in due:
            assert m.sum() == 1 and m[pe.layout.hold] == 1
    rng = np.random.default_rng(0)
    steps = 0
    while pe.agents and steps < 300:
        acts = {a: int(rng.choice(np.flatnonzero(obs[a]["action_mask"]))) for a in pe.agents}
        obs, rew, term, trunc, infos = pe.step(acts)
        assert len(set(rew.values())) <= 1  # team reward
        steps += 1
    assert sim.metrics.violations == 0
