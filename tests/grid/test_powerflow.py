"""LinDistFlow: a hand-computed chain, agreement with pandapower AC, limits and violations."""

from __future__ import annotations

import math

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.powerflow import NonRadialError, PowerFlowLimits, limit_excess, lindistflow, within_limits

pytest.importorskip("pandapower")
from marl_restore.grid.ac import run_ac, to_pandapower  # noqa: E402

# Measured max |V_ldf - V_ac| (pu), pandapower 3.5 (see the report in powerflow.py):
#   ieee13 intact 0.0035, ieee123 intact 0.0012, and the switched/damaged cases below
#   (worst: ieee123 Sw2 open + Sw7 closed, a long backfeed through reversed reg4, 0.0129).
V_TOL = 0.015
V_TOL_INTACT = 0.005
# Flows: LinDistFlow ignores losses (about 3 % of the feeder-head flow on both feeders).
P_RTOL = 0.05


def _chain(tmp_path):
    d = tmp_path / "chain"
    d.mkdir()
    (d / "buses.csv").write_text("bus,x,y,base_kv_ll,n_phases,is_source\n"
                                 "S,0,0,4.16,3,true\nA,1,0,4.16,3,false\nB,2,0,4.16,3,false\n")
    (d / "lines.csv").write_text(
        "name,from_bus,to_bus,phases,length,length_unit,linecode,r1_ohm_per_length_unit,"
        "x1_ohm_per_length_unit,is_switch,normally_open\n"
        "LSA,S,A,3,2,km,,0.5,1.0,false,false\n"
        "LAB,A,B,3,1,km,,0.5,1.0,false,false\n")
    (d / "branches.csv").write_text("element,element_type,from_bus,to_bus,phases,normally_open\n"
                                    "Line.LSA,line,S,A,3,false\nLine.LAB,line,A,B,3,false\n")
    (d / "loads.csv").write_text("name,bus,kw,kvar\nLA,A,100,50\nLB,B,200,100\n")
    return load_feeder(d)


def test_chain_hand_computed(tmp_path):
    f = _chain(tmp_path)
    z_base = 4.16 ** 2  # ohm on 1000 kVA
    r_sa, x_sa = 0.5 * 2 / z_base, 1.0 * 2 / z_base
    r_ab, x_ab = 0.5 / z_base, 1.0 / z_base
    # flows (pu on 1000 kVA): S->A carries both loads, A->B carries B's
    p_sa, q_sa, p_ab, q_ab = 0.3, 0.15, 0.2, 0.1
    w_a = 1.0 - 2 * (r_sa * p_sa + x_sa * q_sa)
    w_b = w_a - 2 * (r_ab * p_ab + x_ab * q_ab)
    res = lindistflow(f)
    i = f.bus_index
    assert res.v_pu[i["S"]] == pytest.approx(1.0)
    assert res.v_pu[i["A"]] == pytest.approx(math.sqrt(w_a), abs=1e-12)
    assert res.v_pu[i["B"]] == pytest.approx(math.sqrt(w_b), abs=1e-12)
    assert res.p_kw[f.branch_index["LSA"]] == pytest.approx(300.0)
    assert res.q_kvar[f.branch_index["LSA"]] == pytest.approx(150.0)
    assert res.p_kw[f.branch_index["LAB"]] == pytest.approx(200.0)
    # only load A served: B's bus stays energized at A's voltage
    res2 = lindistflow(f, load_served=[True, False])
    w_a2 = 1.0 - 2 * (r_sa * 0.1 + x_sa * 0.05)
    assert res2.v_pu[i["B"]] == pytest.approx(math.sqrt(w_a2), abs=1e-12)
    assert res2.p_kw[f.branch_index["LAB"]] == 0.0
    # de-energized B: nan voltage and no flow
    res3 = lindistflow(f, bus_energized=[True, True, False])
    assert np.isnan(res3.v_pu[i["B"]]) and res3.p_kw[f.branch_index["LSA"]] == pytest.approx(100.0)
    # the AC solution of the chain is close (losses only)
    ac = run_ac(f)
    assert np.nanmax(np.abs(ac["v_pu"] - res.v_pu)) < 2e-3


def _comp(f, name):
    return f.components.names.index(name)


def _configs():
    f13, f123 = load_feeder("ieee13"), load_feeder("ieee123")
    d13 = np.zeros(f13.components.n, bool)
    d13[_comp(f13, "pole:684611:1")] = True
    d123 = np.zeros(f123.components.n, bool)
    d123[_comp(f123, "pole:L9:1")] = True
    return {
        "ieee13 intact": (f13, {}),
        "ieee123 intact": (f123, {}),
        "ieee13 lateral 684 damaged": (f13, dict(damaged=d13)),
        "ieee13 Sw 671692 open": (f13, dict(switch_closed={"671692": False})),
        "ieee13 load x1.3": (f13, dict(load_scale=1.3)),
        "ieee123 Sw2 open": (f123, dict(switch_closed={"Sw2": False})),
        "ieee123 Sw2 open, Sw7 closed": (f123, dict(switch_closed={"Sw2": False, "Sw7": True})),
        "ieee123 Sw3 open, Sw7 closed": (f123, dict(switch_closed={"Sw3": False, "Sw7": True})),
        "ieee123 Sw4 open, Sw8 closed": (f123, dict(switch_closed={"Sw4": False, "Sw8": True})),
        "ieee123 Sw5 open, Sw7 closed": (f123, dict(switch_closed={"Sw5": False, "Sw7": True})),
        "ieee123 lateral pole L9 damaged": (f123, dict(damaged=d123)),
        "ieee123 load x1.5": (f123, dict(load_scale=1.5)),
    }


CONFIGS = _configs()


@pytest.mark.parametrize("name", list(CONFIGS))
def test_lindistflow_matches_ac(name):
    f, kw = CONFIGS[name]
    ldf = lindistflow(f, kw.get("switch_closed"), damaged=kw.get("damaged"), load_scale=kw.get("load_scale", 1.0))
    ac = run_ac(f, kw.get("switch_closed"), damaged=kw.get("damaged"), load_scale=kw.get("load_scale", 1.0))
    assert ac["converged"]
    on = ldf.bus_energized
    assert np.array_equal(on, ~np.isnan(ac["v_pu"]))
    assert np.all(np.isnan(ldf.v_pu[~on]))
    dv = np.nanmax(np.abs(ldf.v_pu - ac["v_pu"]))
    assert dv <= (V_TOL_INTACT if "intact" in name else V_TOL), f"{name}: max |dV| = {dv:.4f}"
    # flows on the main branches (the ones carrying >= 10 % of the head flow)
    big = np.abs(ldf.p_kw) >= 0.1 * np.abs(ldf.p_kw).max()
    np.testing.assert_allclose(ldf.p_kw[big], ac["p_kw"][big], rtol=P_RTOL)
    np.testing.assert_allclose(ldf.loading[big], ac["loading"][big], rtol=2 * P_RTOL, atol=0.02)
    if "damaged" in name or "open" in name and "closed" not in name:
        assert not on.all()


def test_damage_cuts_lateral():
    f, kw = CONFIGS["ieee13 lateral 684 damaged"]
    res = lindistflow(f, damaged=kw["damaged"])
    assert np.isnan(res.v_pu[f.bus_index["611"]])
    assert res.p_kw[f.branch_index["684611"]] == 0.0


@pytest.mark.parametrize("feeder", ["ieee13", "ieee123"])
def test_intact_feasible(feeder):
    f = load_feeder(feeder)
    res = lindistflow(f)
    assert res.feasible(), res.violations()
    assert res.violations() == []
    assert within_limits(f)
    assert not np.isnan(res.v_pu).any()
    assert res.served_kw == pytest.approx(f.total_load_kw)


def test_overload_reported():
    f = load_feeder("ieee123")
    res = lindistflow(f, load_scale=3.0)
    assert not res.feasible()
    msgs = res.violations()
    assert any(m.startswith("bus ") and "v_min_pu" in m for m in msgs)
    assert any(m.startswith("branch L115 ") and "max_loading" in m for m in msgs)
    assert not within_limits(f, load_scale=3.0)
    # loose limits accept it
    assert res.feasible(PowerFlowLimits(v_min_pu=0.5, v_max_pu=1.5, max_loading=10.0))
    # the excess per kind: [over-voltage, under-voltage, overload], from the extreme values
    assert res.excess().tolist() == [max(res.v_max - 1.07, 0.0), 0.95 - res.v_min, float(res.loading.max()) - 1.5]
    assert res.excess()[1] > 0 and res.excess()[2] > 0
    assert lindistflow(f).excess().tolist() == [0.0, 0.0, 0.0]


def test_limits_validate():
    assert PowerFlowLimits().validate() == PowerFlowLimits()
    with pytest.raises(ValueError, match="v_min_pu"):
        PowerFlowLimits(v_min_pu=1.1, v_max_pu=1.05).validate()
    with pytest.raises(ValueError, match="max_loading"):
        PowerFlowLimits(max_loading=-1).validate()
    with pytest.raises(ValueError, match="source_v_pu"):
        PowerFlowLimits(source_v_pu=float("nan")).validate()


def test_source_voltage_and_non_radial():
    f = load_feeder("ieee123")
    hi = lindistflow(f, limits=PowerFlowLimits(source_v_pu=1.02))
    assert hi.v_pu[f.bus_index["150"]] == pytest.approx(1.02)
    with pytest.raises(NonRadialError):
        lindistflow(f, {"Sw7": True, "Sw8": True, "Sw5": False})
    assert not within_limits(f, {"Sw5": False, "Sw8": True})
    assert limit_excess(f, {"Sw7": True, "Sw8": True, "Sw5": False}) is None  # no excess measures a loop


def test_to_pandapower_net():
    f = load_feeder("ieee13")
    net = to_pandapower(f, {"671692": False})
    assert len(net.bus) == f.n_buses
    assert not net.switch.closed.iloc[0]
    assert (~net.bus.in_service).sum() == 2   # 692 and 675 cut out
    assert (net.shunt.q_mvar < 0).all()       # capacitors inject
    reg = net.trafo[net.trafo.name == "reg1"].iloc[0]
    assert reg.tap_pos * reg.tap_step_percent / 100 == pytest.approx(f.branches[f.branch_index["reg1"]].tap_pu - 1)
