"""Import hygiene, the event kernel and configuration validation."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from marl_restore.sim import Event, EventKind, EventQueue, SimConfig, Simulator


def test_sim_imports_no_rl_libraries():
    code = ("import marl_restore.sim, sys; "
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('pettingzoo', 'torch', 'torch_geometric', 'gymnasium')); "
            "assert not bad, bad")
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert res.returncode == 0, res.stderr


# ----------------------------------------------------------------------------- event kernel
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
    assert drain([4, 1, 3, 0, 2]) == drain([4, 1, 3, 0, 2])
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


def test_priorities_put_state_changes_before_decision_triggers():
    # road and work completions are processed before shift ends, tickets and the horizon
    assert EventKind.ROAD_REOPENED < EventKind.REPAIR_END < EventKind.TRAVEL_END < EventKind.SHIFT_END
    assert EventKind.SHIFT_END < EventKind.TICKET < EventKind.HORIZON


# ----------------------------------------------------------------------------- config
@pytest.mark.parametrize("kw,field", [
    ({"n_crews": 0}, "n_crews"),
    ({"n_crews": 2.5}, "n_crews"),
    ({"shift_h": -1.0}, "shift_h"),
    ({"rest_h": 0.0}, "rest_h"),
    ({"crew_speed_kmph": float("nan")}, "crew_speed_kmph"),
    ({"horizon_h": -5}, "horizon_h"),
    ({"break_h": -0.5}, "break_h"),
    ({"illegal_action": "ignore"}, "illegal_action"),
    ({"n_crews": 2, "shift_offsets_h": (0.0,)}, "shift_offsets_h"),
    ({"n_crews": 2, "shift_offsets_h": (0.0, -1.0)}, "shift_offsets_h"),
    ({"n_crews": 2, "n_switching_crews": 2}, "n_switching_crews"),
])
def test_config_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"SimConfig\.{field}\b"):
        SimConfig(**kw).validate()


def test_simulator_validates_config():
    from marl_restore.grid import load_feeder

    with pytest.raises(ValueError, match="n_crews"):
        Simulator(load_feeder("ieee13"), SimConfig(n_crews=0))
    assert SimConfig().validate() == SimConfig()
