"""sim.config: SimConfig validation names the bad field; boundaries accepted; the simulator validates."""

from __future__ import annotations

import dataclasses

import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.powerflow import PowerFlowLimits
from marl_restore.sim import SimConfig, Simulator
from marl_restore.sim.config import MAX_CREWS, MAX_HORIZON_H


@pytest.mark.parametrize("kw,field", [
    ({"n_crews": 0}, "n_crews"),
    ({"n_crews": 2.5}, "n_crews"),
    ({"n_crews": True}, "n_crews"),
    ({"n_crews": MAX_CREWS + 1}, "n_crews"),
    ({"shift_h": -1.0}, "shift_h"),
    ({"rest_h": 0.0}, "rest_h"),
    ({"crew_speed_kmph": float("nan")}, "crew_speed_kmph"),
    ({"break_every_h": float("inf")}, "break_every_h"),
    ({"switch_op_h": 0}, "switch_op_h"),
    ({"horizon_h": -5}, "horizon_h"),
    ({"horizon_h": MAX_HORIZON_H + 1}, "horizon_h"),
    ({"break_h": -0.5}, "break_h"),
    ({"illegal_action": "ignore"}, "illegal_action"),
    ({"limit_rule": "lax"}, "limit_rule"),
    ({"replan_on_tickets": 1}, "replan_on_tickets"),
    ({"shift_offsets_h": [0.0, 1.0, 2.0]}, "shift_offsets_h"),
    ({"n_crews": 2, "shift_offsets_h": (0.0,)}, "shift_offsets_h"),
    ({"n_crews": 2, "shift_offsets_h": (0.0, -1.0)}, "shift_offsets_h"),
    ({"n_crews": 2, "n_switching_crews": 2}, "n_switching_crews"),
    ({"n_crews": 2, "n_switching_crews": -1}, "n_switching_crews"),
    ({"limits": {"v_min_pu": 0.9}}, "limits"),
])
def test_config_validation_names_the_field(kw, field):
    with pytest.raises(ValueError, match=rf"SimConfig\.{field}\b"):
        SimConfig(**kw).validate()


def test_bad_limits_are_named_by_their_own_field():
    with pytest.raises(ValueError, match=r"PowerFlowLimits\.v_min_pu"):
        SimConfig(limits=PowerFlowLimits(v_min_pu=1.1, v_max_pu=1.05)).validate()


@pytest.mark.parametrize("kw", [
    {},
    {"n_crews": 1},
    {"n_crews": MAX_CREWS},
    {"horizon_h": MAX_HORIZON_H},
    {"break_h": 0.0},
    {"n_crews": 3, "n_switching_crews": 2},
    {"n_crews": 2, "shift_offsets_h": (0.0, 12.0)},
    {"illegal_action": "hold", "replan_on_tickets": False},
])
def test_boundaries_are_accepted(kw):
    cfg = SimConfig(**kw)
    assert cfg.validate() is cfg


def test_frozen_with_one_docstring_per_field():
    cfg = SimConfig()
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.n_crews = 4  # type: ignore[misc]
    doc = SimConfig.__doc__
    for f in dataclasses.fields(SimConfig):
        assert f"{f.name}:" in doc, f"SimConfig docstring does not describe {f.name}"


def test_simulator_validates_config():
    feeder = load_feeder("ieee13")
    with pytest.raises(ValueError, match="n_crews"):
        Simulator(feeder, SimConfig(n_crews=0))
    sim = Simulator(feeder, SimConfig(n_crews=4, n_switching_crews=1))
    assert sim.K == 4 and sim.skills[:3].all() and not sim.skills[3].any()
    assert sim.depot_of.tolist() == [0, 1, 2, 0]  # crews spread over the depots in turn
