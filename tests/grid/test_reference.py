"""The unbalanced OpenDSS reference and the errors of the balanced models against it.

Tolerances are the measured errors (``benchmarks/bench_opendss.py``) rounded up; they document
what the balanced positive-sequence equivalent costs on the strongly unbalanced IEEE feeders:

* per-bus worst-phase |V_phase - V_balanced|: ieee13 <= 0.065 pu (phase B sits 0.05 above A and C
  below the regulator), ieee123 <= 0.03 pu, for LinDistFlow and pandapower alike;
* branch loading (worst phase against the per-phase rating share) on branches with >= 10 % of the
  head flow: within 0.35 of the balanced loading (the worst phase carries up to 30 % more);
* served kW: within 2 % (OpenDSS's constant-Z/I loads and vminpu).
"""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from marl_restore.grid import FeederFormatError, load_feeder, run_opendss
from marl_restore.grid.opendss.compare import compare, transfer_pairs
from marl_restore.grid.powerflow import DEFAULT_LIMITS, PowerFlowLimits, lindistflow

pytest.importorskip("opendssdirect")
pytest.importorskip("pandapower")

TOL = {"ieee13": dict(dv=0.065, mean=0.035), "ieee123": dict(dv=0.03, mean=0.015)}


def _configs(name):
    f = load_feeder(name)
    out = {"intact": {}}
    for opened, closed in transfer_pairs(f):
        if closed != "Sw8":
            out[f"{opened}/{closed}"] = dict(switch_closed={opened: False, closed: True})
    first = "671692" if name == "ieee13" else "Sw2"
    out[f"{first} open"] = dict(switch_closed={first: False})
    mask = np.zeros(f.components.n, bool)
    mask[f.components.names.index("pole:632645:1" if name == "ieee13" else "pole:L9:1")] = True
    out["lateral damaged"] = dict(damaged=mask)
    return f, out


@pytest.mark.parametrize("name", ["ieee13", "ieee123"])
def test_balanced_models_against_opendss(name):
    f, cfgs = _configs(name)
    for label, kw in cfgs.items():
        res = compare(f, **kw)
        ref = res["opendss"]
        assert ref.converged, label
        assert np.array_equal(ref.bus_energized, lindistflow(f, kw.get("switch_closed"),
                                                             damaged=kw.get("damaged")).bus_energized)
        for model in ("lindistflow", "pandapower"):
            e = res[model]
            assert e["dv_max"] <= TOL[name]["dv"], (label, model, e)
            assert e["dv_mean"] <= TOL[name]["mean"], (label, model, e)
            assert e["loading_err"] <= 0.35, (label, model, e)
            assert abs(e["served_err"]) <= 0.02, (label, model, e)
            assert e["dead_phase_buses"] == 0


def test_worst_phase_overloads_where_the_balanced_trunk_does_not():
    """ieee123 intact: the worst phase of the trunk carries 157 % of the 400 A rating, the balanced
    equivalent 128-132 %: the 150 % emergency limit holds for the balanced model only."""
    f = load_feeder("ieee123")
    res = compare(f)
    assert res["opendss"].loading.max() > 1.5 > res["lindistflow"]["loading_max"]
    assert res["lindistflow"]["feasible"] and not res["lindistflow"]["dss_feasible"]


def test_single_phase_tie_cannot_backfeed_three_phases():
    """Sw8 (phase A only) back-feeding the three-phase area behind Sw4: OpenDSS leaves phases B and C
    dead; the balanced equivalent would serve everything, so the limits refuse phase-starved buses."""
    f = load_feeder("ieee123")
    sw = {"Sw4": False, "Sw8": True}
    res = compare(f, switch_closed=sw, ac=False)
    assert res["lindistflow"]["dead_phase_buses"] >= 20
    assert res["lindistflow"]["served_err"] > 0.2  # the balanced model over-serves by a third
    ldf = lindistflow(f, sw)
    assert ldf.phase_starved.sum() >= 20 and not ldf.feasible()
    assert "fewer phases" in ldf.violations()[-1]
    assert ldf.feasible(PowerFlowLimits(phase_check=False))  # the check is what refuses it


def test_state_is_undone_between_calls():
    f = load_feeder("ieee123")
    a = run_opendss(f)
    run_opendss(f, {"Sw2": False, "Sw7": True}, damaged=[f.components.names.index("pole:L9:1")])
    b = run_opendss(f)
    # the same solution within the solver's tolerance (each solve starts from the previous one)
    np.testing.assert_allclose(a.v_phase_pu, b.v_phase_pu, atol=1e-5, equal_nan=True)
    np.testing.assert_allclose(a.loading, b.loading, atol=1e-4)
    assert a.served_kw == pytest.approx(b.served_kw, rel=1e-5)
    assert a.feasible(DEFAULT_LIMITS) == b.feasible(DEFAULT_LIMITS)


def test_source_voltage_and_load_scale_follow_the_arguments():
    f = load_feeder("ieee13")
    lo, hi = run_opendss(f, source_v_pu=0.98), run_opendss(f, load_scale=1.2)
    base = run_opendss(f)
    assert np.nanmax(lo.v_phase_pu[f.bus_index["SourceBus"]]) == pytest.approx(0.98, abs=1e-3)
    assert hi.served_kw > 1.15 * base.served_kw


def test_refuses_a_feeder_without_a_circuit(tmp_path):
    d = tmp_path / "f13"
    shutil.copytree(load_feeder("ieee13").folder, d, ignore=shutil.ignore_patterns("opendss.csv", "raw"))
    with pytest.raises(FeederFormatError, match="names no OpenDSS circuit"):
        run_opendss(load_feeder(d))
