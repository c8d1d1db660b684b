"""The operations-v2 rules, each on a hand-built case with a hand-computed outcome.

``tiny`` (tests/sim/tiny.py): S -L1(breaker)- B1 -L2(fuse F2)- B2 -L3(fuse F3)- B3, loads 100/200/300 kW,
one depot at S. ``ops`` (below)::

    S -L1(breaker)- A -SW1- B -L2(fuse F2)- C
    S -L3(recloser R3)- D -TIE(open)- B

Loads: A 100, B 150, C 250, D 50 kW. Each test builds its own scenario with
:func:`marl_restore.hazards.handbuilt_scenario` and drives the simulator action by action.
"""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.sim import CrewStatus, SimConfig

from .helpers import CheckedSimulator, make_scenario
from .tiny import POLE_L1, POLE_L2, POLE_L3, XF_B1

OPS = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nC,3,0,4.16,3,false\nD,1,1,4.16,3,false\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                 "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                 "L1,S,A,3,0.075,km,,false,false,0.3,0.4\nSW1,A,B,3,0,none,,true,false,,\n"
                 "L2,B,C,3,0.075,km,,false,false,0.3,0.4\nL3,S,D,3,0.075,km,,false,false,0.3,0.4\n"
                 "TIE,D,B,3,0,none,,true,true,,\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Line.L1,line,S,A,3,false\nLine.SW1,switch,A,B,3,false\nLine.L2,line,B,C,3,false\n"
                    "Line.L3,line,S,D,3,false\nLine.TIE,switch,D,B,3,true\n",
    "loads.csv": "name,bus,kw,kvar\nLA,A,100,10\nLB,B,150,15\nLC,C,250,25\nLD,D,50,5\n",
    "protection.csv": "device,branch,kind,remote\nBRK,L1,breaker,true\nF2,L2,fuse,false\nR3,L3,recloser,true\n"
                      "TIE,TIE,switch,true\n",
    "depots.csv": "name,x_km,y_km\nD1,0,0\n",
    "settings.csv": "key,value\nname,ops5\nterritory_across_km,3\n",
}


@pytest.fixture(scope="module")
def ops(tmp_path_factory):
    d = tmp_path_factory.mktemp("ops5")
    for name, text in OPS.items():
        (d / name).write_text(text)
    return load_feeder(d)


def cfg(**kw) -> SimConfig:
    """v2 rules, every crew on shift from t=0, no breaks (so the clocks are easy to follow)."""
    base = dict(n_crews=1, fleet=(("line", kw.get("n_crews", 1)),), shift_starts_h=(), break_h=0.0)
    base.update(kw)
    return SimConfig(**base)


def c_of(feeder, name) -> int:
    return feeder.components.names.index(name)


def until_due(sim, k):
    while k not in sim.due_crews() and not sim.done:
        for j in sim.due_crews():
            sim.apply(j, sim.layout.hold)
        sim.advance()


# ------------------------------------------------------------------------------------ two crews, one job
def test_two_crews_on_one_pole_finish_at_0_6x(tiny):
    """10 h of work: both crews arrive together (same depot) at tau; done at tau + 0.6 * 10 = tau + 6 h."""
    sim = CheckedSimulator(tiny, cfg(n_crews=2))
    sim.reset(make_scenario(tiny, {POLE_L1: 10.0}, estimate_h=10.0))
    tau = sim.component_travel_h(0)[POLE_L1]
    a = sim.layout.action("repair", POLE_L1)
    sim.apply(0, a)
    assert sim.mask(1)[a] == 1  # the second crew may join
    sim.apply(1, a)
    sim.advance()
    assert sim.metrics.repairs[0][2] == pytest.approx(tau + 6.0) and sim.metrics.joins == 1
    assert sorted(sim.work.repair_claims[POLE_L1]) == []


def test_a_late_joiner_speeds_up_only_the_rest(tiny):
    """Crew 0 works alone from tau to 4 h (4 - tau done); crew 1, held until 4 h, joins: the remaining
    10 - (4 - tau) single-crew hours take 0.6 of that from its arrival 4 + tau."""
    sim = CheckedSimulator(tiny, cfg(n_crews=2, shift_offsets_h=(0.0, 4.0)))
    sim.reset(make_scenario(tiny, {POLE_L1: 10.0}, estimate_h=10.0))
    tau = sim.component_travel_h(0)[POLE_L1]
    a = sim.layout.action("repair", POLE_L1)
    sim.apply(0, a)
    sim.advance()
    assert sim.t == pytest.approx(4.0) and sim.due_crews() == [1]
    sim.apply(1, a)
    sim.advance()
    left = 10.0 - (4.0 - tau)
    assert sim.metrics.repairs[0][2] == pytest.approx(4.0 + tau + 0.6 * (left - tau))


# ------------------------------------------------------------------------------------ handover
def test_a_handed_over_job_keeps_its_remaining_time(tiny):
    """4 h shifts, 8 h rest: a 5 h repair started at tau pauses at 4 h with 5 - (4 - tau) = 1 + tau left;
    the next shift (from 12 h) drives back to it and finishes at 12 + back + 1 + tau."""
    sim = CheckedSimulator(tiny, cfg(shift_h=4.0, rest_h=8.0))
    sim.reset(make_scenario(tiny, {POLE_L1: 5.0}, estimate_h=5.0))
    tau = sim.component_travel_h(0)[POLE_L1]
    a = sim.layout.action("repair", POLE_L1)
    sim.apply(0, a)
    sim.advance()
    assert sim.t == pytest.approx(12.0) and sim.due_crews() == [0]  # the next shift
    assert sim.work.repair_left_h[POLE_L1] == pytest.approx(1.0 + tau)
    assert sim.work.repair_claims[POLE_L1] == [] and sim.status[0] == CrewStatus.IDLE
    assert any(e["event"] == "job_paused" for e in sim.log)
    back = sim.component_travel_h(0)[POLE_L1]
    sim.apply(0, a)
    sim.advance()
    assert sim.metrics.repairs[0][2] == pytest.approx(12.0 + back + 1.0 + tau)


def test_handover_rule_needs_one_hour_of_work_not_the_whole_estimate(tiny):
    """With 1.5 h of shift left a 10 h repair may start (travel + 1 h fits); the 0.2 rule refuses it."""
    for rule, allowed in (("handover", 1), ("fit", 0)):
        sim = CheckedSimulator(tiny, cfg(shift_h=1.5, job_rule=rule))
        sim.reset(make_scenario(tiny, {POLE_L1: 10.0}, estimate_h=10.0))
        assert sim.mask(0)[sim.layout.action("repair", POLE_L1)] == allowed, rule


# ------------------------------------------------------------------------------------ fuses
def test_a_blown_fuse_stays_open_until_re_fused(tiny):
    """Faults on L1 (breaker zone) and L3 (behind F3): the storm trips the breaker and blows F3. Repairing L1
    serves exactly the 300 kW upstream of the blown fuse; repairing L3 restores nothing until a re-fuse
    (0.5 h on site) brings back B3's 300 kW."""
    sim = CheckedSimulator(tiny, cfg())
    sim.reset(make_scenario(tiny, {POLE_L1: 1.0, POLE_L3: 1.0}))
    f3 = tiny.topology.fuse_names.index("F3")
    assert sim.net.blown.tolist() == [False, True] and sim.net.served_kw == 0.0
    for c in (POLE_L1, POLE_L3):
        sim.apply(0, sim.layout.action("repair", c))
        sim.advance()
        until_due(sim, 0)
    assert sim.net.served_kw == pytest.approx(300.0) and not sim.done
    refuse = sim.layout.action("refuse", f3)
    assert sim.mask(0)[refuse] == 1
    t0 = sim.t
    tau = sim.fuse_travel_h(0)[f3]
    sim.apply(0, refuse)
    sim.advance()
    assert sim.net.served_kw == pytest.approx(600.0) and sim.done and sim.terminated
    assert sim.metrics.refuses == 1 and sim.t == pytest.approx(t0 + tau + 0.5)


def test_re_fusing_onto_an_unknown_fault_blows_again_and_reveals_it(tiny):
    """F3 blew on a fault nobody reported (L3, ticket due at 100 h): re-fusing it trips on the fault, F3
    blows again, and the fault is reported at once."""
    sim = CheckedSimulator(tiny, cfg())
    sim.reset(make_scenario(tiny, {POLE_L3: 1.0}, confirm={POLE_L3: 100.0}))
    f3 = tiny.topology.fuse_names.index("F3")
    assert sim.net.blown[f3] and not sim.net.known[POLE_L3]
    assert sim.mask(0)[sim.layout.action("refuse", f3)] == 1  # nothing known below it
    sim.apply(0, sim.layout.action("refuse", f3))
    sim.advance()
    assert sim.net.blown[f3] and sim.net.known[POLE_L3] and sim.t < 100.0
    assert sim.metrics.found == {"trip": 1}
    assert any(e["event"] == "ticket" and e.get("found_by") == "trip" for e in sim.log)
    assert sim.mask(0)[sim.layout.action("refuse", f3)] == 0  # a known fault below: no re-fuse now


def test_energizing_up_to_a_blown_fuse_is_allowed(ops):
    """Faults on L1 (breaker zone) and L2 (behind F2, which blew). Open SW1 (drops nothing: all is dark),
    then close the SCADA tie: it lights B from D, up to the blown fuse: exactly 50 + 150 kW. The 0.2 rule
    refused that close (a known fault is reached behind the fuse)."""
    p1, p2 = c_of(ops, "pole:L1:1"), c_of(ops, "pole:L2:1")
    t = ops.topology
    sw1, tie = t.switch_names.index("SW1"), t.switch_names.index("TIE")
    sim = CheckedSimulator(ops, cfg())
    sim.reset(make_scenario(ops, {p1: 5.0, p2: 5.0}))
    assert sim.net.served_kw == pytest.approx(50.0)  # D, behind its own recloser
    assert sim.net.switch_toggle_feasible()[tie] == 0  # SW1 closed: the tie would close a loop... into the fault
    sim.apply(0, sim.layout.switch_action(sw1))
    sim.advance()
    assert not sim.net.switch_closed[sw1]
    until_due(sim, 0)
    m = sim.mask(0)
    assert m[sim.layout.switch_action(tie)] == 1
    t0 = sim.t
    sim.apply(0, sim.layout.switch_action(tie))  # SCADA: no travel, 5 minutes
    sim.advance()
    assert sim.net.served_kw == pytest.approx(200.0)
    assert sim.metrics.switch_ops == 2 and sim.t == pytest.approx(t0 + 5 / 60)


def test_opening_a_switch_that_drops_load_is_masked(ops):
    """Intact: opening SW1 would drop B and C (400 kW): refused under v2, allowed under the 0.2 rules."""
    sw1 = ops.topology.switch_names.index("SW1")
    v2 = CheckedSimulator(ops, cfg())
    v2.reset(make_scenario(ops, {c_of(ops, "xfmr:A"): 2.0}))
    assert v2.mask(0)[v2.layout.switch_action(sw1)] == 0
    paper = CheckedSimulator(load_feeder(ops.folder, protection="published"),
                             SimConfig.preset("paper", n_crews=1, break_h=0.0))
    paper.reset(make_scenario(paper.feeder, {c_of(ops, "xfmr:A"): 2.0}))
    assert paper.mask(0)[paper.layout.switch_action(sw1)] == 1


# ------------------------------------------------------------------------------------ discovery
def test_a_patrol_confirms_exactly_its_sections_damage(tiny):
    """Unknown faults on L2 (section B2) and L3 (section B3): patrolling B2 drives there and along L2's
    75 m at 12 km/h, then only L2's pole is known."""
    sim = CheckedSimulator(tiny, cfg())
    sim.reset(make_scenario(tiny, {POLE_L2: 1.0, POLE_L3: 1.0}, confirm={POLE_L2: 50.0, POLE_L3: 50.0}))
    sec = int(tiny.topology.comp_section[POLE_L2])
    assert tiny.topology.section_length_km[sec] == pytest.approx(0.075)
    tau = sim.section_travel_h(0)[sec]
    a = sim.layout.action("patrol", sec)
    assert sim.mask(0)[a] == 1
    sim.apply(0, a)
    sim.advance()
    assert sim.t == pytest.approx(tau + 0.075 / 12.0)
    assert sim.net.known.tolist() == [False, True, False, False, False, False]
    assert sim.metrics.patrols == 1 and sim.metrics.found == {"patrol": 1} and sim.patrolled[sec]
    assert sim.mask(0)[a] == 0  # patrolled once


def test_the_true_duration_is_revealed_on_site(tiny):
    """The estimate (4 h) is what the crew sees until it is on site; then the true 7 h."""
    from marl_restore.envs.observation import COLUMNS, ObservationBuilder

    sim = CheckedSimulator(tiny, cfg())
    sim.reset(make_scenario(tiny, {POLE_L1: 7.0}, estimate_h=4.0))
    ob = ObservationBuilder(sim)
    C = COLUMNS["component"]
    o = ob.observe(0)["observation"]["component"]
    assert o[POLE_L1, C.work_known] == 0 and o[POLE_L1, C.work_left_12h] * 12 == pytest.approx(4.0)
    sim.apply(0, sim.layout.action("repair", POLE_L1))
    sim.advance()
    assert sim.work.started(POLE_L1) and sim.work.repair_left_h[POLE_L1] == pytest.approx(0.0)


# ------------------------------------------------------------------------------------ crews
def test_a_mutual_aid_crew_is_not_due_before_it_arrives(tiny):
    sim = CheckedSimulator(tiny, SimConfig(n_crews=2, fleet=(("line", 1),), mutual_aid=((10.0, "line", 1),),
                                           shift_starts_h=(), break_h=0.0))
    sim.reset(make_scenario(tiny, {POLE_L1: 30.0, POLE_L2: 30.0}, estimate_h=30.0))
    assert sim.due_crews() == [0] and sim.mask(1).sum() == 1
    sim.apply(0, sim.layout.action("repair", POLE_L1))
    sim.advance()
    assert sim.t == pytest.approx(10.0) and sim.due_crews() == [1]
    assert sim.fleet.arrival_h.tolist() == [0.0, 10.0]


def test_staggered_rotations_and_type_speeds(tiny):
    cfg_ = SimConfig(n_crews=6)
    assert cfg_.crew_types() == ("line",) * 4 + ("tree", "assess")
    assert cfg_.first_shift_h() == (0.0, 8.0, 16.0, 0.0, 8.0, 16.0)
    sim = CheckedSimulator(tiny, cfg_)
    sim.reset(make_scenario(tiny, {POLE_L1: 1.0}))
    assert sim.due_crews() == [0, 3]
    assert sim.fleet.speed_kmph.tolist() == [40.0] * 4 + [36.0, 50.0]


def test_a_tree_comes_off_before_the_rebuild(tiny):
    """A span with a tree (2 h to clear): the line crew may not rebuild it until the tree crew is done."""
    sim = CheckedSimulator(tiny, SimConfig(n_crews=2, fleet=(("line", 1), ("tree", 1)), shift_starts_h=(),
                                           break_h=0.0))
    sim.reset(make_scenario(tiny, {POLE_L1: 3.0}, clearing={POLE_L1: 2.0}))
    a = sim.layout.action("repair", POLE_L1)
    assert sim.mask(0)[a] == 0 and sim.mask(1)[a] == 1  # the line crew waits; the tree crew may clear
    tau = sim.component_travel_h(1)[POLE_L1]
    sim.apply(1, a)
    sim.apply(0, sim.layout.hold)
    sim.advance()
    assert sim.t == pytest.approx(tau + 2.0) and sim.work.clear_left_h[POLE_L1] == 0.0
    assert sim.mask(0)[a] == 1 and sim.metrics.clearings == 1


def test_line_crews_clear_their_own_trees_without_a_tree_crew(tiny):
    sim = CheckedSimulator(tiny, cfg())
    sim.reset(make_scenario(tiny, {POLE_L1: 3.0}, clearing={POLE_L1: 2.0}))
    a = sim.layout.action("repair", POLE_L1)
    tau = sim.component_travel_h(0)[POLE_L1]
    sim.apply(0, a)
    sim.advance()  # clearing done, the crew is due again at the span
    assert sim.t == pytest.approx(tau + 2.0) and sim.status[0] == CrewStatus.IDLE
    sim.apply(0, a)
    sim.advance()
    assert sim.metrics.repairs and sim.metrics.repairs[0][2] == pytest.approx(sim.t)


def test_a_tree_crew_reopens_a_blocked_road(tiny):
    e = 0
    sim = CheckedSimulator(tiny, SimConfig(n_crews=2, fleet=(("line", 1), ("tree", 1)), shift_starts_h=(),
                                           break_h=0.0))
    sim.reset(make_scenario(tiny, {XF_B1: 1.0}, closures={e: (0.0, 100.0)}, road_clearing={e: 1.5}))
    a = sim.layout.action("clear_road", e)
    assert sim.mask(0)[a] == 0 and sim.mask(1)[a] == 1 and not sim.router.open[e]
    tau = sim.road_travel_h(1)[e]
    sim.apply(1, a)
    sim.apply(0, sim.layout.hold)
    sim.advance()
    while sim.router.open[e] is np.False_ or not sim.router.open[e]:
        for j in sim.due_crews():
            sim.apply(j, sim.layout.hold)
        sim.advance()
    assert sim.t == pytest.approx(tau + 1.5)


def test_the_paper_preset_is_the_0_2_rule_set():
    p = SimConfig.preset("paper", n_crews=4)
    assert (p.shift_h, p.rest_h, p.shift_starts_h, p.job_rule, p.switch_rules) == (12.0, 12.0, (), "fit", "paper")
    assert p.crew_types() == ("line",) * 4 and not (p.fuse_latch or p.patrols or p.tree_work or p.reveal_on_energize)
    assert p.max_crews_per_job == 1


#: S -L1- A -L2- B (fuse F2 on L2), S -L3- D, and a SCADA tie D-B: the tie back-feeds F2's lateral
LOOP = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nD,1,1,4.16,3,false\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                 "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                 "L1,S,A,3,0.075,km,,false,false,0.3,0.4\nL2,A,B,3,0.075,km,,false,false,0.3,0.4\n"
                 "L3,S,D,3,0.075,km,,false,false,0.3,0.4\nTIE,D,B,3,0,none,,true,true,,\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Line.L1,line,S,A,3,false\nLine.L2,line,A,B,3,false\nLine.L3,line,S,D,3,false\n"
                    "Line.TIE,switch,D,B,3,true\n",
    "loads.csv": "name,bus,kw,kvar\nLA,A,100,10\nLB,B,150,15\nLD,D,50,5\n",
    "protection.csv": "device,branch,kind,remote\nBRK,L1,breaker,true\nF2,L2,fuse,false\nR3,L3,recloser,true\n"
                      "TIE,TIE,switch,true\n",
    "depots.csv": "name,x_km,y_km\nD1,0,0\n",
    "settings.csv": "key,value\nname,loop4\nterritory_across_km,3\n",
}


def test_a_re_fuse_is_checked_again_when_its_work_ends(tmp_path):
    """F2 blew on a fault on L2. Once L2 is repaired, crew 0 re-fuses F2 (0.5 h on site) while crew 1
    closes the SCADA tie into B, which back-feeds the lateral. When crew 0's work ends, putting F2
    back would close the loop S-A-B-D-S: the re-fuse is not done, the network stays radial, and B
    stays served through the tie."""
    for name, text in LOOP.items():
        (tmp_path / name).write_text(text)
    f = load_feeder(tmp_path)
    sim = CheckedSimulator(f, cfg(n_crews=2, fleet=(("line", 2),)))
    pole = c_of(f, "pole:L2:1")
    xf_a = c_of(f, "xfmr:A")  # an unreported damaged transformer keeps the episode going
    sim.reset(make_scenario(f, {pole: 1.0, xf_a: 1.0}, confirm={xf_a: 100.0}))
    f2 = f.topology.fuse_names.index("F2")
    tie = f.topology.switch_names.index("TIE")
    assert sim.net.blown[f2]
    sim.apply(0, sim.layout.action("repair", pole))
    sim.apply(1, sim.layout.hold)
    sim.advance()  # the repair ends: both crews are due
    assert not sim.net.damaged[pole] and sim.due_crews() == [0, 1]
    refuse, close = sim.layout.action("refuse", f2), sim.layout.action("switch", tie)
    assert sim.mask(0)[refuse] == 1 and sim.mask(1)[close] == 1  # F2 still open: no loop yet
    sim.apply(0, refuse)
    sim.apply(1, close)
    for _ in range(20):
        if any(e["event"] == "refuse_end" for e in sim.log) or sim.done:
            break
        sim.advance()
        for k in sim.due_crews():
            sim.apply(k, sim.layout.hold)
    end = [e for e in sim.log if e["event"] == "refuse_end"]
    assert end and end[-1]["operated"] is False
    assert sim.net.blown[f2] and sim.metrics.refuses == 0
    assert f.topology.is_radial(sim.net.switch_closed, sim.net.blown)
    assert sim.net.switch_closed[tie] and sim.net.served_kw == pytest.approx(200.0)  # B and D; A's transformer is out
