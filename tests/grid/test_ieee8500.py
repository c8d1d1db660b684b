"""The built-in IEEE 8500-node feeder (imported from the published OpenDSS files) at utility scale.

Marked slow: the first import into a fresh cache and the OpenDSS solutions take 10-30 s. The
figures quoted in the README come from ``benchmarks/bench_scale.py`` and ``bench_opendss.py``.
"""

from __future__ import annotations

import csv
import re
import time
from pathlib import Path

import numpy as np
import pytest

from marl_restore.grid import builtin_feeders, load_feeder, run_opendss
from marl_restore.grid.powerflow import lindistflow
from marl_restore.hazards import sample_scenario

pytest.importorskip("opendssdirect")
pytestmark = pytest.mark.slow
DATA = Path(__file__).resolve().parents[2] / "marl_restore" / "grid" / "data" / "ieee8500"
LOAD_S: list[float] = []


@pytest.fixture(scope="module")
def f8500(tmp_path_factory):
    import os

    old = os.environ.get("MARL_RESTORE_CACHE")
    os.environ["MARL_RESTORE_CACHE"] = str(tmp_path_factory.mktemp("cache8500"))
    t0 = time.perf_counter()
    f = load_feeder("ieee8500")
    f.components, f.roads, f.topology
    LOAD_S.append(time.perf_counter() - t0)
    yield f
    if old is None:
        os.environ.pop("MARL_RESTORE_CACHE")
    else:
        os.environ["MARL_RESTORE_CACHE"] = old


def test_published_sizes(f8500):
    f = f8500
    assert "ieee8500" in builtin_feeders()
    assert f.name == "ieee8500" and len(f.loads) == 1177
    assert f.total_load_kw == pytest.approx(10773.17, abs=0.01)  # Loads.dss, balanced case
    # 4,876 buses with the secondaries; 1,177 service transformers and their triplex collapse
    assert f.n_buses == 4876 - 2 * 1177 and len(f.switch_names) == 43 and len(f.tie_switches) == 5
    assert f.settings.source_v_pu == 1.05 and f.settings.territory_across_km == pytest.approx(12.11)
    assert len(f.depots) == 8 and len(f.critical_loads) == 59
    c = f.components.count_by_class()
    assert c["transformer_pole"] >= 1100 and c["regulator"] == 4 and c["switch"] == 43
    assert LOAD_S[0] < 60.0  # first import included (the benchmark quotes the warm figure)


def test_protection_follows_the_documented_rule(f8500):
    """protection.csv: CB1 on FEEDER_REG, a fuse on every lateral tap, and the published Fuses.DSS lines."""
    f = f8500
    bus = {b.name: b for b in f.buses}
    taps = {b.name for b in f.branches if b.kind == "line" and b.n_phases < bus[b.from_bus].n_phases}
    published = {m.group(1).lower() for m in re.finditer(r"LINE\.(\S+)", (DATA / "raw" / "Fuses.DSS").read_text(), re.I)}
    fuses = {d.branch for d in f.protection if d.kind == "fuse"}
    assert {d.branch for d in f.protection if d.kind == "breaker"} == {"FEEDER_REG"}
    assert fuses == taps | {b.name for b in f.branches if b.name.lower() in published}
    with (DATA / "protection.csv").open() as fh:
        assert sum(1 for _ in csv.DictReader(fh)) == len(f.protection)


def test_intact_feasible_and_close_to_opendss(f8500):
    f = f8500
    ldf = lindistflow(f)
    assert ldf.feasible(), ldf.violations()[:3]
    ref = run_opendss(f)
    assert ref.converged and ref.served_kw == pytest.approx(f.total_load_kw, rel=1e-3)
    err = np.nanmax(np.abs(ref.v_phase_pu - ldf.v_pu[:, None]), axis=1)
    assert np.nanmax(err) < 0.06  # measured 0.050 (0.075 without the loss sweeps)
    assert ref.loss_kw == pytest.approx(1210.0, rel=0.01)


def test_switched_and_damaged_against_opendss(f8500):
    """LinDistFlow (with the loss sweeps) and pandapower within 0.06 pu of every OpenDSS phase on a
    switched and a damaged configuration (measured 0.043-0.054); served kW within 2 %."""
    pytest.importorskip("pandapower")
    from marl_restore.grid.opendss.compare import compare

    f = f8500
    pole = np.zeros(f.components.n, bool)
    pole[f.components.names.index("pole:LN5502549-1:1")] = True
    for kw, ac in ((dict(switch_closed={"L5437_48332_sw": False}), False), (dict(damaged=pole), True)):
        res = compare(f, ac=ac, **kw)
        assert res["opendss"].converged
        for model in ("lindistflow",) + (("pandapower",) if ac else ()):
            e = res[model]
            assert e["dv_max"] < 0.06 and abs(e["served_err"]) < 0.02 and e["loading_err"] < 0.25, (kw, model, e)


def test_single_phase_tie_transfer_is_refused(f8500):
    f = f8500
    ldf = lindistflow(f, {"V9111_48332_sw": False, "V7995_48332_sw": True})
    assert not ldf.feasible() and ldf.phase_starved.sum() > 100


def test_scenario_and_episode_speed(f8500):
    from marl_restore.envs import env

    f = f8500
    sample_scenario(f, "hurricane", 0)
    t0 = time.perf_counter()
    sc = sample_scenario(f, "combined", 1)
    assert time.perf_counter() - t0 < 2.0  # 0.1 s measured; generous for a loaded CI machine
    assert sc.n_damaged > 0
    e = env("ieee8500", 30, "hurricane")
    e.reset(seed=3)
    rng = np.random.default_rng(0)
    n = 0
    for agent in e.agent_iter():
        obs, _, term, trunc, _ = e.last()
        if term or trunc or n >= 300:
            break
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
        n += 1
    assert n == 300
