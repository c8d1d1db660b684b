"""Heuristic choices on small hand-built observations."""

import numpy as np
import pytest

from marl_restore.envs.observation import FEATURES
from marl_restore.policies import available_policies, make_policy
from marl_restore.policies.heuristics import CLEAR_ESTIMATE_H, MIN_VALUE_MW, TRAVEL_SCALE_H
from marl_restore.sim.crews import ActionLayout

C = {n: i for i, n in enumerate(FEATURES["component"])}
K = {n: i for i, n in enumerate(FEATURES["crew"])}
BLOCKS = ("switch", "fuse", "section", "road_edge")


def _obs(rows, crews=((0.0, 0.0, 1),), mask=None, n_switches=0, kind="line"):
    """rows: dicts of component features (the remaining work defaults to the estimate); crews: (x, y, self)
    tuples (x, y in territory units); the acting crew is of type ``kind``."""
    n = len(rows)
    comp = np.zeros((n, len(FEATURES["component"])), np.float32)
    for i, r in enumerate(rows):
        for k, v in r.items():
            comp[i, C[k]] = v
        if "work_left_12h" not in r:
            comp[i, C["work_left_12h"]] = comp[i, C["est_repair_12h"]]
    crew = np.zeros((len(crews), len(FEATURES["crew"])), np.float32)
    for j, (x, y, me) in enumerate(crews):
        crew[j, 0], crew[j, 1], crew[j, K["self"]], crew[j, K["on_shift"]] = x, y, me, 1
        crew[j, K[f"type_{kind if me else 'line'}"]] = 1
    m = np.ones(n + n_switches + 2, np.int8) if mask is None else np.asarray(mask, np.int8)
    obs = {"component": comp, "crew": crew}
    obs.update({b: np.zeros((n_switches if b == "switch" else 0, len(FEATURES[b])), np.float32) for b in BLOCKS})
    return {"observation": obs, "action_mask": m}


def _info(n, xy=None, n_switches=0):
    L = ActionLayout(n, n_switches)
    return {"n_components": n, "n_switches": n_switches, "layout": L, "hold": L.hold, "ret": L.ret,
            "territory_across_km": 1.0, "component_xy_km": np.zeros((n, 2)) if xy is None else np.asarray(xy, float),
            "switch_op_h": 0.25, "remote_op_h": 5 / 60, "refuse_h": 0.5, "patrol_speed_kmph": 12.0, "join_factor": 0.6}


def test_registry_has_baselines():
    assert {"random", "hold", "greedy-value", "travel-aware"} <= set(available_policies())
    with pytest.raises(ValueError, match="unknown method 'nope'"):
        make_policy("nope")


def test_greedy_prefers_value_per_hour():
    # A: 0.5 MW for 1 h travel + 4 h repair = 0.1 MW/h; B: 0.3 MW for 0.5 + 1.0 h = 0.2 MW/h
    rows = [dict(value_mw=0.5, travel_10h=0.1, est_repair_12h=4 / 12),
            dict(value_mw=0.3, travel_10h=0.05, est_repair_12h=1 / 12)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows), "crew_0") == 1


def test_greedy_weights_critical_loads():
    # equal times; A 0.3 MW non-critical vs B 0.2 MW critical: 0.2 * (1 + 2) = 0.6 > 0.3
    rows = [dict(value_mw=0.3, travel_10h=0.1, est_repair_12h=0.25),
            dict(value_mw=0.2, travel_10h=0.1, est_repair_12h=0.25, critical=1)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows), "crew_0") == 1


def test_greedy_respects_mask_and_holds():
    rows = [dict(value_mw=1.0, travel_10h=0.1, est_repair_12h=0.25), dict(value_mw=0.1, travel_10h=0.1, est_repair_12h=0.25)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows, mask=[0, 1, 1, 1]), "crew_0") == 1
    assert p.act(_obs(rows, mask=[0, 0, 1, 1]), "crew_0") == 2  # HOLD


def test_greedy_uses_blocked_load_when_no_single_repair_helps():
    rows = [dict(value_mw=0.0, blocked_mw=0.2, travel_10h=0.1, est_repair_12h=0.25),
            dict(value_mw=0.0, blocked_mw=1.0, travel_10h=0.1, est_repair_12h=0.25)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows), "crew_0") == 1


def test_greedy_ranks_a_zero_kw_breaker_zone_fault_by_what_it_blacks_out():
    """The 0.2 tie-break used the section's own load, ranking a fault in a 0 kW trunk section last; now
    the dark load the section feeds (3 MW) and the section's shared gain rank it first."""
    rows = [dict(value_mw=0.0, blocked_mw=0.4, section_gain_mw=0.0, travel_10h=0.1, est_repair_12h=0.5),
            dict(value_mw=0.0, blocked_mw=3.0, section_gain_mw=1.5, travel_10h=0.1, est_repair_12h=0.5)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows), "crew_0") == 1


def test_joining_is_worth_the_advance_it_brings():
    """A: a fresh 1 MW job, 4 h; B: the same job with a crew on it already (4 h left): joining brings it
    forward by 0.4 of 4 h for 0.6 of 4 h of this crew's time, worth (0.4 * 1) / 2.4 < 1 / 4."""
    from marl_restore.policies.heuristics import value_rate

    rows = [dict(value_mw=1.0, est_repair_12h=4 / 12), dict(value_mw=1.0, est_repair_12h=4 / 12, crews_on=0.5)]
    o = _obs(rows)["observation"]["component"]
    r = value_rate(o, critical_weight=0.0, blocked_weight=0.0, join_factor=0.6)
    assert r == pytest.approx([(1.0 + 1e-3) / 4.0, 0.4 * (1.0 + 1e-3) / 2.4])
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows), "crew_0") == 0


def test_each_crew_type_does_its_own_job():
    """A tree crew clears the tree blocking the most valuable rebuild; an assessor patrols (no rebuild)."""
    rows = [dict(value_mw=0.1, needs_clearing=1, travel_10h=0.1, est_repair_12h=0.5),
            dict(value_mw=0.9, needs_clearing=1, travel_10h=0.1, est_repair_12h=0.5)]
    p = make_policy("greedy-value")
    p.reset(_info(2))
    assert p.act(_obs(rows, kind="tree"), "crew_0") == 1
    assert p.act(_obs(rows, kind="tree", mask=[0, 0, 1, 1]), "crew_0") == 2  # nothing to clear: HOLD


def test_a_tree_crew_clears_a_fault_that_restores_nothing_yet():
    """A tree-blocked fault worth nothing on its own (another fault or a fuse still darkens its loads)
    is cleared rather than left: only after the clearing can a line crew repair it (0.6.4's defect:
    its score was 0, which counts as infeasible, so the tree crew held for the rest of the storm)."""
    rows = [dict(value_mw=0.0, needs_clearing=1, travel_10h=0.1, est_repair_12h=0.5)]
    p = make_policy("greedy-value")
    p.reset(_info(1))
    obs = _obs(rows, kind="tree")
    assert p.act(obs, "crew_0") == 0
    hours = 0.1 * TRAVEL_SCALE_H + CLEAR_ESTIMATE_H
    assert p._score_all(obs, "crew_0")[0] == pytest.approx(MIN_VALUE_MW / hours)
    critical = _obs([dict(rows[0], critical=1)], kind="tree")  # a critical load's is worth 1 + 2 times that
    assert p._score_all(critical, "crew_0")[0] == pytest.approx(3 * MIN_VALUE_MW / hours)


def test_travel_aware_penalises_long_drives():
    # A: 0.6 MW, 2 h drive + 1 h: greedy rate 0.2; B: 0.25 MW, 0.1 h + 1 h: rate 0.227 -> both pick B,
    # but with A at 1.2 h drive (rate 0.27) greedy picks A while travel-aware (exp(-1.2/0.5)) picks B.
    rows = [dict(value_mw=0.6, travel_10h=0.12, est_repair_12h=1 / 12),
            dict(value_mw=0.25, travel_10h=0.01, est_repair_12h=1 / 12)]
    g, t = make_policy("greedy-value"), make_policy("travel-aware")
    g.reset(_info(2))
    t.reset(_info(2))
    assert g.act(_obs(rows), "crew_0") == 0
    assert t.act(_obs(rows), "crew_0") == 1


def test_travel_aware_keeps_crews_in_their_area():
    # equal value and time; component 0 sits next to the other crew, component 1 next to me
    rows = [dict(value_mw=0.5, travel_10h=0.05, est_repair_12h=0.25), dict(value_mw=0.5, travel_10h=0.05, est_repair_12h=0.25)]
    info = _info(2, xy=[[0.0, 0.0], [1.0, 0.0]])
    t = make_policy("travel-aware")
    t.reset(info)
    obs = _obs(rows, crews=((0.9, 0.0, 1), (0.1, 0.0, 0)))
    assert t.act(obs, "crew_0") == 1


def test_switch_rate_by_hand():
    from marl_restore.policies.heuristics import switch_rate

    S = {n: i for i, n in enumerate(FEATURES["switch"])}
    sw = np.zeros((3, len(FEATURES["switch"])), np.float32)
    sw[:, S["travel_10h"]] = 0.025  # 15 min away, 15 min on site: 0.5 h
    sw[0, S["gain_mw"]], sw[0, S["gain_critical_mw"]] = 0.6, 0.1  # (0.6 + 2 * 0.1) / 0.5 = 1.6 MW/h
    sw[1, S["gain_mw"]], sw[1, S["gain_two_step_mw"]] = 0.0, 2.0  # 0.5 * 2.0 / 0.5 = 2.0 MW/h
    sw[2, S["gain_mw"]] = sw[2, S["gain_two_step_mw"]] = -0.4  # drops load: max(-0.4, 0.5 * -0.4) / 0.5
    r = switch_rate(sw, switch_op_h=0.25, critical_weight=2.0, lookahead_weight=0.5)
    assert r == pytest.approx([1.6, 2.0, -0.4])


def test_switch_greedy_prefers_the_faster_restoration():
    S = {n: i for i, n in enumerate(FEATURES["switch"])}
    # one repair: 1 MW after 0.5 h + 8 h = 0.118 MW/h; one switch: 0.3 MW after 0.5 h = 0.6 MW/h
    obs = _obs([dict(value_mw=1.0, travel_10h=0.05, est_repair_12h=8 / 12)], mask=[1, 1, 1, 1], n_switches=1)
    sw = obs["observation"]["switch"]
    sw[0, S["travel_10h"]], sw[0, S["gain_mw"]] = 0.025, 0.3
    info = _info(1, n_switches=1)
    p = make_policy("switch-greedy")
    p.reset(info)
    assert p.act(obs, "crew_0") == 1  # the switch
    sw[0, S["gain_mw"]] = sw[0, S["gain_two_step_mw"]] = -0.3  # now it would drop load: repair instead
    assert p.act(obs, "crew_0") == 0
    obs["action_mask"] = np.array([0, 1, 1, 1], np.int8)  # repair infeasible, switch useless: HOLD
    assert p.act(obs, "crew_0") == 2
