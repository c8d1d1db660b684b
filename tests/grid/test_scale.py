"""Large-feeder machinery: linear-memory LinDistFlow, loss sweeps, source voltage, phase coverage."""

from __future__ import annotations

import math
import shutil

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.loader import FeederWarning
from marl_restore.grid.powerflow import PowerFlowLimits, lindistflow
from marl_restore.grid.supply_tree import supply_tree


def _chain(tmp_path, n: int, settings: str = ""):
    """A 3-phase chain S - 1 - 2 - ... - n with 0.1 kW / 0.05 kvar at every bus, 0.01 + j0.02 ohm per span."""
    d = tmp_path / f"chain{n}"
    d.mkdir()
    buses = ["bus,x,y,base_kv_ll,n_phases,is_source", "S,0,0,12.47,3,true"]
    lines = ["name,from_bus,to_bus,phases,length,length_unit,linecode,r1_ohm_per_length_unit,x1_ohm_per_length_unit,"
             "is_switch,normally_open"]
    branches = ["element,element_type,from_bus,to_bus,phases,normally_open"]
    loads = ["name,bus,kw,kvar"]
    prev = "S"
    for i in range(1, n + 1):
        buses.append(f"B{i},{i},0,12.47,3,false")
        lines.append(f"L{i},{prev},B{i},3,1,km,,0.01,0.02,false,false")
        branches.append(f"Line.L{i},line,{prev},B{i},3,false")
        loads.append(f"D{i},B{i},0.1,0.05")
        prev = f"B{i}"
    for name, rows in (("buses", buses), ("lines", lines), ("branches", branches), ("loads", loads)):
        (d / f"{name}.csv").write_text("\n".join(rows) + "\n")
    (d / "settings.csv").write_text("key,value\nname,chain\n" + settings)
    return load_feeder(d)


def test_long_chain_closed_form(tmp_path):
    n = 3000
    with pytest.warns(FeederWarning, match="violates the default power-flow limits"):  # 0.94 pu at the far end
        f = _chain(tmp_path, n)
    res = lindistflow(f)
    z_base = 12.47 ** 2
    r, x = 0.01 / z_base, 0.02 / z_base
    # branch k (1-based) carries the n - k + 1 loads below it; W_k = 1 - 2 sum_{j<=k} (r P_j + x Q_j)
    m = np.arange(n, 0, -1)
    w = 1.0 - 2.0 * np.cumsum(r * m * 1e-4 + x * m * 5e-5)
    assert w.min() > 0.8
    np.testing.assert_allclose(res.v_pu[1:], np.sqrt(w), atol=1e-12)
    np.testing.assert_allclose(res.p_kw[:3], [0.1 * n, 0.1 * (n - 1), 0.1 * (n - 2)])
    t = supply_tree(f, res.bus_energized, f.topology.normal_switch_closed)
    assert "M" not in vars(t) and t.nbytes < 2_000_000  # no dense path matrix is kept (it would be 72 MB)


def test_loss_sweeps_match_the_ac_solution(tmp_path):
    pytest.importorskip("pandapower")
    from marl_restore.grid.ac import run_ac

    d = tmp_path / "l123"
    shutil.copytree(load_feeder("ieee123").folder, d, ignore=shutil.ignore_patterns("opendss.csv", "raw"))
    with (d / "settings.csv").open("a") as fh:
        fh.write("loss_sweeps,8,test\n")
    plain, lossy = load_feeder("ieee123"), load_feeder(d)
    k = plain.branch_index["L115"]
    for scale in (1.0, 1.5):
        ac = run_ac(plain, load_scale=scale)
        a, b = lindistflow(plain, load_scale=scale), lindistflow(lossy, load_scale=scale)
        assert b.p_kw[k] == pytest.approx(ac["p_kw"][k], rel=1e-3)        # the losses are in the flow
        assert a.p_kw[k] < ac["p_kw"][k] * 0.98                           # plain LinDistFlow drops them
    assert np.nanmax(np.abs(b.v_pu - ac["v_pu"])) < 0.001 < np.nanmax(np.abs(a.v_pu - ac["v_pu"]))


def test_loss_sweeps_detect_collapse(tmp_path):
    f = _chain(tmp_path, 60, settings="loss_sweeps,20\n")
    ok = lindistflow(f)
    assert not ok.collapsed and ok.feasible(PowerFlowLimits(v_min_pu=0.5))
    heavy = lindistflow(f, load_scale=4e5)
    assert heavy.collapsed and not heavy.feasible(PowerFlowLimits(v_min_pu=0.01, max_loading=1e9))
    assert any("voltage collapse" in v for v in heavy.violations())


def test_source_voltage_from_the_feeder_settings(tmp_path):
    d = tmp_path / "s13"
    shutil.copytree(load_feeder("ieee13").folder, d, ignore=shutil.ignore_patterns("opendss.csv", "raw"))
    with (d / "settings.csv").open("a") as fh:
        fh.write("source_v_pu,1.02,test\n")
    with pytest.warns(FeederWarning, match="RG60"):  # 1.02 pu at the source puts the regulator output over 1.07
        f = load_feeder(d)
    g = load_feeder("ieee13")
    assert f.settings.source_v_pu == 1.02 and g.settings.source_v_pu == 1.0
    np.testing.assert_allclose(lindistflow(f).v_pu, lindistflow(g, limits=PowerFlowLimits(source_v_pu=1.02)).v_pu)
    assert lindistflow(f, limits=PowerFlowLimits(source_v_pu=1.0)).v_pu[f.bus_index["SourceBus"]] == 1.0
    assert PowerFlowLimits().source_for(f) == 1.02 and PowerFlowLimits(source_v_pu=0.99).source_for(f) == 0.99
    with pytest.raises(ValueError, match="source_v_pu"):
        PowerFlowLimits(source_v_pu=2.0).validate()


def test_intact_feeders_have_no_starved_bus():
    for name in ("ieee13", "ieee123"):
        res = lindistflow(load_feeder(name))
        assert not res.phase_starved.any() and res.feasible() and math.isfinite(res.v_min)
