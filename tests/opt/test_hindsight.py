"""The hindsight bound: hand-computed values on hand-built feeders, its parts (dominators, duty
hours, earliest arrival, the job sequence), and validity against every method on many scenarios."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from marl_restore.envs.config import EnvConfig
from marl_restore.envs.restore_env import env as make_env
from marl_restore.eval import EvalConfig, scenario_list
from marl_restore.grid import load_feeder
from marl_restore.hazards import handbuilt_scenario
from marl_restore.opt import hindsight_bound
from marl_restore.opt.hindsight import (bucket_edges_h, duty_hours, release_h, restoration_order,
                                        section_dominators)
from marl_restore.policies import make_policy, run_episode
from marl_restore.sim import SimConfig, Simulator
from marl_restore.sim.fleet import Fleet

from sim.test_operations_v2 import ops  # noqa: F401  (the fixture; tests/ is on sys.path: pytest rootdir insertion)
from sim.tiny import POLE_L1, POLE_L2, POLE_L3, write_tiny_feeder


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return load_feeder(write_tiny_feeder(tmp_path_factory.mktemp("tiny4")))


def one_crew(**kw) -> SimConfig:
    base = dict(n_crews=1, fleet=(("line", 1),), shift_starts_h=(), break_h=0.0, horizon_h=48.0)
    base.update(kw)
    return SimConfig(**base)


def test_one_pole_one_crew_by_hand(tiny):
    """Pole L1 (the breaker zone: all 600 kW) takes 10 h; release r = the drive from the depot.
    LP (served share <= completed share at each bucket end): 0.6 MW * (4.5 + r) h; MIP (served only
    once complete, i.e. from the end of bucket 10): 0.6 * 10; the simulator: 0.6 * (10 + r)."""
    cfg = one_crew()
    sc = handbuilt_scenario(tiny, {POLE_L1: 10.0}, estimate_h=10.0, horizon_h=48.0)
    sim = Simulator(tiny, cfg)
    sim.reset(sc)
    r = float(sim.component_travel_h(0)[POLE_L1])
    fleet = Fleet.build(cfg, len(tiny.depots))
    assert release_h(tiny, fleet, sc, fleet.can_repair, 48.0, cfg)[POLE_L1] == pytest.approx(r)  # rho = 1: exact
    assert 0 < r < 1
    lp = hindsight_bound(tiny, cfg, sc)
    mip = hindsight_bound(tiny, cfg, sc, integer=True)
    assert lp.bound_mwh == pytest.approx(0.6 * (4.5 + r), rel=1e-5)
    assert mip.bound_mwh == pytest.approx(0.6 * 10.0, rel=1e-5)
    sim.apply(0, sim.layout.action("repair", POLE_L1))
    while not sim.done:
        for k in sim.due_crews():
            sim.apply(k, sim.layout.hold)
        sim.advance()
    assert sim.metrics.ens_mwh == pytest.approx(0.6 * (10.0 + r), rel=1e-9)
    assert lp.bound_mwh <= mip.bound_mwh <= sim.metrics.ens_mwh
    assert lp.completion_h[0] == 11.0 and mip.completion_h[0] == 11.0


def test_two_crews_on_one_job_are_0_6x(tiny):
    """Two crews may share a job (rate 1 / 0.6): 10 h of work completes no earlier than r + 6 h;
    with max_crews_per_job=1 no earlier than r + 10 h (the MIP's completion bucket shows it)."""
    sc = handbuilt_scenario(tiny, {POLE_L1: 10.0}, estimate_h=10.0, horizon_h=48.0)
    two = hindsight_bound(tiny, one_crew(n_crews=2, fleet=(("line", 2),)), sc, integer=True)
    single = hindsight_bound(tiny, one_crew(n_crews=2, fleet=(("line", 2),), max_crews_per_job=1), sc, integer=True)
    assert two.completion_h[0] == 7.0 and single.completion_h[0] == 11.0
    assert two.bound_mwh == pytest.approx(0.6 * 6.0, rel=1e-5)


def test_off_shift_hours_give_no_work(tiny):
    """One crew working 16 h on, 8 h off from t=0 on a 20 h pole: 16 h by t=16, 4 more from t=24:
    complete at 28 at the earliest (the 2-h buckets after the first day end at 28)."""
    cfg = one_crew(shift_starts_h=(0.0,), shift_h=16.0, rest_h=8.0)
    sc = handbuilt_scenario(tiny, {POLE_L1: 20.0}, estimate_h=20.0, horizon_h=48.0)
    mip = hindsight_bound(tiny, cfg, sc, integer=True)
    assert mip.completion_h[0] == 30.0  # 16 h by 16, 4 h in 24..28 plus the drive: the bucket 28..30
    assert mip.bound_mwh == pytest.approx(0.6 * 28.0, rel=1e-5)  # the bucket 28..30 counts as served


def test_duty_hours_of_a_rotation():
    cfg = SimConfig(n_crews=3, fleet=(("line", 3),), shift_h=16.0, rest_h=8.0, shift_starts_h=(0.0, 8.0, 16.0))
    fleet = Fleet.build(cfg, 1)
    d = duty_hours(cfg, fleet, np.array([8.0, 30.0, 40.0]))
    np.testing.assert_allclose(d[0], [8.0, 16.0 + 6.0, 16.0 + 16.0])
    np.testing.assert_allclose(d[1], [0.0, 16.0, 16.0 + 8.0])
    np.testing.assert_allclose(d[2], [0.0, 14.0, 16.0 + 0.0])
    fit = replace(cfg, job_rule="fit")  # overtime allowed: every crew counts as on from its first shift
    np.testing.assert_allclose(duty_hours(fit, fleet, np.array([30.0]))[:, 0], [30.0, 22.0, 14.0])


def test_dominators_see_the_tie(ops):
    """ops: S -BRK- A -SW1- B -F2- C and S -R3- D -TIE(open)- B: B is fed through A or through the
    tie, so only C has a dominator other than itself and the source (B)."""
    topo = ops.topology
    sec = {b.name: int(topo.bus_section[i]) for i, b in enumerate(ops.buses)}
    dom = section_dominators(topo)
    names = {v: k for k, v in sec.items()}
    got = {names[s]: {names[j] for j in dom[s]} for s in range(topo.n_sections)}
    assert got == {"S": {"S"}, "A": {"A", "S"}, "B": {"B", "S"}, "C": {"C", "B", "S"}, "D": {"D", "S"}}


def test_a_closed_road_delays_the_release(tiny):
    """Shutting every road segment until t=5 h: the crew waits at the road until 5 h, then drives."""
    sc0 = handbuilt_scenario(tiny, {POLE_L3: 2.0}, horizon_h=48.0)
    shut = {e: (0.0, 5.0) for e in range(tiny.roads.n_edges)}
    sc = handbuilt_scenario(tiny, {POLE_L3: 2.0}, horizon_h=48.0, closures=shut)
    cfg = one_crew()
    fleet = Fleet.build(cfg, 1)
    r0 = release_h(tiny, fleet, sc0, fleet.can_repair, 48.0, cfg)[POLE_L3]
    r = release_h(tiny, fleet, sc, fleet.can_repair, 48.0, cfg)[POLE_L3]
    leg_h = float(tiny.roads.depot_leg_km[0]) / float(fleet.speed_kmph[0])  # walked before the wait at the road
    assert int(tiny.roads.component_node[POLE_L3]) != int(tiny.roads.depot_node[0])
    assert r == pytest.approx(5.0 + r0 - leg_h)


def test_sequence_follows_the_chain_and_the_ratio(tiny, ops):
    """A chain of faults is repaired from the source down; independent laterals by kW per hour."""
    cfg = one_crew()
    sc = handbuilt_scenario(tiny, {POLE_L3: 1.0, POLE_L2: 1.0, POLE_L1: 1.0})
    assert list(restoration_order(tiny, cfg, sc)) == [POLE_L1, POLE_L2, POLE_L3]
    names = ops.components.names
    l2 = next(i for i, n in enumerate(names) if n.startswith("pole:L2"))
    l3 = next(i for i, n in enumerate(names) if n.startswith("pole:L3"))
    # C: 250 kW for 10 h (25 kW/h) before D: 50 kW for 5 h (10 kW/h); and the reverse when D is quick
    assert list(restoration_order(ops, cfg, handbuilt_scenario(ops, {l2: 10.0, l3: 5.0}))) == [l2, l3]
    assert list(restoration_order(ops, cfg, handbuilt_scenario(ops, {l2: 10.0, l3: 1.0}))) == [l3, l2]


def test_bucket_edges():
    e = bucket_edges_h(100.0)
    assert e[0] == 0 and e[-1] == 100 and np.all(np.diff(e) > 0)
    assert set(np.diff(e[e <= 24])) == {1.0} and set(np.diff(e[(e >= 24) & (e <= 72)])) == {2.0}
    with pytest.raises(ValueError, match="fine_h"):
        bucket_edges_h(10.0, 0.3)


@pytest.mark.parametrize("feeder,K,n", [("ieee13", 6, 8), ("ieee123", 12, 2)])
def test_bound_below_every_method(feeder, K, n):
    """On test scenarios of every family: bound <= ENS of random, the heuristics and the incumbent;
    the MIP bound lies between the LP bound and the incumbent."""
    cfg = EnvConfig(feeder=feeder, family="mixed", split="test", sim=replace(EnvConfig().sim, n_crews=K))
    e = make_env(config=cfg)
    u = e.unwrapped
    checked = mip_solved = 0
    for seed, fam in scenario_list(EvalConfig(feeder=feeder, n_crews=K, n_scenarios=n, seed_offset=7)):
        inc = make_policy("hindsight")
        m_inc = run_episode(e, inc, options={"scenario_seed": seed, "family": fam}, seed=seed)
        bound = inc.result.bound_mwh
        assert inc.result.status in ("Optimal", "Empty")
        ens = {"hindsight": m_inc["ens_mwh"]}
        for m in ("random", "greedy-value", "travel-aware", "switch-greedy"):
            ens[m] = run_episode(e, make_policy(m), options={"scenario_seed": seed, "family": fam}, seed=seed)["ens_mwh"]
        assert all(bound <= v + 1e-9 for v in ens.values()), (seed, fam, bound, ens)
        assert ens["hindsight"] <= min(ens[m] for m in ("greedy-value", "travel-aware", "switch-greedy")) + 1e-9
        assert ens["hindsight"] == pytest.approx(inc.candidates[inc.chosen], abs=1e-9)  # what it chose, it got
        if feeder == "ieee13" and u.scenario.n_damaged:
            # the MIP's dual bound is valid at any stop; it is at least the LP's once HiGHS has solved the
            # root, which a loaded machine may not reach within the cap, so that side is checked where it
            # finished (4 of the 6 damaged storms take under 0.5 s, the other 2 stop at the cap)
            mip = hindsight_bound(u.feeder, u.sim.config, u.scenario, integer=True, time_limit_s=1.0)
            assert mip.bound_mwh <= ens["hindsight"] + 1e-9
            if mip.status == "Optimal":
                assert bound - 1e-6 <= mip.bound_mwh
                mip_solved += 1
        checked += bound > 0
    assert checked >= (4 if feeder == "ieee13" else 1)
    assert mip_solved >= (1 if feeder == "ieee13" else 0)


def test_hindsight_milp_is_never_worse_than_the_milp(monkeypatch):
    """``hindsight-milp`` plays the rolling MILP among its candidates: on every storm its ENS is the
    least of them, the MILP's candidate is what the MILP gets on its own, and where a sequence
    follower does better it keeps that one. The MILP's 1 s cap makes its schedule depend on the
    machine's load where a replan reaches it, so both MILPs here get a cap that no replan reaches
    (HiGHS is otherwise deterministic: one thread, fixed seed)."""
    import marl_restore.policies.hindsight as hs

    def uncapped(name, **kw):
        return make_policy(name, **({"time_limit_s": 60.0} if name == "milp" else {}), **kw)

    monkeypatch.setattr(hs, "make_policy", uncapped)
    K = 6
    cfg = EnvConfig(feeder="ieee13", family="mixed", split="test", sim=replace(EnvConfig().sim, n_crews=K))
    e = make_env(config=cfg)
    strictly = 0
    for seed, fam in scenario_list(EvalConfig(feeder="ieee13", n_crews=K, n_scenarios=3, seed_offset=7)):
        opts = {"scenario_seed": seed, "family": fam}
        inc = make_policy("hindsight-milp")
        got = run_episode(e, inc, options=opts, seed=seed)["ens_mwh"]
        milp = run_episode(e, make_policy("milp", time_limit_s=60.0), options=opts, seed=seed)["ens_mwh"]
        assert set(inc.candidates) == {"sequence/join_slack=3", "sequence/join_slack=10", "switch-greedy",
                                       "greedy-value", "travel-aware", "milp"}
        assert inc.candidates["milp"] == pytest.approx(milp, rel=1e-9)
        assert got == pytest.approx(min(inc.candidates.values()), abs=1e-9) and got <= milp + 1e-9
        strictly += got < milp - 1e-6
    assert strictly >= 1
