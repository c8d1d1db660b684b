"""grid.ac: the pandapower model of the balanced equivalent on hand cases.

* a 2-bus feeder whose exact AC voltage drop is the root of the quartic of a two-bus system;
* de-energized buses, and every element touching them, out of service;
* switch flows recovered by power balance of the subtree below each switch;
* flows reported in the direction of supply when a tie back-feeds a line.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("pandapower")

from marl_restore.grid import load_feeder  # noqa: E402
from marl_restore.grid.ac import run_ac, to_pandapower  # noqa: E402
from marl_restore.grid.loader import FeederWarning  # noqa: E402

LINE_HEAD = ("name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
             "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n")
KV = 4.16
Z_BASE = KV * KV  # ohm on 1000 kVA


def _feeder(folder: Path, buses: list[str], lines: list[str], branches: list[str], loads: list[str],
            extra: dict[str, str] | None = None):
    folder.mkdir(parents=True, exist_ok=True)
    rows = [f"{b},{i},{i % 2},{KV},3,{'true' if i == 0 else 'false'}" for i, b in enumerate(buses)]
    files = {
        "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\n" + "\n".join(rows) + "\n",
        "lines.csv": LINE_HEAD + "\n".join(lines) + "\n",
        "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n" + "\n".join(branches) + "\n",
        "loads.csv": "name,bus,kw,kvar\n" + "\n".join(loads) + "\n",
        **(extra or {}),
    }
    for name, text in files.items():
        (folder / name).write_text(text)
    return load_feeder(folder)


def _two_bus_v2(p, q, r, x, v0=1.0):
    """|V|^2 at the load of a two-bus system (constant PQ load): the larger root of
    W^2 - (V0^2 - 2(rP + xQ)) W + |z|^2 |S|^2 = 0 (all per unit)."""
    b = v0 * v0 - 2.0 * (r * p + x * q)
    return 0.5 * (b + math.sqrt(b * b - 4.0 * (r * r + x * x) * (p * p + q * q)))


@pytest.fixture(scope="module", autouse=True)
def _no_numba_jit():
    """pandapower's numba kernels take 4-9 s to compile in each process; these nets have a few buses, so
    the plain scipy path (the same Newton-Raphson) keeps the module fast. ``test_powerflow`` runs numba."""
    import pandapower as pp

    orig = pp.runpp

    def runpp(net, **kw):
        return orig(net, **{**kw, "numba": False})

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pp, "runpp", runpp)
        yield


@pytest.fixture(scope="module")
def two_bus(tmp_path_factory):
    # a long, heavily loaded line: 0.86 pu at the load, so the loader warns about the limits
    with pytest.warns(FeederWarning, match="limits"):
        return _feeder(tmp_path_factory.mktemp("ac2"), ["S", "A"], ["L,S,A,3,1,km,,false,false,2.0,4.0"],
                       ["Line.L,line,S,A,3,false"], ["LA,A,500,250"])


def test_two_bus_voltage_drop_by_hand(two_bus):
    f = two_bus
    r, x, p, q = 2.0 / Z_BASE, 4.0 / Z_BASE, 0.5, 0.25
    w = _two_bus_v2(p, q, r, x)
    ac = run_ac(f)
    assert ac["converged"] and not ac["regulator_vk_floored"]
    assert ac["v_pu"][f.bus_index["S"]] == pytest.approx(1.0, abs=1e-9)
    assert ac["v_pu"][f.bus_index["A"]] == pytest.approx(math.sqrt(w), abs=1e-6)   # 0.8607 pu
    loss_pu = r * (p * p + q * q) / w                                              # |I|^2 r with |I| = |S| / |V|
    assert ac["loss_kw"] == pytest.approx(loss_pu * 1000.0, rel=1e-5)
    k = f.branch_index["L"]
    assert ac["p_kw"][k] == pytest.approx(500.0 + loss_pu * 1000.0, rel=1e-6)      # entering at the source end
    assert ac["q_kvar"][k] == pytest.approx(250.0 + x * (p * p + q * q) / w * 1000.0, rel=1e-6)
    s_from = math.hypot(ac["p_kw"][k], ac["q_kvar"][k])
    rating = f.branches[k].rating_kva
    assert rating == pytest.approx(math.sqrt(3) * KV * 400.0)
    assert ac["loading"][k] == pytest.approx(s_from / rating, rel=1e-6)             # |S_from| > |S_to|
    # LinDistFlow's root drops the |z|^2 |S|^2 term: the AC voltage is lower
    assert math.sqrt(w) < math.sqrt(1.0 - 2.0 * (r * p + x * q)) - 0.01


def test_two_bus_load_scale_and_source_voltage(two_bus):
    f = two_bus
    r, x = 2.0 / Z_BASE, 4.0 / Z_BASE
    ac = run_ac(f, load_scale=0.5, source_v_pu=1.03)
    assert ac["v_pu"][0] == pytest.approx(1.03, abs=1e-9)
    assert ac["v_pu"][1] == pytest.approx(math.sqrt(_two_bus_v2(0.25, 0.125, r, x, 1.03)), abs=1e-6)
    # the cached base net is left as the next call needs it: the default call gives the default answer again
    again = run_ac(f)
    assert again["v_pu"][1] == pytest.approx(math.sqrt(_two_bus_v2(0.5, 0.25, r, x)), abs=1e-6)


def test_net_elements_follow_the_feeder(two_bus):
    f = two_bus
    net = to_pandapower(f)
    assert net.branch_map == [("line", 0)]
    line = net.line.iloc[0]
    assert line.length_km == 1.0 and line.r_ohm_per_km == pytest.approx(2.0) and line.x_ohm_per_km == pytest.approx(4.0)
    assert line.c_nf_per_km == 0.0
    assert line.max_i_ka == pytest.approx(f.branches[0].rating_kva / (math.sqrt(3) * KV) / 1000.0)  # 0.4 kA
    assert list(net.bus.vn_kv) == [KV, KV] and list(net.bus.name) == ["S", "A"]
    assert net.ext_grid.bus.tolist() == [0] and net.sn_mva == 1.0
    assert net.load.p_mw.tolist() == [0.5] and net.load.q_mvar.tolist() == [0.25]


# ------------------------------------------------------------------------------------ de-energized buses
@pytest.fixture(scope="module")
def chain(tmp_path_factory):
    # S -L1- A -SW- B -L2- C, loads at B and C, a capacitor at C
    return _feeder(tmp_path_factory.mktemp("ac4"), ["S", "A", "B", "C"],
                   ["L1,S,A,3,1,km,,false,false,0.5,1.0", "SW,A,B,3,0,none,,true,false,,",
                    "L2,B,C,3,2,km,,false,false,0.4,0.8"],
                   ["Line.L1,line,S,A,3,false", "Line.SW,switch,A,B,3,false", "Line.L2,line,B,C,3,false"],
                   ["LB,B,300,100", "LC,C,200,150"],
                   extra={"capacitors.csv": "name,bus,kvar\nCapC,C,120\n"})


def test_de_energized_buses_are_out_of_service(chain):
    f = chain
    on = np.array([True, True, True, False])
    net = to_pandapower(f, bus_energized=on)
    assert net.bus.in_service.tolist() == on.tolist()
    kinds = dict(zip((b.name for b in f.branches), net.branch_map))
    assert kinds["SW"][0] == "switch" and kinds["L1"][0] == "line" and kinds["L2"][0] == "line"
    assert bool(net.line.at[kinds["L1"][1], "in_service"]) and not bool(net.line.at[kinds["L2"][1], "in_service"])
    assert net.load.in_service.tolist() == [True, False] and net.shunt.in_service.tolist() == [False]
    ac = run_ac(f, bus_energized=on)
    assert ac["converged"]
    assert np.isnan(ac["v_pu"][3]) and not np.isnan(ac["v_pu"][:3]).any()
    assert ac["p_kw"][f.branch_index["L2"]] == 0.0 and ac["loading"][f.branch_index["L2"]] == 0.0
    assert ac["load_served"].tolist() == [True, False]
    # what is left is a two-bus system with LB at B behind L1 (the closed switch has no impedance)
    w = _two_bus_v2(0.3, 0.1, 0.5 / Z_BASE, 1.0 / Z_BASE)
    assert ac["v_pu"][2] == pytest.approx(math.sqrt(w), abs=1e-6)
    assert ac["v_pu"][1] == pytest.approx(ac["v_pu"][2], abs=1e-9)


def test_opening_the_switch_cuts_the_subtree(chain):
    f = chain
    ac = run_ac(f, {"SW": False})
    assert ac["bus_energized"].tolist() == [True, True, False, False]
    assert np.isnan(ac["v_pu"][2:]).all() and ac["v_pu"][1] == pytest.approx(1.0, abs=1e-9)  # no load: no drop
    assert ac["loss_kw"] == pytest.approx(0.0, abs=1e-9)
    assert np.all(ac["p_kw"] == 0.0)


def test_de_energized_source_gives_an_empty_solution(chain):
    ac = run_ac(chain, bus_energized=np.zeros(4, bool))
    assert not ac["converged"] and np.isnan(ac["v_pu"]).all() and ac["loss_kw"] == 0.0


# ------------------------------------------------------------------------------------ switch flows
def test_switch_flow_is_the_power_balance_of_its_subtree(chain):
    import pandapower as pp

    f = chain
    ac = run_ac(f)
    k1, ks, k2 = (f.branch_index[n] for n in ("L1", "SW", "L2"))
    # independent: the same net solved directly; A has no load, so the switch carries what L1 delivers at A
    net = to_pandapower(f)
    pp.runpp(net, init="flat", calculate_voltage_angles=True, numba=False)
    i1, i2 = net.branch_map[k1][1], net.branch_map[k2][1]
    delivered_p = -net.res_line.at[i1, "p_to_mw"] * 1000.0
    delivered_q = -net.res_line.at[i1, "q_to_mvar"] * 1000.0
    assert ac["p_kw"][ks] == pytest.approx(delivered_p, rel=1e-6)
    assert ac["q_kvar"][ks] == pytest.approx(delivered_q, rel=1e-6)
    # and at B: load B plus what enters L2
    assert ac["p_kw"][ks] == pytest.approx(300.0 + ac["p_kw"][k2], rel=1e-6)
    # L2 delivers LC's 200 kW; its reactive power at C is LC's 150 kvar less the capacitor's 120 V_C^2
    v_c = ac["v_pu"][3]
    q_at_c = -net.res_line.at[i2, "q_to_mvar"] * 1000.0
    assert q_at_c == pytest.approx(150.0 - 120.0 * v_c ** 2, rel=1e-6)
    assert -net.res_line.at[i2, "p_to_mw"] * 1000.0 == pytest.approx(200.0, rel=1e-6)
    # the switch loading is its |S| over its rating (the rating of a switch row: 400 A at its phases)
    rating = f.branches[ks].rating_kva
    assert ac["loading"][ks] == pytest.approx(math.hypot(ac["p_kw"][ks], ac["q_kvar"][ks]) / rating, rel=1e-9)
    # total: the source supplies the loads, the capacitor's output and the losses
    assert ac["p_kw"][k1] == pytest.approx(500.0 + ac["loss_kw"], rel=1e-6)


# ------------------------------------------------------------------------------------ back-feed direction
@pytest.fixture(scope="module")
def tie(tmp_path_factory):
    # S -L1- A -SW1- B -L2- D ;  S -L3- E -TIE- D  (TIE normally open)
    return _feeder(tmp_path_factory.mktemp("ac6"), ["S", "A", "B", "D", "E"],
                   ["L1,S,A,3,1,km,,false,false,0.3,0.6", "SW1,A,B,3,0,none,,true,false,,",
                    "L2,B,D,3,1,km,,false,false,0.4,0.4", "L3,S,E,3,1,km,,false,false,0.2,0.5",
                    "TIE,E,D,3,0,none,,true,true,,"],
                   ["Line.L1,line,S,A,3,false", "Line.SW1,switch,A,B,3,false", "Line.L2,line,B,D,3,false",
                    "Line.L3,line,S,E,3,false", "Line.TIE,switch,E,D,3,true"],
                   ["LB,B,100,50", "LD,D,200,100"])


def test_backfed_line_reports_flow_in_the_direction_of_supply(tie):
    f = tie
    normal = run_ac(f)
    back = run_ac(f, {"SW1": False, "TIE": True})
    k2, kt, k1 = f.branch_index["L2"], f.branch_index["TIE"], f.branch_index["L1"]
    r2, x2 = 0.4 / Z_BASE, 0.4 / Z_BASE
    v_b, v_d = back["v_pu"][f.bus_index["B"]], back["v_pu"][f.bus_index["D"]]
    # back-fed: L2 is fed at D and delivers LB at B; it carries LB plus its loss |S_B|^2 / V_B^2 * r
    s2 = (0.1 ** 2 + 0.05 ** 2) / v_b ** 2
    assert back["p_kw"][k2] == pytest.approx(100.0 + r2 * s2 * 1000.0, rel=1e-6)
    assert back["q_kvar"][k2] == pytest.approx(50.0 + x2 * s2 * 1000.0, rel=1e-6)
    assert v_b < v_d  # the drop runs from D to B
    # the tie carries both loads and L2's loss; SW1 and L1 carry nothing
    assert back["p_kw"][kt] == pytest.approx(300.0 + r2 * s2 * 1000.0, rel=1e-6)
    assert back["p_kw"][k1] == pytest.approx(0.0, abs=1e-9) and back["p_kw"][f.branch_index["SW1"]] == 0.0
    # normally L2 is fed at B and delivers LD
    v_d0 = normal["v_pu"][f.bus_index["D"]]
    assert normal["p_kw"][k2] == pytest.approx(200.0 + r2 * (0.2 ** 2 + 0.1 ** 2) / v_d0 ** 2 * 1000.0, rel=1e-6)
    assert normal["p_kw"][kt] == 0.0 and np.isfinite(normal["v_pu"]).all()


# ------------------------------------------------------------------------------------ regulator
def _regulated(folder, tap):
    extra = {
        "transformers.csv": "name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n"
                            "REG,true,A,R,2.4,2.4,2000,0.05,0.05,0.2\n",
        "regulators.csv": f"name,transformer,published_tap_pu\nREG,REG,{tap}\n",
    }
    return _feeder(folder, ["S", "A", "R", "B"],
                   ["L1,S,A,3,1,km,,false,false,0.3,0.6", "L2,R,B,3,1,km,,false,false,0.3,0.6"],
                   ["Line.L1,line,S,A,3,false", "Transformer.REG,regulator,A,R,3,false", "Line.L2,line,R,B,3,false"],
                   ["LB,B,0,0"], extra=extra)


def test_unloaded_regulator_output_is_tap_times_input(tmp_path):
    f = _regulated(tmp_path / "boost", 1.05)
    ac = run_ac(f, source_v_pu=0.98)
    v = dict(zip((b.name for b in f.buses), ac["v_pu"]))
    assert v["A"] == pytest.approx(0.98, abs=1e-9)
    assert v["R"] == pytest.approx(0.98 * 1.05, abs=1e-6) and v["B"] == pytest.approx(v["R"], abs=1e-9)
    g = _regulated(tmp_path / "buck", 0.95)  # a tap below 1 bucks
    assert run_ac(g)["v_pu"][g.bus_index["R"]] == pytest.approx(0.95, abs=1e-6)
