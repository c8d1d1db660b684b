"""ENS and critical t95 on the hand-built 4-bus feeder, computed by hand."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.sparse.csgraph import dijkstra

from marl_restore.sim import SimConfig, Simulator

from .helpers import CheckedSimulator, make_scenario
from .tiny import POLE_L2, XF_B3

V = 40.0  # km/h, the default crew speed; rho = 1


def _road_km(feeder, a, b):
    """Effective road distance between two road nodes, by an independent Dijkstra."""
    return float(dijkstra(feeder.roads.adjacency(), directed=False, indices=int(a))[int(b)])


def _road_real_km(feeder, a, b):
    """Real (driven) km along the shortest effective path between two road nodes (locals count once)."""
    r = feeder.roads
    _, pred = dijkstra(r.adjacency(), directed=False, indices=int(a), return_predecessors=True)
    seg = {frozenset((int(i), int(j))): k for k, (i, j) in enumerate(r.edges)}
    km, node = 0.0, int(b)
    while node != int(a):
        prev = int(pred[node])
        km += float(r.length_km[seg[frozenset((prev, node))]])
        node = prev
    return km


def test_feeder_structure(tiny):
    assert tiny.components.names == ("pole:L1:1", "pole:L2:1", "pole:L3:1", "xfmr:B1", "xfmr:B2", "xfmr:B3")
    assert tiny.topology.n_sections == 4
    assert tiny.topology.load_kw.tolist() == [100.0, 200.0, 300.0]
    assert tiny.topology.load_critical.tolist() == [False, True, True]


@pytest.mark.parametrize("cls", [Simulator, CheckedSimulator])
def test_ens_and_t95_by_hand(tiny, cls):
    r = tiny.roads
    # storm: the L2 pole (B2 and B3 lose supply when fuse F2 trips) and the B3 service transformer
    # (LD3 stays out until it is replaced); both known at t=0, 2 h and 1 h on site.
    sc = make_scenario(tiny, {POLE_L2: 2.0, XF_B3: 1.0}, horizon_h=48.0)
    sim = cls(tiny, SimConfig(n_crews=1, break_h=0.0))
    sim.reset(sc)
    assert sim.net.served_kw == 100.0  # only LD1 at B1 is served
    assert sim.due_crews() == [0]
    # leg 1: depot -> the L2 pole (off-road leg at both ends plus the road path)
    d1 = r.depot_leg_km[0] + _road_km(tiny, r.depot_node[0], r.component_node[POLE_L2]) + r.component_leg_km[POLE_L2]
    tau1 = d1 / V
    # leg 2: the L2 pole -> the B3 transformer
    d2 = r.component_leg_km[POLE_L2] + _road_km(tiny, r.component_node[POLE_L2], r.component_node[XF_B3]) \
        + r.component_leg_km[XF_B3]
    tau2 = d2 / V
    assert np.allclose(sim.component_travel_h(0)[[POLE_L2]], [tau1])
    sim.apply(0, POLE_L2)
    sim.advance()
    T1 = tau1 + 2.0  # the pole is back: B2 and B3 re-energized, LD2 served, LD3 still behind its transformer
    assert sim.t == pytest.approx(T1) and sim.due_crews() == [0]
    assert sim.net.served_kw == 300.0
    assert sim.net.state()[0].all()  # the repair re-energized the zone (all buses live)
    assert sim.metrics.ens_mwh == pytest.approx(500.0 * T1 / 1000.0)
    sim.apply(0, XF_B3)
    sim.advance()
    T2 = T1 + tau2 + 1.0
    assert sim.done and sim.terminated and not sim.truncated
    assert sim.t == pytest.approx(T2)
    assert sim.metrics.repairs == [(0, POLE_L2, pytest.approx(T1)), (0, XF_B3, pytest.approx(T2))]
    # ENS: 500 kW out on [0, T1], 300 kW out on [T1, T2], load multiplier 1
    ens = (500.0 * T1 + 300.0 * (T2 - T1)) / 1000.0
    assert sim.metrics.ens_mwh == pytest.approx(ens, rel=1e-12)
    # critical loads: LD2 out for T1 h, LD3 for T2 h; the 95th percentile of two values with linear
    # interpolation is T1 + 0.95 (T2 - T1)
    assert sim.metrics.crit_t95_min == pytest.approx((T1 + 0.95 * (T2 - T1)) * 60.0, rel=1e-12)
    # travel: the real km of both legs (off-road legs plus the road paths, locals at their real length)
    km1 = r.depot_leg_km[0] + _road_real_km(tiny, r.depot_node[0], r.component_node[POLE_L2]) \
        + r.component_leg_km[POLE_L2]
    km2 = r.component_leg_km[POLE_L2] + _road_real_km(tiny, r.component_node[POLE_L2], r.component_node[XF_B3]) \
        + r.component_leg_km[XF_B3]
    assert sim.metrics.travel_km == pytest.approx(km1 + km2, rel=1e-12)
    assert km1 + km2 < (d1 + d2) - 1e-6  # the locals make the effective distance longer than the driven one
    assert sim.metrics.violations == 0
    assert sim.metrics.summary()["repairs"] == 2


def test_ens_with_a_load_profile_and_late_ticket(tiny):
    # the B3 transformer only, reported at t=1.5 h; load multiplier 0.5 in hour 0, then 1.0
    r = tiny.roads
    mult = np.ones(49)
    mult[0] = 0.5
    sc = make_scenario(tiny, {XF_B3: 1.0}, confirm={XF_B3: 1.5}, horizon_h=48.0, load_multiplier=mult)
    sim = CheckedSimulator(tiny, SimConfig(n_crews=1, break_h=0.0))
    sim.reset(sc)
    # nothing known: the crew may only hold (or go home, it is at home: RETURN masked)
    assert sim.mask(0).sum() == 1 and sim.mask(0)[sim.layout.hold] == 1
    sim.apply(0, sim.layout.hold)
    sim.advance()
    assert sim.t == pytest.approx(1.5) and sim.due_crews() == [0]
    tau = (r.depot_leg_km[0] + _road_km(tiny, r.depot_node[0], r.component_node[XF_B3])
           + r.component_leg_km[XF_B3]) / V
    sim.apply(0, XF_B3)
    sim.advance()
    T = 1.5 + tau + 1.0
    assert sim.terminated and sim.t == pytest.approx(T)
    # 300 kW out on [0, T]: 0.5 x 1 h + 1.0 x (T - 1) h
    assert sim.metrics.ens_mwh == pytest.approx(300.0 * (0.5 + (T - 1.0)) / 1000.0)
    assert sim.metrics.crit_t95_min == pytest.approx(T * 60.0)  # one critical load out, T h
    assert sim.ens_independent() == pytest.approx(sim.metrics.ens_mwh)
