"""Edge cases that third-party clients hit: episodes over at reset, numeric infos, action and option checks."""

import functools
import warnings

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, seed_test

from marl_restore.envs import SeedOffset, env, parallel_env

pytestmark = pytest.mark.filterwarnings("ignore:Observation")

#: reset seeds whose scenario has no damage (found by the sweep below)
OVER_AT_RESET = {("ieee13", 3): 2, ("ieee123", 6): 8}


@pytest.mark.parametrize("feeder,k", [("ieee13", 3), ("ieee123", 6)])
def test_sweep_200_reset_seeds(feeder, k):
    """Every one of 200 consecutive reset seeds starts live with a usable mask; those over at reset end in one step.

    (``benchmarks/bench_conformance.py`` runs PettingZoo's full tests on all 200 seeds.)"""
    e = env(feeder, k)
    hold = e.unwrapped.layout.hold
    over = 0
    for s in range(200):
        e.reset(seed=s)
        assert not any(e.terminations.values()) and not any(e.truncations.values()), s
        assert e.agents == e.possible_agents
        obs, _, term, trunc, info = e.last()
        assert obs["action_mask"].sum() >= 1 and obs["action_mask"][hold] == 1
        assert all(isinstance(v, (int, float)) for v in info.values()), info
        if e.unwrapped.over_at_reset:
            over += 1
            assert obs["action_mask"].sum() == 1
            e.step(hold)
            assert all(e.terminations.values()) and e.unwrapped.sim.terminated
            for _ in e.agent_iter():
                e.step(None)
            assert e.agents == []
    assert over >= 5  # the edge case is common (no damage at all): ieee13 38 of 200, ieee123 14 of 200


@pytest.mark.parametrize("feeder,k", sorted(OVER_AT_RESET))
def test_conformance_on_a_seed_that_is_over_at_reset(feeder, k):
    s = OVER_AT_RESET[(feeder, k)]
    probe = env(feeder, k)
    probe.reset(seed=s)
    assert probe.unwrapped.over_at_reset
    api_test(SeedOffset(env(feeder, k), s), num_cycles=20)
    seed_test(lambda: SeedOffset(env(feeder, k), s), num_cycles=10)
    p = parallel_env(feeder, k)  # the parallel view on the same seed
    reset = p.reset
    p.reset = lambda seed=None, options=None: reset(seed=s if seed is None else s + seed, options=options)
    parallel_api_test(p, num_cycles=20)


def test_over_at_reset_semantics_aec_and_parallel():
    e = env("ieee13", 3)
    e.reset(seed=2)
    hold = e.unwrapped.layout.hold
    with pytest.raises(ValueError, match="over at reset"):
        e.step(0)
    assert not any(e.terminations.values())  # the refused action changed nothing
    e.step(hold)
    assert all(e.terminations.values()) and e.rewards == {a: 0.0 for a in e.possible_agents}
    p = parallel_env("ieee13", 3)
    _, infos = p.reset(seed=2)
    _, rew, term, trunc, _ = p.step({a: hold for a in p.agents})
    assert all(term.values()) and not any(trunc.values()) and set(rew.values()) == {0.0} and p.agents == []
    ph = parallel_env("ieee13", 3, illegal_action="hold")
    ph.reset(seed=2)
    _, rew, term, _, _ = ph.step({a: 0 for a in ph.agents})  # sampled without the mask: violations
    assert all(term.values()) and ph.sim.metrics.violations == 3
    assert set(rew.values()) == {-3 * ph.config.reward.violation}


def test_infos_are_numeric_and_scenario_is_on_the_env():
    e = env("ieee13", 3, "flood")
    e.reset(seed=1)
    info = e.last()[4]
    assert set(info) == {"t_h", "dt_h", "scenario_seed"} and all(isinstance(v, (int, float)) for v in info.values())
    assert e.unwrapped.scenario.family == "flood" and info["scenario_seed"] == e.unwrapped.scenario.seed


def test_actions_must_be_integers():
    e = env("ieee13", 3, "hurricane")
    e.reset(seed=0)
    a = int(np.flatnonzero(e.last()[0]["action_mask"])[0])
    before = e.unwrapped.sim.metrics.decisions
    for bad in (a + 0.99, np.float32(e.unwrapped.layout.hold + 0.9), "3", None.__class__):
        with pytest.raises(ValueError, match="not an integer"):
            e.step(bad)
    assert e.unwrapped.sim.metrics.decisions == before
    e.step(np.array(a))  # a 0-d integer array and an integral float are integers
    e2 = env("ieee13", 3, "hurricane")
    e2.reset(seed=0)
    e2.step(float(a))
    assert e2.unwrapped.sim.metrics.decisions == e.unwrapped.sim.metrics.decisions


def test_reset_options_are_checked():
    e = env("ieee13", 3)
    with pytest.raises(ValueError, match="scenario_seed"):
        e.reset(options={"scenario_seed": 1.7})
    with pytest.raises(ValueError, match="scenario_seed"):
        e.reset(options={"scenario_seed": -3})
    with pytest.raises(ValueError, match="family"):
        e.reset(options={"scenario_seed": 1, "family": "tornado"})
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        e.reset(options={"scenario_seed": 1, "sceanrio": 4})
    assert any("'sceanrio'" in str(x.message) for x in w)
    e.reset(options={"scenario_seed": np.int64(5), "family": "flood"})
    assert e.unwrapped.scenario.seed == 5


def test_parallel_step_refuses_unknown_agents_and_checks_everything_first():
    p = parallel_env("ieee123", 6, "hurricane", illegal_action="hold")
    obs, _ = p.reset(seed=4)
    with pytest.raises(ValueError, match="crew_99"):
        p.step({**{a: p.layout.hold for a in p.agents}, "crew_99": 0})
    # one crew's action is out of range: in hold mode it is a violation, and the other crews still act
    due = [a for a in p.agents if obs[a]["action_mask"].sum() > 1]
    assert due
    acts = {a: p.layout.hold for a in p.agents}
    acts[due[0]] = int(np.flatnonzero(obs[due[0]]["action_mask"][:-2])[0]) if obs[due[0]]["action_mask"][:-2].any() \
        else p.layout.hold
    acts[p.agents[-1]] = 10 ** 6
    p.step(acts)
    assert p.sim.metrics.violations == 1
    pr = parallel_env("ieee123", 6, "hurricane")
    pr.reset(seed=4)
    decisions = pr.sim.metrics.decisions
    acts2 = dict(acts)
    with pytest.raises(ValueError, match="out of range"):
        pr.step(acts2)
    assert pr.sim.metrics.decisions == decisions  # nothing was applied


def test_seed_offset_wrapper():
    a, b = SeedOffset(env("ieee13", 3), 100), env("ieee13", 3)
    a.reset(seed=5)
    b.reset(seed=105)
    assert a.unwrapped.scenario == b.unwrapped.scenario
    a.reset()
    b.reset(seed=100)
    assert a.unwrapped.scenario == b.unwrapped.scenario


@pytest.mark.parametrize("maker", [functools.partial(env, "ieee13", 3, "hurricane"),
                                   functools.partial(parallel_env, "ieee13", 3, "hurricane")])
def test_illegal_action_kwarg_reaches_the_simulator(maker):
    assert maker(illegal_action="hold").unwrapped.sim.config.illegal_action == "hold"
    assert maker().unwrapped.sim.config.illegal_action == "raise"
    with pytest.raises(ValueError, match="illegal_action"):
        maker(illegal_action="ignore")
