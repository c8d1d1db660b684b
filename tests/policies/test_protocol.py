"""policies.protocol: the Policy protocol, the registry, make_policy errors, env_info, random and hold."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from marl_restore.envs import EnvConfig, env
from marl_restore.policies import (HoldPolicy, Policy, RandomPolicy, available_policies, env_info, make_policy,
                                   policy_module, register)
from marl_restore.policies import protocol
from marl_restore.sim import SimConfig


@pytest.fixture()
def registry(monkeypatch):
    """A scratch copy of the registry (registrations in a test do not leak)."""
    monkeypatch.setattr(protocol, "_REGISTRY", dict(protocol._REGISTRY))
    return protocol._REGISTRY


@pytest.fixture(scope="module")
def e():
    return env(config=EnvConfig(feeder="ieee13", family="hurricane", sim=SimConfig(n_crews=3, horizon_h=24.0)))


def test_register_makes_a_policy_constructible_by_name(registry):
    @register("unit-test-policy")
    class Fixed:
        def __init__(self, action=0, scale=1):
            self.action = action * scale

        def reset(self, env_info, seed=None):
            pass

        def act(self, observation, agent):
            return self.action

    assert Fixed.name == "unit-test-policy" and registry["unit-test-policy"] is Fixed
    assert "unit-test-policy" in available_policies()
    assert policy_module("unit-test-policy") == __name__
    p = make_policy("unit-test-policy", action=3, scale=2)
    assert isinstance(p, Fixed) and p.action == 6 and isinstance(p, Policy)
    assert make_policy("unit-test-policy") is not make_policy("unit-test-policy")  # a new one each call


def test_available_policies_sorted_with_the_lazy_learned_one():
    names = available_policies()
    assert list(names) == sorted(names) and len(set(names)) == len(names)
    assert {"random", "hold", "greedy-value", "travel-aware", "mappo"} <= set(names)
    assert policy_module("mappo") == "marl_restore.policies.learned"
    assert policy_module("random") == "marl_restore.policies.protocol"
    assert policy_module("greedy-value") == "marl_restore.policies.heuristics"
    assert policy_module("no-such-policy") == ""


def test_make_policy_errors():
    with pytest.raises(ValueError, match="nope") as ei:
        make_policy("nope")
    for name in ("random", "hold", "mappo"):
        assert name in str(ei.value)  # it lists what is available
    with pytest.raises(TypeError):
        make_policy("random", temperature=2.0)  # constructor arguments are checked by the class


def test_protocol_is_structural():
    class NoAct:
        name = "x"

        def reset(self, env_info, seed=None):
            pass

    assert isinstance(RandomPolicy(), Policy) and isinstance(HoldPolicy(), Policy)
    assert not isinstance(NoAct(), Policy)
    assert RandomPolicy.name == "random" and HoldPolicy.name == "hold"


def test_env_info_is_static_and_unprivileged(e):
    e.reset(seed=1)
    info = env_info(e)
    u = e.unwrapped
    assert set(info) == {"feeder", "agents", "n_crews", "n_components", "n_switches", "hold", "ret", "graph_edges",
                         "component_xy_km", "component_class", "road_xy_km", "component_road_node",
                         "territory_across_km", "switch_op_h", "layout", "remote_op_h", "refuse_h",
                         "patrol_speed_kmph", "join_factor", "topology", "roads", "crew_speed_kmph", "horizon_h",
                         "shift_h", "rest_h", "max_crews_per_job"}
    # the static structure the rolling MILP reads: the feeder's own objects, no episode state
    assert info["topology"] is u.feeder.topology and info["roads"] is u.feeder.roads
    np.testing.assert_array_equal(info["crew_speed_kmph"], u.sim.fleet.speed_kmph)
    assert info["feeder"] == "ieee13" and info["agents"] == ("crew_0", "crew_1", "crew_2") and info["n_crews"] == 3
    n_c, n_s = u.feeder.components.n, len(u.feeder.topology.switch_names)
    assert (info["n_components"], info["n_switches"]) == (n_c, n_s)
    L = u.layout
    assert info["layout"] == L and (info["hold"], info["ret"]) == (L.n_actions - 2, L.n_actions - 1)
    assert info["territory_across_km"] == 6.0 and info["switch_op_h"] == SimConfig().switch_op_h
    assert info["graph_edges"] is u.graph_edges()
    np.testing.assert_array_equal(info["component_road_node"], u.feeder.roads.component_node)
    # the same for the unwrapped env, and independent of the episode
    assert env_info(u).keys() == info.keys()
    e.reset(seed=2)
    again = env_info(e)
    assert all(np.array_equal(again[k], info[k]) for k in info if k not in ("graph_edges", "topology", "roads"))
    assert again["topology"] is info["topology"] and again["roads"] is info["roads"]


def test_random_policy_is_uniform_over_the_feasible_actions():
    p = RandomPolicy(seed=0)
    p.reset({}, seed=11)
    mask = np.zeros(10, np.int8)
    mask[[1, 4, 5, 9]] = 1
    obs = {"action_mask": mask}
    draws = np.array([p.act(obs, "crew_0") for _ in range(4000)])
    assert set(draws.tolist()) == {1, 4, 5, 9}
    counts = np.array([np.sum(draws == a) for a in (1, 4, 5, 9)])
    assert stats.chisquare(counts).pvalue > 1e-3


def test_random_policy_seeding():
    obs = {"action_mask": np.ones(50, np.int8)}

    def seq(p, n=20):
        return [p.act(obs, "crew_0") for _ in range(n)]

    a, b = RandomPolicy(seed=3), RandomPolicy(seed=3)
    assert seq(a) == seq(b)
    a.reset({}, seed=8)
    b.reset({}, seed=8)
    first = seq(a)
    assert first == seq(b)
    a.reset({}, seed=None)  # None keeps the policy's own stream going
    assert seq(a) != first
    a.reset({}, seed=8)
    assert seq(a) == first


def test_hold_policy_holds(e):
    e.reset(seed=1)
    p = make_policy("hold")
    p.reset(env_info(e), seed=1)
    obs = e.observe(e.agent_selection)
    assert p.act(obs, e.agent_selection) == e.unwrapped.layout.hold
