"""sim.network: NetworkState on hand-built feeders (true vs known damage, values, switching rules).

``tiny`` (tests/sim/tiny.py): S -L1(breaker)- B1 -L2(fuse)- B2 -L3(fuse)- B3, loads 100/200/300 kW.

``loop5`` (below)::

    S -L1(breaker)- A -SW1- B -L2 (2 poles)- C
    S -L3(recloser)- D -TIE(open)- C

Sections: {S}, {A}, {B, C}, {D}. Loads: A 100, B 150 (critical), C 250, D 50 kW.
"""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.powerflow import PowerFlowLimits
from marl_restore.sim.network import NetworkState, limits_ok

from .tiny import POLE_L1, POLE_L2, POLE_L3, XF_B1, XF_B2, XF_B3

LOOP5 = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nC,2,1,4.16,3,false\nD,0,1,4.16,3,false\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                 "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                 "L1,S,A,3,0.075,km,,false,false,0.3,0.4\nSW1,A,B,3,0,none,,true,false,,\n"
                 "L2,B,C,3,0.15,km,,false,false,0.3,0.4\nL3,S,D,3,0.075,km,,false,false,0.3,0.4\n"
                 "TIE,D,C,3,0,none,,true,true,,\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Line.L1,line,S,A,3,false\nLine.SW1,switch,A,B,3,false\nLine.L2,line,B,C,3,false\n"
                    "Line.L3,line,S,D,3,false\nLine.TIE,switch,D,C,3,true\n",
    "loads.csv": "name,bus,kw,kvar\nLA,A,100,10\nLB,B,150,15\nLC,C,250,25\nLD,D,50,5\n",
    "critical_loads.csv": "load,facility\nLB,clinic\n",
    "protection.csv": "device,branch,kind\nBRK,L1,breaker\nR3,L3,recloser\n",
    "depots.csv": "name,x_km,y_km\nD1,0,0\n",
}
SW1, TIE = 0, 1
LOOSE = PowerFlowLimits()

# loop5 with a second, independent feeder S -L5(recloser)- E -SW2- F (LE 70, LF 30 kW): sections
# {S}, {A}, {B, C}, {D}, {E}, {F}; SW2 has no tie behind it
LOOP7 = dict(
    LOOP5,
    **{"buses.csv": LOOP5["buses.csv"] + "E,-1,0,4.16,3,false\nF,-2,0,4.16,3,false\n",
       "lines.csv": LOOP5["lines.csv"] + "L5,S,E,3,0.075,km,,false,false,0.3,0.4\nSW2,E,F,3,0,none,,true,false,,\n",
       "branches.csv": LOOP5["branches.csv"] + "Line.L5,line,S,E,3,false\nLine.SW2,switch,E,F,3,false\n",
       "loads.csv": LOOP5["loads.csv"] + "LE,E,70,7\nLF,F,30,3\n",
       "protection.csv": LOOP5["protection.csv"] + "R5,L5,recloser\n"})

# loop5 with the D side behind a fixed-tap regulator 1 km down a line (S -L0- M -REG(1.09)- R -L3-
# D -TIE- C): lightly loaded, R and D sit above v_max_pu 1.07, and loading the L0 line lowers them
REG5 = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nC,2,1,4.16,3,false\nM,0,1,4.16,3,false\nR,0,1,4.16,3,false\n"
                 "D,1,1,4.16,3,false\n",
    "lines.csv": LOOP5["lines.csv"].replace("L3,S,D,3,0.075", "L0,S,M,3,1.0,km,,false,false,0.3,0.4\nL3,R,D,3,0.075"),
    "branches.csv": LOOP5["branches.csv"].replace(
        "Line.L3,line,S,D,3,false", "Line.L0,line,S,M,3,false\nTransformer.REG,regulator,M,R,3,false\n"
                                    "Line.L3,line,R,D,3,false"),
    "transformers.csv": "name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n"
                        "REG,true,M,R,4.16,4.16,10000,0.0005,0.0005,0.01\n",
    "regulators.csv": "name,transformer,published_tap_pu\ncREG,REG,1.09\n",
    "loads.csv": LOOP5["loads.csv"],
    "critical_loads.csv": LOOP5["critical_loads.csv"],
    "protection.csv": "device,branch,kind\nBRK,L1,breaker\nR0,L0,recloser\n",
    "depots.csv": LOOP5["depots.csv"],
}


def _folder(tmp_path_factory, name, files):
    d = tmp_path_factory.mktemp(name)
    for file, text in files.items():
        (d / file).write_text(text)
    return d


@pytest.fixture(scope="module")
def loop5(tmp_path_factory):
    return load_feeder(_folder(tmp_path_factory, "loop5", LOOP5))


@pytest.fixture(scope="module")
def loop7(tmp_path_factory):
    return load_feeder(_folder(tmp_path_factory, "loop7", LOOP7))


@pytest.fixture(scope="module")
def reg5(tmp_path_factory):
    d = _folder(tmp_path_factory, "reg5", REG5)
    with pytest.warns(UserWarning, match="violates the default power-flow limits"):
        return load_feeder(d)


def _c(feeder, name):
    return feeder.components.names.index(name)


def _net(feeder, damaged=(), known=None, limits=LOOSE, **kw):
    n = feeder.components.n
    dmg = np.zeros(n, bool)
    dmg[[_c(feeder, c) if isinstance(c, str) else c for c in damaged]] = True
    kn = dmg.copy() if known is None else np.zeros(n, bool)
    if known is not None:
        kn[[_c(feeder, c) if isinstance(c, str) else c for c in known]] = True
    net = NetworkState(feeder, limits, **kw)
    net.reset(dmg, kn)
    return net


def _served(feeder, net):
    return {ld.name for ld, s in zip(feeder.loads, net.state()[1]) if s}


def test_loop5_layout(loop5):
    assert loop5.components.names == ("pole:L1:1", "pole:L2:1", "pole:L2:2", "pole:L3:1", "xfmr:A", "xfmr:B",
                                      "xfmr:C", "xfmr:D", "switch:SW1", "switch:TIE")
    t = loop5.topology
    assert t.switch_names == ("SW1", "TIE") and t.n_sections == 4
    assert t.bus_section[loop5.bus_index["B"]] == t.bus_section[loop5.bus_index["C"]]


# ------------------------------------------------------------------------------------ true vs known damage
def test_physics_uses_the_true_damage(tiny):
    net = _net(tiny, damaged=[POLE_L2], known=[])  # an unreported fault still trips fuse F2
    bus_on, served = net.state()
    assert bus_on.tolist() == [True, True, False, False] and served.tolist() == [True, False, False]
    assert net.served_kw == 100.0 and net.total_kw == 600.0
    assert not net.known.any()
    assert net.marginal_value_kw().tolist() == [0.0] * 6  # nobody knows of anything to repair
    iso = net.component_isolated()
    assert iso.tolist() == [False, True, True, True, True, True]  # L2's pole sits in the zone its fuse cut
    assert net.section_energized(tiny.topology.bus_section).tolist() == [True, True, False, False]


def test_known_is_a_subset_of_the_damage(tiny):
    net = _net(tiny, damaged=[POLE_L3], known=[POLE_L3, XF_B1])
    assert net.known.tolist() == [False, False, True, False, False, False]
    v0 = net.version
    net.confirm(XF_B2)          # not damaged: nothing to confirm
    assert net.version == v0 and not net.known[XF_B2]
    net.confirm(POLE_L3)        # already known
    assert net.version == v0
    net.repair(POLE_L3)
    assert not net.damaged.any() and not net.known.any() and net.version == v0 + 1
    assert net.served_kw == 600.0


# ------------------------------------------------------------------------------------ marginal value, blocked kW
def test_marginal_value_by_hand_on_tiny(tiny):
    # pole L2 and the B3 transformer: fixing the pole brings back B2 (LD2, 200 kW) but not LD3
    # (its transformer); the transformer alone restores nothing while B3 is dark
    net = _net(tiny, damaged=[POLE_L2, XF_B3])
    assert net.marginal_value_kw().tolist() == [0.0, 200.0, 0.0, 0.0, 0.0, 0.0]
    # poles L2 and L3 (different fuse zones): only the upstream one restores load alone
    net = _net(tiny, damaged=[POLE_L2, POLE_L3])
    assert net.marginal_value_kw().tolist() == [0.0, 200.0, 0.0, 0.0, 0.0, 0.0]
    # the L1 pole trips the breaker: its repair alone restores everything downstream
    net = _net(tiny, damaged=[POLE_L1])
    assert net.marginal_value_kw().tolist() == [600.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    # a service transformer on a live bus is worth its bus's load
    net = _net(tiny, damaged=[XF_B1, XF_B3])
    assert net.marginal_value_kw().tolist() == [0.0, 0.0, 0.0, 100.0, 0.0, 300.0]


def test_marginal_value_uses_only_known_damage(tiny):
    # truly B3 is dark (pole L2 down, unreported), but as far as anyone knows B3 is live: the
    # transformer looks worth its 300 kW
    net = _net(tiny, damaged=[POLE_L2, XF_B3], known=[XF_B3])
    assert net.marginal_value_kw()[XF_B3] == 300.0
    assert net.served_kw == 100.0
    net.confirm(POLE_L2)
    assert net.marginal_value_kw()[XF_B3] == 0.0 and net.marginal_value_kw()[POLE_L2] == 200.0


def test_two_known_faults_in_one_section_are_worth_nothing_alone(loop5):
    net = _net(loop5, damaged=["pole:L2:1", "pole:L2:2"])
    v = net.marginal_value_kw()
    assert v[_c(loop5, "pole:L2:1")] == 0.0 and v[_c(loop5, "pole:L2:2")] == 0.0
    net.repair(_c(loop5, "pole:L2:1"))
    # now the other is the sole fault of {B, C}: its repair re-closes the breaker zone (A, B, C)
    assert net.marginal_value_kw()[_c(loop5, "pole:L2:2")] == 500.0


def test_blocked_kw_is_the_dark_load_a_section_feeds(tiny, loop5):
    """In-line components: the unserved load of their section and every section below it; service
    transformers: their bus's load. Intact: nothing is dark."""
    assert _net(tiny).blocked_kw().tolist() == [0.0, 0.0, 0.0, 100.0, 200.0, 300.0]
    # a fault on L2 blows its fuse: B2 and B3 (200 + 300 kW) are dark; L1's section (B1) feeds them too
    assert _net(tiny, damaged=[POLE_L2]).blocked_kw().tolist() == [500.0, 500.0, 300.0, 100.0, 200.0, 300.0]
    b = dict(zip(loop5.components.names, _net(loop5).blocked_kw()))
    assert all(v == 0.0 for n, v in b.items() if not n.startswith("xfmr:"))


def test_values_are_cached_per_version(tiny):
    net = _net(tiny, damaged=[POLE_L2, XF_B3])
    a = net.marginal_value_kw()
    assert net.marginal_value_kw() is a
    net.repair(POLE_L2)
    b = net.marginal_value_kw()
    assert b is not a and b[XF_B3] == 300.0
    net.start_work(XF_B3)  # a service transformer has no section: nothing changes
    assert net.working.sum() == 0


# ------------------------------------------------------------------------------------ switching rules
def test_intact_switching(loop5):
    net = _net(loop5)
    assert _served(loop5, net) == {"LA", "LB", "LC", "LD"}
    assert net.switch_toggle_feasible().tolist() == [True, False]   # opening SW1: yes; the tie: a loop
    g = net.switch_gain_kw()
    # opening SW1 drops B and C (400 kW, 150 critical); opening it then closing the tie gets them back: 0
    assert g.tolist() == [[-400.0, -150.0, 0.0], [0.0, 0.0, 0.0]]


def test_isolating_a_known_fault(loop5):
    net = _net(loop5, damaged=["pole:L2:1"])
    assert _served(loop5, net) == {"LD"}  # the fault below SW1 trips the breaker
    assert net.switch_toggle_feasible().tolist() == [True, False]
    g = net.switch_gain_kw()
    # opening SW1 isolates {B, C}: A is back (100 kW); the tie may not close into the known fault
    assert g[SW1].tolist() == [100.0, 0.0, 100.0] and g[TIE].tolist() == [0.0, 0.0, 0.0]
    assert net.marginal_value_kw()[_c(loop5, "pole:L2:1")] == 500.0
    net.set_switch(SW1, False)
    assert _served(loop5, net) == {"LA", "LD"}
    assert net.switch_toggle_feasible().tolist() == [False, False]  # SW1 back into the fault; the tie into it


def test_back_feed_around_a_fault_upstream(loop5):
    net = _net(loop5, damaged=["pole:L1:1"])
    assert _served(loop5, net) == {"LD"}
    g = net.switch_gain_kw()
    # opening SW1 alone restores nothing; with the tie closed behind it B and C come back (400, 150 critical)
    assert g[SW1].tolist() == [0.0, 0.0, 400.0]
    net.set_switch(SW1, False)
    # closing SW1 again reaches only the healthy {B, C} (the faulted {A} stays behind its tripped breaker):
    # allowed, and worth nothing; closing the tie back-feeds B and C
    assert net.switch_toggle_feasible().tolist() == [True, True]
    assert net.switch_gain_kw().tolist() == [[0.0, 0.0, 0.0], [400.0, 150.0, 0.0]]  # no lookahead for a closing
    net.set_switch(TIE, True)
    assert _served(loop5, net) == {"LB", "LC", "LD"}
    assert limits_ok(loop5, net.switch_closed, net.state()[1], net.state()[0], LOOSE)


def test_two_step_lookahead_credits_only_what_the_opening_makes_possible(loop7):
    """Faults at A (L1) and E (L5): A, B, C, E and F are dark, D (50 kW) is lit. SW1 is opened, so
    closing the tie back-feeds B and C (+400 kW) on its own. Opening SW2 (dark on both sides)
    gains nothing now, and closing the tie after it gains no more than closing it without it: its
    lookahead is 0, not the tie's 400 (the 0.7 lookahead credited every such opening with it)."""
    t = loop7.topology
    sw1, tie, sw2 = (t.switch_names.index(n) for n in ("SW1", "TIE", "SW2"))
    net = _net(loop7, damaged=["pole:L1:1", "pole:L5:1"])
    assert _served(loop7, net) == {"LD"}
    g = net.switch_gain_kw()
    assert g[sw1].tolist() == [0.0, 0.0, 400.0]  # the back-feed it makes possible (the tie loops now)
    assert g[sw2].tolist() == [0.0, 0.0, 0.0]
    net.set_switch(sw1, False)
    g = net.switch_gain_kw()
    assert g[tie].tolist() == [400.0, 150.0, 0.0] and net.switch_toggle_feasible()[sw2]
    assert g[sw2].tolist() == [0.0, 0.0, 0.0]


def test_sectionalizing_lookahead_by_hand(loop5):
    """``switch_restored_gain_kw``: opening SW1 once the known damage outside {B, C} is repaired.
    Loads: LA 100, LB 150, LC 250, LD 50 kW; the breaker on L1 feeds A, B and C."""
    # no damage: opening SW1 cuts B and C (400 kW); the open tie gets nothing
    assert _net(loop5).switch_restored_gain_kw().tolist() == [-400.0, 0.0]
    # a fault upstream at A: the feeder is dark and opening SW1 gains nothing now, but once A is
    # repaired the open SW1 would cut the healthy B and C
    net = _net(loop5, damaged=["pole:L1:1"])
    assert net.switch_gain_kw()[SW1, 0] == 0.0 and net.switch_restored_gain_kw()[SW1] == -400.0
    # a fault below SW1: isolating it brings A back, now and later alike (+100)
    assert _net(loop5, damaged=["pole:L2:1"]).switch_restored_gain_kw()[SW1] == 100.0
    # both: nothing now (A's own fault), +100 once A is repaired (sectionalizing ahead of the repair)
    net = _net(loop5, damaged=["pole:L1:1", "pole:L2:1"])
    assert net.switch_gain_kw()[SW1, 0] == 0.0 and net.switch_restored_gain_kw()[SW1] == 100.0
    # an open switch, and under v2 an opening that would drop served load, get 0
    net.set_switch(SW1, False)
    assert net.switch_restored_gain_kw().tolist() == [0.0, 0.0]
    v2 = NetworkState(loop5, LOOSE, switch_rules="v2")
    v2.reset(np.zeros(loop5.components.n, bool), np.zeros(loop5.components.n, bool))
    assert not v2.switch_toggle_feasible()[SW1] and v2.switch_restored_gain_kw().tolist() == [0.0, 0.0]
    # an unknown fault below counts for nothing: the operator expects to cut 400 kW
    hidden = _net(loop5, damaged=["pole:L1:1", "pole:L2:1"], known=["pole:L1:1"])
    assert hidden.switch_restored_gain_kw()[SW1] == -400.0


def test_section_gain_with_the_path_put_back_by_hand(loop5, tiny):
    """``section_gain_restored_kw``: a repair behind an opened sectionalizer or a blown fuse is worth
    what it restores once the switch is re-closed (the fuse re-fused), not 0."""
    pole2, pole1 = _c(loop5, "pole:L2:1"), _c(loop5, "pole:L1:1")
    net = _net(loop5, damaged=["pole:L2:1"])  # the breaker trips: only LD (50 kW) is served
    assert net.section_gain_kw()[pole2] == 500.0 and net.section_gain_restored_kw()[pole2] == 500.0
    net.set_switch(SW1, False)  # isolated: A is back (150 kW served); repairing L2 now lights nothing
    assert net.section_gain_kw()[pole2] == 0.0
    assert net.section_gain_restored_kw()[pole2] == 400.0  # B and C, once SW1 is closed again
    # with a fault at A too, L2's repair restores nothing until A's is done (never below 0); A's gives LA
    net = _net(loop5, damaged=["pole:L1:1", "pole:L2:1"])
    net.set_switch(SW1, False)
    g = net.section_gain_restored_kw()
    assert g[pole2] == 0.0 and g[pole1] == 100.0 == net.section_gain_kw()[pole1]
    # tiny: a pole down on L2 blows fuse F2 (latched); its repair alone lights nothing, with the fuse
    # re-fused it brings back B2 and B3 (200 + 300 kW)
    fused = NetworkState(tiny, LOOSE, fuse_latch=True)
    dmg = np.zeros(tiny.components.n, bool)
    dmg[POLE_L2] = True
    fused.reset(dmg, dmg)
    assert fused.blown.any()
    assert fused.section_gain_kw()[POLE_L2] == 0.0 and fused.section_gain_restored_kw()[POLE_L2] == 500.0


def test_a_crew_at_work_blocks_closing_into_its_section(loop5):
    net = _net(loop5, damaged=["pole:L1:1"])
    net.set_switch(SW1, False)
    net.start_work(_c(loop5, "pole:L2:2"))  # someone is working in {B, C}
    assert net.switch_toggle_feasible()[TIE] == False  # noqa: E712
    assert net.switch_gain_kw()[TIE].tolist() == [0.0, 0.0, 0.0]
    net.end_work(_c(loop5, "pole:L2:2"))
    assert net.switch_toggle_feasible()[TIE] == True  # noqa: E712


def test_an_unknown_fault_does_not_block_closing_but_trips_after(loop5):
    net = _net(loop5, damaged=["pole:L1:1", "pole:L2:2"], known=["pole:L1:1"])
    net.set_switch(SW1, False)
    assert net.switch_toggle_feasible()[TIE]               # the operator sees no fault behind the tie
    assert net.switch_gain_kw()[TIE, 0] == 400.0           # what it expects to gain
    net.set_switch(TIE, True)
    assert _served(loop5, net) == set()                     # closing into the hidden fault trips recloser R3


def test_a_known_damaged_switch_cannot_be_operated(loop5):
    net = _net(loop5, damaged=["switch:SW1"])
    assert net.switch_toggle_feasible()[SW1] == False  # noqa: E712
    assert net.switch_gain_kw()[SW1].tolist() == [0.0, 0.0, 0.0]


def test_closing_must_stay_within_the_limits(loop5):
    tight = PowerFlowLimits(max_loading=1e-4)
    net = _net(loop5, damaged=["pole:L1:1"], limits=tight)
    net.set_switch(SW1, False)
    assert net.switch_toggle_feasible().tolist() == [False, False]  # back-feeding B and C would overload
    assert net.switch_gain_kw()[SW1].tolist() == [0.0, 0.0, 0.0]
    net2 = _net(loop5, damaged=["pole:L1:1"], limits=tight)
    assert net2.switch_gain_kw()[SW1].tolist() == [0.0, 0.0, 0.0]   # opening is allowed; its two-step isn't


def test_a_closing_that_brings_an_over_voltage_down_is_allowed_under_no_worse(reg5):
    """With A's fault tripping the breaker and SW1 open, only S-M-R-D is lit, at 50 kW: R is at
    1.09 sqrt(1 - 2 (r 0.05 + x 0.005)) with the 1 km of L0 (r = 0.3 / 4.16^2, x = 0.4 / 4.16^2
    pu), above v_max_pu 1.07. Closing TIE back-feeds B and C (400 kW more) through L0 and lowers
    R to 1.09 sqrt(1 - 2 (r 0.45 + x 0.045)): still above 1.07, so ``strict`` refuses it (the
    area stays dark for good), ``no-worse`` allows it."""
    r, x = 0.3 / 4.16 ** 2, 0.4 / 4.16 ** 2
    v_now = 1.09 * np.sqrt(1 - 2 * (r * 0.05 + x * 0.005))
    v_closed = 1.09 * np.sqrt(1 - 2 * (r * 0.45 + x * 0.045))
    assert 1.07 < v_closed < v_now
    for rule, allowed in (("strict", False), ("no-worse", True)):
        net = _net(reg5, damaged=["pole:L1:1"], switch_rules="v2", limit_rule=rule)
        net.set_switch(SW1, False)
        assert net.limit_excess_now() == pytest.approx([v_now - 1.07, 0.0, 0.0], abs=2e-6)  # the regulator's 1e-4 pu
        assert net.switch_toggle_feasible().tolist() == [False, allowed]
        assert net.switch_gain_kw()[TIE, 0] == (400.0 if allowed else 0.0)
    # the two-step lookahead of opening SW1 (then closing TIE) follows the same rule
    for rule, best in (("strict", 0.0), ("no-worse", 400.0)):
        assert _net(reg5, damaged=["pole:L1:1"], switch_rules="v2", limit_rule=rule).switch_gain_kw()[SW1, 2] == best


def test_no_worse_refuses_a_new_violation_or_a_larger_one(reg5, loop5):
    # the same closing with L0 allowed 10 % loading: 450 kVA on its 2882 kVA rating is 0.156, a new
    # overload that the lower over-voltage does not buy
    net = _net(reg5, damaged=["pole:L1:1"], limits=PowerFlowLimits(max_loading=0.1), switch_rules="v2",
               limit_rule="no-worse")
    net.set_switch(SW1, False)
    assert net.limit_excess_now()[2] == 0.0 and not net.switch_toggle_feasible()[TIE]
    # loop5 with v_min 0.99995: D at 50 kW is at sqrt(1 - 2 (r 0.05 + x 0.005)) with L3's 75 m, under
    # v_min by 2.37e-5 pu; closing TIE adds 400 kW on L3 and deepens it: refused
    r, x = 0.3 * 0.075 / 4.16 ** 2, 0.4 * 0.075 / 4.16 ** 2
    net = _net(loop5, damaged=["pole:L1:1"], limits=PowerFlowLimits(v_min_pu=0.99995), limit_rule="no-worse")
    net.set_switch(SW1, False)
    assert net.limit_excess_now()[1] == pytest.approx(0.99995 - np.sqrt(1 - 2 * (r * 0.05 + x * 0.005)), rel=1e-9)
    assert not net.switch_toggle_feasible()[TIE]


def test_re_fusing_under_an_over_voltage_source(tiny):
    """tiny held at 1.08 pu (v_max 1.07): every lit state is 0.01 pu over at the source, whatever
    the load. Re-fusing F3 after its fault is repaired leaves that excess as it is: ``no-worse``
    allows it, ``strict`` never can."""
    hot = PowerFlowLimits(source_v_pu=1.08)
    for rule, allowed in (("strict", False), ("no-worse", True)):
        net = NetworkState(tiny, hot, fuse_latch=True, switch_rules="v2", limit_rule=rule)
        dmg = np.zeros(tiny.components.n, bool)
        dmg[POLE_L3] = True
        net.reset(dmg, dmg)
        assert net.blown.tolist() == [False, True]
        net.repair(POLE_L3)
        assert net.limit_excess_now() == pytest.approx([0.01, 0.0, 0.0], abs=1e-12)
        assert net.fuse_refusable().tolist() == [False, allowed]


def test_limit_rule_is_checked():
    with pytest.raises(ValueError, match="limit_rule"):
        NetworkState(None, LOOSE, limit_rule="lax")


def test_limits_ok_with_only_the_source_energized(tiny):
    on = np.array([True, False, False, False])
    served = np.zeros(3, bool)
    assert limits_ok(tiny, np.zeros(0, bool), served, on, PowerFlowLimits(source_v_pu=1.0))
    assert not limits_ok(tiny, np.zeros(0, bool), served, on,
                         PowerFlowLimits(v_min_pu=0.95, v_max_pu=1.07, source_v_pu=1.1))


def test_reset_restores_the_normal_switch_states(loop5):
    net = _net(loop5, damaged=["pole:L1:1"])
    net.set_switch(SW1, False)
    net.start_work(_c(loop5, "pole:L2:1"))
    net.reset(np.zeros(loop5.components.n, bool), np.ones(loop5.components.n, bool))
    assert net.switch_closed.tolist() == [True, False] and net.working.sum() == 0 and not net.known.any()
