"""Specific mechanics: HOLD, replanning on tickets, diversion, re-routing, switching, end of episode,
illegal actions."""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.sim import CrewStatus, SimConfig, Simulator

from .helpers import CheckedSimulator, make_scenario
from .tiny import POLE_L1, POLE_L2, POLE_L3, XF_B1, XF_B3


def _decisions(sim, k):
    return [e["t_h"] for e in sim.log if e["event"] == "decision" and e["crew"] == k]


def test_hold_while_idle_waits_for_a_material_event(tiny):
    # crew 0 repairs the L2 pole (10 h); crew 1 holds; the B3 transformer is reported at t=5
    sc = make_scenario(tiny, {POLE_L2: 10.0, XF_B3: 1.0}, confirm={XF_B3: 5.0})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=2, break_h=0.0))
    sim.reset(sc)
    hold = sim.layout.hold
    sim.apply(0, POLE_L2)
    sim.apply(1, hold)
    assert sim.status[1] == CrewStatus.IDLE and sim.held[1]
    sim.advance()  # crew 0's arrival (a non-material event) does not wake crew 1
    assert sim.t == pytest.approx(5.0) and sim.due_crews() == [1]
    assert sim.status[0] == CrewStatus.REPAIR
    assert any(e["event"] == "travel_end" and e["crew"] == 0 for e in sim.log)
    assert _decisions(sim, 1) == [0.0]
    m = sim.mask(1)
    assert m[XF_B3] and not m[POLE_L2]  # the claimed pole is masked for crew 1
    sim.apply(1, XF_B3)


@pytest.mark.parametrize("replan", [True, False])
def test_replan_on_tickets(tiny, replan):
    r = tiny.roads
    sc = make_scenario(tiny, {POLE_L3: 2.0, XF_B1: 1.0}, confirm={XF_B1: 0.01})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0, replan_on_tickets=replan))
    sim.reset(sc)
    tau = sim.component_travel_h(0)[POLE_L3]
    assert tau > 0.01
    sim.apply(0, POLE_L3)
    sim.advance()
    if replan:  # the ticket at t=0.01 makes the en-route crew due
        assert sim.t == pytest.approx(0.01) and sim.due_crews() == [0]
        assert sim.status[0] == CrewStatus.TRAVEL
        m = sim.mask(0)
        assert m[XF_B1] and not m[POLE_L3] and m[sim.layout.hold]
    else:  # it is next asked after its repair
        assert sim.t == pytest.approx(tau + 2.0) and sim.due_crews() == [0]
        assert sim.status[0] == CrewStatus.IDLE
    del r


def test_diversion_releases_claim_and_credits_km(tiny):
    sc = make_scenario(tiny, {POLE_L3: 2.0, XF_B1: 1.0}, confirm={XF_B1: 0.05})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    sim.reset(sc)
    sim.apply(0, POLE_L3)
    assert sim.comp_claim[POLE_L3] == 0
    sim.advance()
    assert sim.t == pytest.approx(0.05) and sim.due_crews() == [0]
    driven = sim.trips[0].position(sim.t)[2]
    assert 0 < driven <= 40.0 * 0.05 + 1e-9
    assert sim.metrics.travel_km == 0.0
    sim.apply(0, XF_B1)  # divert
    assert sim.comp_claim[POLE_L3] == -1 and sim.comp_claim[XF_B1] == 0
    assert sim.metrics.travel_km == pytest.approx(driven)
    assert sim.metrics.crew_travel_km[0] == pytest.approx(driven)
    new_trip = sim.trips[0]
    acc = sim.advance()
    # the accrual since the last decision point: the km driven before the diversion, then the new trip on arrival
    assert acc.travel_km == pytest.approx(driven + new_trip.total_real_km, rel=1e-12)
    assert sim.metrics.travel_km == pytest.approx(acc.travel_km, rel=1e-12)
    assert sim.metrics.repairs[0][1] == XF_B1
    # the pole can be taken again
    assert sim.mask(0)[POLE_L3]


def _path_segments(sim, a, b):
    nodes = sim.router.path(int(a), int(b))
    return sim.router.path_profile(nodes)[2]


def test_road_closure_during_travel_reroutes(tiny):
    r = tiny.roads
    probe = Simulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    probe.reset(make_scenario(tiny, {POLE_L3: 2.0}))
    segs = _path_segments(probe, r.depot_node[0], r.component_node[POLE_L3])
    assert len(segs) >= 3
    seg = segs[len(segs) // 2]
    planned = probe.component_travel_h(0)[POLE_L3]
    sc = make_scenario(tiny, {POLE_L3: 2.0}, closures={seg: (0.02, np.inf)})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    sim.reset(sc)
    sim.apply(0, POLE_L3)
    sim.advance()
    assert sim.metrics.reroutes == 1
    start = [e["t_h"] for e in sim.log if e["event"] == "repair_start"][0]
    assert start > planned + 1e-9  # the detour arrives later than planned
    assert sim.terminated and sim.t == pytest.approx(start + 2.0, abs=1e-5)
    assert seg not in sim.router.path_profile(sim.router.path(int(r.depot_node[0]), int(r.component_node[POLE_L3])))[2]


def test_detour_past_the_shift_end_starts_no_repair(tiny):
    r = tiny.roads
    probe = Simulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    probe.reset(make_scenario(tiny, {POLE_L3: 2.0}))
    segs = _path_segments(probe, r.depot_node[0], r.component_node[POLE_L3])
    seg = segs[len(segs) // 2]
    planned = probe.component_travel_h(0)[POLE_L3]
    closures = {seg: (0.02, np.inf)}
    probe.reset(make_scenario(tiny, {POLE_L3: 2.0}, closures=closures))
    probe.apply(0, POLE_L3)
    probe.advance()
    arrival = probe.t - 2.0  # the repair (2 h) ended at probe.t
    assert arrival > planned
    # a shift that ends between the planned and the detoured arrival; estimate 0.01 h makes it feasible
    shift = planned + 0.5 * (arrival - planned) + 0.005
    sc = make_scenario(tiny, {POLE_L3: 2.0}, closures=closures, estimate_h=0.001)
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0, shift_h=shift, rest_h=1.0))
    sim.reset(sc)
    assert sim.mask(0)[POLE_L3]
    sim.apply(0, POLE_L3)
    sim.advance()
    assert not sim.repair_starts and any(e["event"] == "job_dropped" for e in sim.log)
    ends = [e["t_h"] for e in sim.log if e["event"] == "shift_end"]
    assert ends == [pytest.approx(arrival, abs=1e-5)]  # goes off on arrival, claim released
    assert sim.comp_claim[POLE_L3] == -1
    assert sim.due_crews() == [0] and sim.t == pytest.approx(arrival + 1.0, abs=1e-5)  # after the rest


def test_road_closure_cutting_off_the_target_makes_the_crew_idle(tiny):
    r = tiny.roads
    target = int(r.component_node[POLE_L3])
    around = np.flatnonzero((r.edges == target).any(axis=1))
    sc = make_scenario(tiny, {POLE_L3: 2.0}, closures={int(e): (0.01, np.inf) for e in around})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    sim.reset(sc)
    sim.apply(0, POLE_L3)
    trip = sim.trips[0]
    sim.advance()
    assert sim.metrics.reroutes == 1
    assert any(e["event"] == "reroute" and not e["reachable"] for e in sim.log)
    assert sim.t == pytest.approx(0.01) and sim.due_crews() == [0]
    assert sim.status[0] == CrewStatus.IDLE and sim.comp_claim[POLE_L3] == -1
    assert not sim.mask(0)[POLE_L3]  # unreachable now
    # credited: what it drove in 0.01 h, plus at most the rest of the segment it was on (it stops at the next node)
    node, rem_km, driven_km, _ = trip.position(0.01)
    assert 0 < driven_km <= 40.0 * 0.01 + 1e-9 and int(sim.node[0]) == node
    assert driven_km - 1e-12 <= sim.metrics.travel_km <= driven_km + rem_km + 1e-12


def test_switching_isolates_fault_and_tie_rules(ieee123):
    t = ieee123.topology
    names = t.switch_names
    sc = make_scenario(ieee123, {"pole:L52:1": 5.0})  # a fault in the section below Sw2
    sim = CheckedSimulator(ieee123, SimConfig(n_crews=2, break_h=0.0))
    sim.reset(sc)
    L = sim.layout
    sw = lambda n: L.switch_action(names.index(n))  # noqa: E731
    assert sim.net.served_kw == 0.0  # the feeder breaker tripped
    m = sim.mask(0)
    assert m[sw("Sw2")] and not m[sw("Sw7")]  # closing the tie now would make a loop
    sim.apply(0, sw("Sw2"))
    assert not sim.mask(1)[sw("Sw2")]  # claimed
    sim.apply(1, sw("Sw4"))
    sim.advance()
    assert not sim.net.switch_closed[names.index("Sw2")]
    # upstream load restored: exactly the loads of the sections still reached from the source
    reached = t.reach(sim.net.switch_closed)[0]
    served = sim.net.state()[1]
    assert served.sum() > 0
    assert np.array_equal(served, reached[t.bus_section[t.load_bus]])
    # Sw7 would back-feed the faulted section through Sw5 and Sw4: still masked
    due = sim.due_crews()
    assert not sim.mask(due[0])[sw("Sw7")]
    while not (~sim.net.switch_closed[names.index("Sw4")]):
        for k in sim.due_crews():
            sim.apply(k, L.hold)
        sim.advance()
    k = sim.due_crews()[0]
    assert sim.mask(k)[sw("Sw7")]  # Sw2 and Sw4 open: the tie back-feeds healthy sections only
    before = sim.net.served_kw
    sim.apply(k, sw("Sw7"))
    for j in sim.due_crews():
        sim.apply(j, L.hold)
    while sim.net.switch_closed[names.index("Sw7")] == 0:
        sim.advance()
        for j in sim.due_crews():
            sim.apply(j, L.hold)
    assert sim.net.served_kw > before
    assert t.is_radial(sim.net.switch_closed)
    assert sim.metrics.switch_ops == 3


def test_truncation_at_the_horizon(tiny):
    sc = make_scenario(tiny, {POLE_L2: 10.0}, horizon_h=48.0)
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0, horizon_h=5.0))
    sim.reset(sc)
    sim.apply(0, POLE_L2)
    sim.advance()
    assert sim.done and sim.truncated and not sim.terminated
    assert sim.t == 5.0 and sim.metrics.t_end_h == 5.0
    assert sim.metrics.ens_mwh == pytest.approx(500.0 * 5.0 / 1000.0)
    assert sim.metrics.crit_t95_min == pytest.approx(5.0 * 60.0)


def test_no_damage_terminates_at_reset(tiny):
    sim = Simulator(tiny, SimConfig(n_crews=2))
    sim.reset(make_scenario(tiny, {}))
    assert sim.done and sim.terminated and sim.t == 0.0 and sim.metrics.ens_mwh == 0.0


def test_longer_sim_horizon_than_scenario_profile_keeps_accruing(tiny):
    # the scenario's load profile covers 10 h; the simulator runs to 20 h: the last value holds
    sc = make_scenario(tiny, {POLE_L2: 11.9}, horizon_h=10.0)
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0, horizon_h=20.0, shift_h=12.0))
    sim.reset(sc)
    sim.apply(0, POLE_L2)
    sim.advance()
    assert sim.metrics.ens_mwh == pytest.approx(sim.ens_independent())
    assert sim.metrics.ens_mwh > 500.0 * 10.0 / 1000.0


def test_first_advance_accrual_is_not_lost(tiny):
    # the only crew starts its shift at t=3: ENS of [0, 3] belongs to the first accrual
    sc = make_scenario(tiny, {POLE_L2: 1.0})
    sim = Simulator(tiny, SimConfig(n_crews=1, break_h=0.0, shift_offsets_h=(3.0,)))
    sim.reset(sc)
    assert sim.t == 3.0 and sim.due_crews() == [0]
    total = 0.0
    while not sim.done:
        for k in sim.due_crews():
            sim.apply(k, POLE_L2 if sim.mask(k)[POLE_L2] else sim.layout.hold)
        total += sim.advance().ens_mwh
    assert total == pytest.approx(sim.metrics.ens_mwh)


# ----------------------------------------------------------------------------- illegal actions
def test_masked_action_raises_by_default(tiny):
    sc = make_scenario(tiny, {POLE_L2: 1.0})
    sim = Simulator(tiny, SimConfig(n_crews=2))
    sim.reset(sc)
    sim.apply(0, POLE_L2)
    with pytest.raises(ValueError, match=r"crew_1.*repair pole:L2:1.*masked"):
        sim.apply(1, POLE_L2)
    # the decision was not consumed: crew 1 is still due and nothing was counted
    assert sim.due_crews() == [1] and sim.metrics.violations == 0 and sim.metrics.decisions == 1
    with pytest.raises(ValueError, match="outside the action space"):
        sim.apply(1, sim.layout.n_actions)
    with pytest.raises(ValueError, match="crew_0 is not due"):
        sim.apply(0, sim.layout.hold)


def test_masked_action_counts_violation_and_holds(tiny):
    sc = make_scenario(tiny, {POLE_L2: 1.0})
    sim = CheckedSimulator(tiny, SimConfig(n_crews=2, illegal_action="hold"))
    sim.reset(sc)
    sim.apply(0, POLE_L2)
    sim.apply(1, POLE_L1)  # intact component: masked
    assert sim.metrics.violations == 1 and sim.held[1] and sim.comp_claim[POLE_L1] == -1
    assert sim.status[1] == CrewStatus.IDLE
    acc = sim.advance()
    assert acc.violations == 1
    assert any(e["event"] == "violation" and e["crew"] == 1 and e["meaning"] == "repair pole:L1:1" for e in sim.log)


def test_switch_gain_by_hand(ieee123):
    """``switch_gain_kw`` against energization computed independently for the same switch states."""
    from marl_restore.grid import energized

    t = ieee123.topology
    names = t.switch_names
    pole = "pole:L52:1"  # a fault in the section below Sw2: the breaker trips, nothing is served
    sc = make_scenario(ieee123, {pole: 5.0})
    sim = CheckedSimulator(ieee123, SimConfig(n_crews=2, break_h=0.0))
    sim.reset(sc)
    g = sim.net.switch_gain_kw()
    s2, s4, s7 = (names.index(n) for n in ("Sw2", "Sw4", "Sw7"))
    e = energized(ieee123, [pole], {"Sw2": False})
    crit_kw = float(t.load_kw[e.served_mask & t.load_critical].sum())
    assert g[s2, 0] == pytest.approx(e.served_kw) and g[s2, 0] > 0
    assert g[s2, 1] == pytest.approx(crit_kw)
    assert g[s2, 2] == pytest.approx(g[s2, 0])  # no tie can back-feed past the fault yet
    assert g[s4, 0] == 0.0  # Sw4 sits in the dark part: opening it alone restores nothing
    assert g[s7].tolist() == [0.0, 0.0, 0.0]  # closing the tie is infeasible (a loop)
    # after opening Sw2, opening Sw4 pays off only with the tie Sw7 closed behind it
    sim.net.set_switch(s2, False)
    g = sim.net.switch_gain_kw()
    base = energized(ieee123, [pole], {"Sw2": False}).served_kw
    two = energized(ieee123, [pole], {"Sw2": False, "Sw4": False, "Sw7": True}).served_kw
    assert g[s4, 0] == pytest.approx(0.0)
    assert g[s4, 2] == pytest.approx(two - base) and two > base
    assert g[s2].tolist() == [0.0, 0.0, 0.0]  # closing Sw2 back into the known fault is infeasible
    # the observation carries the same numbers in MW
    from marl_restore.envs.observation import FEATURES, ObservationBuilder

    sw = ObservationBuilder(sim).observe(0)["observation"]["switch"]
    col = FEATURES["switch"].index("gain_two_step_mw")
    assert sw[s4, col] == pytest.approx((two - base) / 1000.0, rel=1e-5)


def test_switch_greedy_isolates_then_backfeeds(ieee123):
    """With an 8 h repair ahead, switch-greedy opens Sw2 first (1.5 MW back within minutes) where
    greedy-value sends the crew to the repair."""
    from marl_restore.envs.observation import ObservationBuilder
    from marl_restore.policies import make_policy

    names = ieee123.topology.switch_names
    sc = make_scenario(ieee123, {"pole:L52:1": 8.0}, estimate_h=8.0)
    sim = CheckedSimulator(ieee123, SimConfig(n_crews=2, break_h=0.0))
    sim.reset(sc)
    ob = ObservationBuilder(sim)
    info = {"n_components": sim.layout.n_components, "n_switches": sim.layout.n_switches,
            "hold": sim.layout.hold, "ret": sim.layout.ret, "switch_op_h": sim.config.switch_op_h}
    sg, gv = make_policy("switch-greedy"), make_policy("greedy-value")
    sg.reset(info)
    gv.reset(info)
    k = sim.due_crews()[0]
    obs = ob.observe(k)
    assert sg.act(obs, f"crew_{k}") == sim.layout.switch_action(names.index("Sw2"))
    assert gv.act(obs, f"crew_{k}") == ieee123.components.names.index("pole:L52:1")
    # with Sw2 open, opening Sw4 lets the tie Sw7 back-feed the healthy sections below the fault
    sim.net.set_switch(names.index("Sw2"), False)
    obs = ob.observe(k)
    assert sg.act(obs, f"crew_{k}") == sim.layout.switch_action(names.index("Sw4"))
    sim.net.set_switch(names.index("Sw4"), False)
    obs = ob.observe(k)
    assert sg.act(obs, f"crew_{k}") == sim.layout.switch_action(names.index("Sw7"))
