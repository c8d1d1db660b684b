"""sim.events: the event kernel (time, then kind priority, then insertion order) and why the order matters."""

from __future__ import annotations

import math

import numpy as np
import pytest

from marl_restore.sim import Event, EventKind, EventQueue, SimConfig, Simulator

from .helpers import make_scenario
from .tiny import POLE_L2


def test_queue_orders_by_time_then_priority_then_seq():
    q = EventQueue()
    q.push(Event(EventKind.TICKET, 2.0, target=1))
    q.push(Event(EventKind.HORIZON, 1.0))
    q.push(Event(EventKind.TICKET, 1.0, target=2))
    q.push(Event(EventKind.REPAIR_END, 1.0, crew=0))
    q.push(Event(EventKind.ROAD_REOPENED, 1.0, target=5))
    q.push(Event(EventKind.TICKET, 1.0, target=3))
    assert q.peek_time() == 1.0 and len(q) == 6
    out = [q.pop() for _ in range(len(q))]
    assert [(e.t_h, e.kind, e.target) for e in out] == [
        (1.0, EventKind.ROAD_REOPENED, 5), (1.0, EventKind.REPAIR_END, -1), (1.0, EventKind.TICKET, 2),
        (1.0, EventKind.TICKET, 3), (1.0, EventKind.HORIZON, -1), (2.0, EventKind.TICKET, 1)]
    assert not q and q.peek_time() == math.inf


def test_queue_ties_are_deterministic_first_in_first_out():
    def drain(order):
        q = EventQueue()
        for i in order:
            q.push(Event(EventKind.TRAVEL_END, 3.0, crew=i))
        return [q.pop().crew for _ in range(len(order))]

    assert drain([4, 1, 3, 0, 2]) == [4, 1, 3, 0, 2]
    # equal events never compare the payload (frozen dataclasses are not orderable)
    q = EventQueue()
    q.push(Event(EventKind.TICKET, 1.0, target=7))
    q.push(Event(EventKind.TICKET, 1.0, target=7))
    assert q.pop() == q.pop()


def test_queue_rejects_nan():
    q = EventQueue()
    with pytest.raises(ValueError, match="NaN"):
        q.push(Event(EventKind.TICKET, float("nan")))
    assert len(q) == 0


def test_simultaneous_events_state_changes_first_horizon_last():
    # every kind at one time, pushed in a shuffled order: roads, then work completions, then the
    # crew-calendar events, tickets, and the horizon last
    expected = ["ROAD_REOPENED", "ROAD_CLOSED", "REPAIR_END", "SWITCH_END", "TRAVEL_END", "BREAK_END", "SHIFT_START",
                "SHIFT_END", "BREAK_START", "TICKET", "HORIZON"]
    assert sorted(k.name for k in EventKind) == sorted(expected)
    q = EventQueue()
    for kind in np.random.default_rng(5).permutation(list(EventKind)):
        q.push(Event(EventKind(int(kind)), 4.0))
    q.push(Event(EventKind.ROAD_CLOSED, 3.999))
    assert q.pop().t_h == 3.999
    assert [q.pop().kind.name for _ in range(len(expected))] == expected


def test_a_repair_ending_at_the_horizon_counts(tiny):
    """REPAIR_END sorts before HORIZON: work finished at the horizon is not lost."""
    cfg = SimConfig(n_crews=1, break_h=0.0)
    probe = Simulator(tiny, cfg)
    probe.reset(make_scenario(tiny, {POLE_L2: 2.0}))
    probe.apply(0, POLE_L2)
    probe.advance()
    t_end = probe.metrics.repairs[0][2]
    sim = Simulator(tiny, SimConfig(n_crews=1, break_h=0.0, horizon_h=t_end))
    sim.reset(make_scenario(tiny, {POLE_L2: 2.0}))
    sim.apply(0, POLE_L2)
    sim.advance()
    assert sim.done and sim.t == t_end
    assert sim.metrics.repairs == [(0, POLE_L2, t_end)] and sim.net.served_kw == 600.0
