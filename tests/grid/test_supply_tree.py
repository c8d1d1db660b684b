"""grid.supply_tree: orientation (through a tie), the path matrix M and the regulator tap products, by hand.

The hand feeder (all 4.16 kV, 1 km lines)::

    S -L1- A -SW1- B =REG(t=1.05)=> C -L2- D
    S -L3- E -TIE(normally open)- D

Normally D is fed through the regulator; with SW1 open and TIE closed it is fed from E and the
regulator is walked backwards (C -> B).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.grid.powerflow import lindistflow
from marl_restore.grid.supply_tree import NonRadialError, feeder_arrays, supply_tree

TAP = 1.05
FILES = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nC,3,0,4.16,3,false\nD,3,1,4.16,3,false\nE,1,1,4.16,3,false\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                 "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                 "L1,S,A,3,1,km,,false,false,0.3,0.6\nSW1,A,B,3,0,none,,true,false,,\n"
                 "L2,C,D,3,1,km,,false,false,0.4,0.2\nL3,S,E,3,1,km,,false,false,0.2,0.5\n"
                 "TIE,E,D,3,0,none,,true,true,,\n",
    "transformers.csv": "name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n"
                        "REG,true,B,C,2.4,2.4,2000,0,0,0\n",
    "regulators.csv": f"name,transformer,published_tap_pu\nREG,REG,{TAP}\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Line.L1,line,S,A,3,false\nLine.SW1,switch,A,B,3,false\nTransformer.REG,regulator,B,C,3,false\n"
                    "Line.L2,line,C,D,3,false\nLine.L3,line,S,E,3,false\nLine.TIE,switch,E,D,3,true\n",
    "loads.csv": "name,bus,kw,kvar\nLB,B,100,50\nLD,D,200,100\nLE,E,50,0\n",
}
Z_BASE = 4.16 ** 2  # ohm on 1000 kVA
R = {"L1": 0.3 / Z_BASE, "L2": 0.4 / Z_BASE, "L3": 0.2 / Z_BASE}
X = {"L1": 0.6 / Z_BASE, "L2": 0.2 / Z_BASE, "L3": 0.5 / Z_BASE}
NORMAL = np.array([True, False])     # SW1 closed, TIE open
BACKFEED = np.array([False, True])   # SW1 open, TIE closed


@pytest.fixture(scope="module")
def feeder(tmp_path_factory):
    d = tmp_path_factory.mktemp("tree6")
    for name, text in FILES.items():
        (d / name).write_text(text)
    return load_feeder(d)


def _tree(f, sw, on=None):
    return supply_tree(f, np.ones(f.n_buses, bool) if on is None else on, sw)


def _named(f, t):
    """(child bus, parent bus, branch) per used branch, by name."""
    return {(f.buses[c].name, f.buses[p].name, f.branches[k].name) for c, p, k in zip(t.child, t.parent, t.used)}


def _direction(f, t):
    return {b.name: int(t.direction[k]) for k, b in enumerate(f.branches)}


def _path_rows(f, t):
    """Bus name -> set of branch names on its path from the source (read off M)."""
    return {f.buses[j].name: {f.branches[t.used[c]].name for c in np.flatnonzero(t.M[r])}
            for r, j in enumerate(t.on_idx)}


def test_normal_tree(feeder):
    f = feeder
    t = _tree(f, NORMAL)
    assert f.buses[t.on_idx[0]].name == "S" and len(t.on_idx) == 6 and len(t.used) == 5
    assert _named(f, t) == {("A", "S", "L1"), ("B", "A", "SW1"), ("C", "B", "REG"), ("D", "C", "L2"), ("E", "S", "L3")}
    assert _direction(f, t) == {"L1": 1, "SW1": 1, "REG": 1, "L2": 1, "L3": 1, "TIE": 0}
    assert _path_rows(f, t) == {"S": set(), "A": {"L1"}, "B": {"L1", "SW1"}, "C": {"L1", "SW1", "REG"},
                                "D": {"L1", "SW1", "REG", "L2"}, "E": {"L3"}}
    # columns of M are the used branches in the order of their child: M[row(child), col] = 1
    row = {f.buses[j].name: r for r, j in enumerate(t.on_idx)}
    for c, j in enumerate(t.child):
        assert t.M[row[f.buses[j].name], c] == 1.0
    # tap products: t^2 below the regulator, 1 elsewhere; drop coefficients 1 / T_parent forward
    T = {f.buses[j].name: t.T[r] for r, j in enumerate(t.on_idx)}
    assert T == pytest.approx({"S": 1.0, "A": 1.0, "B": 1.0, "C": TAP ** 2, "D": TAP ** 2, "E": 1.0})
    coef = {f.branches[k].name: t.coef[c] for c, k in enumerate(t.used)}
    assert coef == pytest.approx({"L1": 1.0, "SW1": 1.0, "REG": 1.0, "L2": 1.0 / TAP ** 2, "L3": 1.0})
    assert [f.buses[t.on_idx[r]].name for r in t.load_row] == ["B", "D", "E"]
    np.testing.assert_allclose(t.r, feeder_arrays(f).r[t.used])


def test_backfeed_through_the_tie_walks_branches_backwards(feeder):
    f = feeder
    t = _tree(f, BACKFEED)
    assert _named(f, t) == {("A", "S", "L1"), ("E", "S", "L3"), ("D", "E", "TIE"), ("C", "D", "L2"), ("B", "C", "REG")}
    assert _direction(f, t) == {"L1": 1, "SW1": 0, "REG": -1, "L2": -1, "L3": 1, "TIE": 1}
    assert _path_rows(f, t) == {"S": set(), "A": {"L1"}, "E": {"L3"}, "D": {"L3", "TIE"}, "C": {"L3", "TIE", "L2"},
                                "B": {"L3", "TIE", "L2", "REG"}}
    # a regulator walked backwards divides by t^2: (a, c) = (1/t^2, 1), so coef = c / (a T_parent) = t^2
    T = {f.buses[j].name: t.T[r] for r, j in enumerate(t.on_idx)}
    assert T == pytest.approx({"S": 1.0, "A": 1.0, "E": 1.0, "D": 1.0, "C": 1.0, "B": 1.0 / TAP ** 2})
    coef = {f.branches[k].name: t.coef[c] for c, k in enumerate(t.used)}
    assert coef == pytest.approx({"L1": 1.0, "L3": 1.0, "TIE": 1.0, "L2": 1.0, "REG": TAP ** 2})


def test_lindistflow_on_both_trees_by_hand(feeder):
    f = feeder
    i = f.bus_index
    # normal: L1 and SW1 carry LB + LD (0.3 + j0.15 pu), L2 carries LD, L3 carries LE
    w_a = 1.0 - 2 * (R["L1"] * 0.3 + X["L1"] * 0.15)
    w_c = TAP ** 2 * w_a                        # ideal regulator: W_to = t^2 W_from
    w_d = w_c - 2 * (R["L2"] * 0.2 + X["L2"] * 0.1)
    w_e = 1.0 - 2 * (R["L3"] * 0.05)
    v = lindistflow(f, NORMAL).v_pu
    assert v[[i["A"], i["B"], i["C"], i["D"], i["E"]]] == pytest.approx(np.sqrt([w_a, w_a, w_c, w_d, w_e]), abs=1e-12)
    # backfeed: L3 carries everything (0.35 + j0.15), TIE carries LB + LD, L2 (walked D -> C) and REG carry LB
    res = lindistflow(f, BACKFEED)
    w_e = 1.0 - 2 * (R["L3"] * 0.35 + X["L3"] * 0.15)
    w_c = w_e - 2 * (R["L2"] * 0.1 + X["L2"] * 0.05)
    w_b = w_c / TAP ** 2                        # backwards: W_from = W_to / t^2 (a fixed tap bucks in reverse)
    assert res.v_pu[[i["S"], i["A"], i["E"], i["D"], i["C"], i["B"]]] == pytest.approx(
        np.sqrt([1.0, 1.0, w_e, w_e, w_c, w_b]), abs=1e-12)
    p = {b.name: res.p_kw[k] for k, b in enumerate(f.branches)}
    assert p == pytest.approx({"L1": 0.0, "SW1": 0.0, "REG": 100.0, "L2": 100.0, "L3": 350.0, "TIE": 300.0})
    assert res.direction[f.branch_index["REG"]] == -1


def test_partial_energization_drops_rows(feeder):
    f = feeder
    on = np.ones(f.n_buses, bool)
    on[f.bus_index["D"]] = False
    t = supply_tree(f, on, NORMAL)
    assert len(t.on_idx) == 5 and f.bus_index["D"] not in t.on_idx
    assert {f.branches[k].name for k in t.used} == {"L1", "SW1", "REG", "L3"}
    assert t.load_row.tolist()[1] == -1  # LD sits on the de-energized bus
    assert t.direction[f.branch_index["L2"]] == 0


def test_not_a_tree(feeder):
    f = feeder
    with pytest.raises(NonRadialError, match="TIE"):          # a loop: both SW1 and TIE closed
        _tree(f, np.array([True, True]))
    with pytest.raises(NonRadialError):                        # B, C, D marked energized but cut off
        _tree(f, np.array([False, False]))
    on = np.zeros(f.n_buses, bool)
    on[[f.bus_index["S"], f.bus_index["D"]]] = True            # two buses, no branch between them
    with pytest.raises(NonRadialError):
        supply_tree(f, on, NORMAL)


def test_trees_are_cached_per_state(feeder):
    f = feeder
    a = _tree(f, NORMAL)
    assert _tree(f, NORMAL.copy()) is a
    assert _tree(f, BACKFEED) is not a
    assert feeder_arrays(f) is feeder_arrays(f)
    d = feeder_arrays(f)
    assert (d.nb, d.nl) == (6, 6) and d.switch_branch.tolist() == [f.branch_index["SW1"], f.branch_index["TIE"]]
    assert d.t2[f.branch_index["REG"]] == pytest.approx(TAP ** 2)
    assert d.load_p.tolist() == pytest.approx([0.1, 0.2, 0.05]) and math.isclose(d.load_q[1], 0.1)
