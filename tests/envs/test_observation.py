"""envs.observation: every column of every block holds what ``COLUMNS`` names, recomputed from the simulator.

A hand feeder with two switches (sections {S}, {A}, {B, C}, {D})::

    S -L1(breaker)- A -SW1- B -L2- C
    S -L3(recloser)- D -TIE(open)- C

Two crews mid-episode: crew 0 is repairing the pole of L1, crew 1 has just opened SW1. A road closure
cuts off D's service transformer; the C transformer is damaged but not yet reported.
"""

from __future__ import annotations

import pickle
from dataclasses import replace

import numpy as np
import pytest

from marl_restore.envs import COLUMNS, FEATURES, SHIFT_SCALE_H, TRAVEL_SCALE_H, UNREACHABLE_TRAVEL, Columns
from marl_restore.envs import observation as obsmod
from marl_restore.envs.observation import ObservationBuilder
from marl_restore.grid import CLASS_NAMES, load_feeder
from marl_restore.hazards import handbuilt_scenario
from marl_restore.sim import CrewStatus, SimConfig, Simulator
from marl_restore.sim.fleet import TYPE_NAMES

FILES = {
    "buses.csv": "bus,x,y,base_kv_ll,n_phases,is_source\nS,0,0,4.16,3,true\nA,1,0,4.16,3,false\n"
                 "B,2,0,4.16,3,false\nC,2,1,4.16,3,false\nD,0,1,4.16,3,false\n",
    "lines.csv": "name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                 "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n"
                 "L1,S,A,3,0.075,km,,false,false,0.3,0.4\nSW1,A,B,3,0,none,,true,false,,\n"
                 "L2,B,C,3,0.15,km,,false,false,0.3,0.4\nL3,S,D,3,0.075,km,,false,false,0.3,0.4\n"
                 "TIE,D,C,3,0,none,,true,true,,\n",
    "branches.csv": "element,element_type,from_bus,to_bus,phases,normally_open\n"
                    "Line.L1,line,S,A,3,false\nLine.SW1,switch,A,B,3,false\nLine.L2,line,B,C,3,false\n"
                    "Line.L3,line,S,D,3,false\nLine.TIE,switch,D,C,3,true\n",
    "loads.csv": "name,bus,kw,kvar\nLA,A,100,10\nLB,B,150,15\nLC,C,250,25\nLD,D,50,5\n",
    "critical_loads.csv": "load,facility\nLB,clinic\n",
    "protection.csv": "device,branch,kind\nBRK,L1,breaker\nR3,L3,recloser\n",
    "depots.csv": "name,x_km,y_km\nD1,0,0\nD2,2,1\n",
    "settings.csv": "key,value\nterritory_across_km,4\n",
}
NAMES = ("pole:L1:1", "pole:L2:1", "pole:L2:2", "pole:L3:1", "xfmr:A", "xfmr:B", "xfmr:C", "xfmr:D", "switch:SW1",
         "switch:TIE")
K = 2


@pytest.fixture(scope="module")
def feeder(tmp_path_factory):
    d = tmp_path_factory.mktemp("obs5")
    for name, text in FILES.items():
        (d / name).write_text(text)
    f = load_feeder(d)
    assert f.components.names == NAMES
    return f


@pytest.fixture(scope="module")
def sim(feeder):
    """Crew 0 repairs pole:L1:1 (3 h); crew 1 opens SW1; observed when crew 1 is due again."""
    r = feeder.roads
    comp = feeder.components.names.index
    node_d = int(r.component_node[comp("xfmr:D")])
    cut = {int(e): (0.0, np.inf) for e in np.flatnonzero((r.edges == node_d).any(axis=1))}
    sc = handbuilt_scenario(feeder, {"pole:L1:1": 3.0, "xfmr:C": 2.0, "xfmr:D": 1.0}, confirm={"xfmr:C": 30.0},
                            estimate_h=1.5, closures=cut, rho0=1.4, horizon_h=48.0)
    sc = replace(sc, clock_h0=20.5)
    s = Simulator(feeder, SimConfig.preset("paper", n_crews=K, break_h=0.0, horizon_h=48.0))
    s.reset(sc)
    assert s.due_crews() == [0, 1]
    s.apply(0, comp("pole:L1:1"))
    s.apply(1, s.layout.switch_action(0))
    s.advance()
    assert s.due_crews() == [1] and s.status[0] in (CrewStatus.TRAVEL, CrewStatus.REPAIR) and s.t > 0
    assert not s.net.switch_closed[0]
    return s


def _col(block, name):
    return COLUMNS[block].index[name]


def _expect_blocks(sim, k):
    """Every feature of every block, recomputed from the simulator without the builder."""
    f, net, sc = sim.feeder, sim.net, sim.scenario
    comps, roads, topo = f.components, f.roads, f.topology
    across = f.settings.territory_across_km
    t_comp = sim.component_travel_h(k)
    reach = np.isfinite(t_comp)
    bus_on, served = net.state()
    crit_sec = {int(topo.bus_section[f.bus_index[ld.bus]]) for ld in f.loads if ld.critical}
    nodes = np.array([sim.origin(j)[0] for j in range(sim.K)])
    due = sim.due_crews()
    busy = [s for s in CrewStatus if s not in (CrewStatus.IDLE, CrewStatus.OFF, CrewStatus.BREAK)]
    work = sim.work
    claims = [list(c) for c in work.repair_claims]
    started = ~np.isnan(work.repair_left_h) & net.damaged
    t_p = sim.section_travel_h(k)
    clock = (sc.clock_h0 + sim.t) % 24.0
    t_sw = np.where(sim.switch_remote, 0.0, t_comp[sim.switch_comp])
    e = {
        "bus": {"energized": bus_on, "load_mw": f.bus_load_kw / 1000.0, "critical": f.bus_critical,
                "source": np.array([b.is_source for b in f.buses])},
        "component": {
            "known_damaged": net.known, "est_repair_12h": sc.repair_estimate_h[comps.cls] / 12.0,
            "travel_10h": np.where(reach, t_comp / 10.0, 10.0), "reachable": reach,
            "value_mw": net.marginal_value_kw() / 1000.0,
            "critical": np.array([(int(topo.comp_section[c]) in crit_sec) if topo.comp_section[c] >= 0
                                  else bool(f.bus_critical[comps.bus[c]]) for c in range(comps.n)]),
            "claimed_other": np.array([any(j != k for j in c) for c in claims]),
            "claimed_self": np.array([k in c for c in claims]),
            "blocked_mw": net.blocked_kw() / 1000.0, "section_gain_mw": net.section_gain_kw() / 1000.0,
            "needs_clearing": net.known & (work.clear_left_h > 0),
            "crews_on": np.array([len(c) for c in work.repair_crews]) / sim.config.max_crews_per_job,
            "work_known": started,
            "work_left_12h": np.where(started, np.nan_to_num(work.repair_left_h), sc.repair_estimate_h[comps.cls]) / 12,
            **{f"cls_{n}": comps.cls == i for i, n in enumerate(CLASS_NAMES)},
            "section_gain_restored_mw": net.section_gain_restored_kw() / 1000.0},
        "road": {"x": roads.xy_km[:, 0] / across, "y": roads.xy_km[:, 1] / across,
                 "crews": np.bincount(nodes, minlength=roads.n_nodes) / sim.K},
        "road_edge": {"open": sim.router.open, "length_km": roads.length_km, "arterial": roads.road_class == 0,
                      "clearable": sim.road_clearable & ~sim.router.open, "claimed": ~work.free("clear_road")},
        "switch": {"closed": net.switch_closed, "operable": net.switch_toggle_feasible(),
                   "claimed": ~work.free("switch"), "travel_10h": np.where(np.isfinite(t_sw), t_sw / 10.0, 10.0),
                   "gain_mw": net.switch_gain_kw()[:, 0] / 1000.0,
                   "gain_critical_mw": net.switch_gain_kw()[:, 1] / 1000.0,
                   "gain_two_step_mw": net.switch_gain_kw()[:, 2] / 1000.0, "remote": sim.switch_remote,
                   "gain_restored_mw": net.switch_restored_gain_kw() / 1000.0},
        "fuse": {"blown": net.blown, "refusable": net.fuse_refusable(), "claimed": ~work.free("refuse"),
                 "travel_10h": sim.fuse_travel_h(k) / 10.0, "gain_mw": net.fuse_gain_kw()[:, 0] / 1000.0,
                 "gain_critical_mw": net.fuse_gain_kw()[:, 1] / 1000.0},
        "section": {"energized": net.sections_on(), "expected_energized": net.expected_on(),
                    "known_damage": np.bincount(topo.comp_section[net.known & (topo.comp_section >= 0)],
                                                minlength=topo.n_sections) / comps.n,
                    "patrolled": sim.patrolled, "length_km": topo.section_length_km,
                    "load_mw": topo.section_load_kw / 1000.0,
                    "travel_10h": np.where(np.isfinite(t_p), t_p / 10.0, 10.0), "claimed": ~work.free("patrol")},
        "crew": {"x": roads.xy_km[nodes, 0] / across, "y": roads.xy_km[nodes, 1] / across,
                 **{f"status_{s.name.lower()}": sim.status == s for s in CrewStatus},
                 **{f"skill_{n}": sim.skills[:, i] for i, n in enumerate(CLASS_NAMES)},
                 **{f"type_{n}": sim.fleet.type_index == i for i, n in enumerate(TYPE_NAMES)},
                 "arrived": sim.fleet.arrival_h <= sim.t,
                 "remaining_shift_12h": np.array([sim.remaining_shift_h(j) for j in range(sim.K)]) / 12.0,
                 "on_shift": sim.on_shift, "self": np.arange(sim.K) == k,
                 "task_left_12h": np.where(np.isin(sim.status, busy), sim.task_end_h - sim.t, 0.0) / 12.0,
                 "due": np.isin(np.arange(sim.K), due)},
        "global": {"t_frac": sim.t / 48.0, "unserved_share": 1.0 - net.served_kw / 550.0,
                   "unserved_mw": (550.0 - net.served_kw) / 1000.0,
                   "crit_out_share": float(np.sum(topo.load_critical & ~served)) / 1.0,
                   "known_damage_share": net.known.sum() / comps.n,
                   "tickets_share": float(np.sum(sc.damaged & (sc.confirm_h <= sim.t))) / comps.n,
                   "rho": float(sc.rho(sim.t)), "clock_sin": np.sin(2 * np.pi * clock / 24),
                   "clock_cos": np.cos(2 * np.pi * clock / 24), "daylight": float(7 <= clock < 19),
                   "due_share": len(due) / sim.K, "on_shift_share": sim.on_shift.sum() / sim.K},
    }
    return e, nodes


@pytest.mark.parametrize("k", [0, 1])
def test_every_column_of_every_block(sim, k):
    obs = ObservationBuilder(sim).observe(k)
    o = obs["observation"]
    expected, nodes = _expect_blocks(sim, k)
    assert set(o) == set(FEATURES) | {"crew_node"}
    for block, cols in expected.items():
        assert set(cols) == set(FEATURES[block]), f"{block}: the test must cover every feature"
        arr = o[block]
        assert arr.dtype == np.float32 and arr.shape[-1] == len(FEATURES[block])
        for name, value in cols.items():
            got = arr[..., _col(block, name)]
            np.testing.assert_allclose(got, np.asarray(value, float), rtol=1e-5, atol=1e-6,
                                       err_msg=f"{block}.{name}")
    np.testing.assert_array_equal(o["crew_node"], nodes.astype(np.float32))
    np.testing.assert_array_equal(obs["action_mask"], sim.mask(k))


def test_the_scene_exercises_the_features(sim, feeder):
    """The hand scene makes the columns informative (not all zeros), so the test above can fail."""
    o = ObservationBuilder(sim).observe(1)["observation"]
    comp, sw, crew = o["component"], o["switch"], o["crew"]
    i = feeder.components.names.index
    assert comp[i("xfmr:D"), _col("component", "reachable")] == 0
    assert comp[i("xfmr:D"), _col("component", "travel_10h")] == UNREACHABLE_TRAVEL
    assert comp[i("xfmr:C"), _col("component", "known_damaged")] == 0        # not reported yet
    assert comp[i("pole:L1:1"), _col("component", "claimed_other")] == 1
    assert comp[:, _col("component", "critical")].tolist() == [0, 1, 1, 0, 0, 1, 0, 0, 1, 1]
    assert sw[:, _col("switch", "closed")].tolist() == [0, 0]
    assert crew[0, _col("crew", "task_left_12h")] > 0 and crew[1, _col("crew", "due")] == 1
    assert o["global"][_col("global", "rho")] == pytest.approx(1.4 - 0.4 * sim.t / 96.0, rel=1e-6)


def test_scale_constants_are_the_single_source(sim, monkeypatch):
    assert (TRAVEL_SCALE_H, SHIFT_SCALE_H, UNREACHABLE_TRAVEL) == (10.0, 12.0, 10.0)
    base = ObservationBuilder(sim).observe(1)["observation"]
    monkeypatch.setattr(obsmod, "TRAVEL_SCALE_H", 5.0)
    monkeypatch.setattr(obsmod, "SHIFT_SCALE_H", 6.0)
    scaled = ObservationBuilder(sim).observe(1)["observation"]
    reach = base["component"][:, _col("component", "reachable")] == 1
    for block, name, factor in [("component", "travel_10h", 2.0), ("switch", "travel_10h", 2.0),
                                ("component", "est_repair_12h", 2.0), ("crew", "remaining_shift_12h", 2.0),
                                ("crew", "task_left_12h", 2.0)]:
        a, b = base[block][..., _col(block, name)], scaled[block][..., _col(block, name)]
        if block == "component" and name == "travel_10h":
            a, b = a[reach], b[reach]
        np.testing.assert_allclose(b, factor * a, rtol=1e-6, err_msg=f"{block}.{name}")
        assert np.abs(a).max() > 0, f"{block}.{name} is zero in the scene"


def test_static_graph_edges(sim, feeder):
    g = ObservationBuilder(sim).graph_edges()
    assert set(g) == {("bus", "feeder", "bus"), ("component", "on", "bus"), ("component", "at", "road"),
                      ("road", "segment", "road"), ("switch", "is", "component"), ("fuse", "is", "component"),
                      ("section", "at", "bus"), ("section", "is", "component")}
    assert g[("fuse", "is", "component")].shape == (2, 0)  # this feeder has no fuse
    # the component standing for each section: its first (-1 for a section without any)
    first = g[("section", "is", "component")]
    topo = feeder.topology
    for p, c in first.T.tolist():
        in_p = np.flatnonzero(topo.comp_section == p)
        assert c == (int(in_p[0]) if len(in_p) else -1)
    heads = g[("section", "at", "bus")]
    assert {feeder.buses[b].name for b in heads[1]} == {"S", "A", "B", "D"}  # the bus nearest the source of each
    assert all(a.dtype == np.int64 and a.shape[0] == 2 for a in g.values())
    bus = lambda n: feeder.bus_index[n]  # noqa: E731
    bb = {tuple(e) for e in g[("bus", "feeder", "bus")].T.tolist()}
    pairs = [("S", "A"), ("A", "B"), ("B", "C"), ("S", "D"), ("D", "C")]
    assert bb == {(bus(a), bus(b)) for a, b in pairs} | {(bus(b), bus(a)) for a, b in pairs}
    on = {}
    for c, b in g[("component", "on", "bus")].T.tolist():
        on.setdefault(feeder.components.names[c], set()).add(feeder.buses[b].name)
    assert on == {"pole:L1:1": {"S", "A"}, "pole:L2:1": {"B", "C"}, "pole:L2:2": {"B", "C"}, "pole:L3:1": {"S", "D"},
                  "xfmr:A": {"A"}, "xfmr:B": {"B"}, "xfmr:C": {"C"}, "xfmr:D": {"D"}, "switch:SW1": {"A", "B"},
                  "switch:TIE": {"D", "C"}}
    np.testing.assert_array_equal(g[("component", "at", "road")],
                                  np.stack([np.arange(len(NAMES)), feeder.roads.component_node]))
    e = feeder.roads.edges.T
    np.testing.assert_array_equal(g[("road", "segment", "road")], np.concatenate([e, e[::-1]], axis=1))
    assert g[("switch", "is", "component")].tolist() == [[0, 1], [8, 9]]


def test_state_vector_size_and_privileged_content(sim, feeder):
    b = ObservationBuilder(sim)
    n_c = len(NAMES)
    nk = len(FEATURES["crew"])
    size = feeder.n_buses * 4 + n_c * 4 + K * nk + 2 * 2 + 0 + len(FEATURES["global"])
    assert nk == 2 + len(CrewStatus) + len(CLASS_NAMES) + len(TYPE_NAMES) + 6 == 28
    assert b.state_size() == size == 5 * 4 + 40 + 2 * 28 + 4 + 0 + 12
    st = b.state()
    assert st.shape == (size,) and st.dtype == np.float32
    obs = b.observe(1)["observation"]
    o = 0
    np.testing.assert_allclose(st[o:o + 20].reshape(5, 4), obs["bus"])
    o += 20
    comp = st[o:o + 4 * n_c].reshape(n_c, 4)
    net, sc = sim.net, sim.scenario
    np.testing.assert_array_equal(comp[:, 0], net.damaged)            # true damage, the unreported C transformer too
    np.testing.assert_array_equal(comp[:, 1], net.known)
    np.testing.assert_allclose(comp[:, 2], np.where(net.damaged, np.nan_to_num(sc.repair_h) / 12.0, 0.0), rtol=1e-6)
    np.testing.assert_allclose(comp[:, 3], net.marginal_value_kw() / 1000.0, rtol=1e-6)
    assert comp[NAMES.index("xfmr:C"), 0] == 1 and comp[NAMES.index("xfmr:C"), 1] == 0
    o += 4 * n_c
    crew = st[o:o + K * nk].reshape(K, nk)
    assert crew[:, _col("crew", "self")].tolist() == [0, 0]             # the critic is nobody
    np.testing.assert_allclose(np.delete(crew, _col("crew", "self"), 1),
                               np.delete(obs["crew"], _col("crew", "self"), 1))
    o += K * nk
    assert st[o:o + 4].tolist() == [0.0, 0.0, 0.0, 0.0]               # both switches open, none claimed
    np.testing.assert_allclose(st[o + 4:], obs["global"])  # (no fuse: no blown flags between)


def test_spaces_match_the_blocks(sim):
    b = ObservationBuilder(sim)
    space = b.observation_space(sim.layout.n_actions)
    obs = b.observe(0)
    assert space.contains(obs)
    for block, names in FEATURES.items():
        assert b.shapes[block][-1] == len(names) == len(COLUMNS[block])


# ------------------------------------------------------------------------------------ Columns
def test_columns_by_name_and_groups():
    c = COLUMNS["component"]
    assert c.known_damaged == 0 and c.value_mw == FEATURES["component"].index("value_mw")
    sl = c.prefix("cls_")
    assert [FEATURES["component"][i] for i in range(sl.start, sl.stop)] == [f"cls_{n}" for n in CLASS_NAMES]
    st = COLUMNS["crew"].prefix("status_")
    assert st.stop - st.start == len(CrewStatus)
    with pytest.raises(AttributeError, match="no observation feature 'nope'"):
        c.nope
    with pytest.raises(KeyError):
        c.prefix("zzz")
    odd = Columns(("a_1", "b", "a_2"))
    with pytest.raises(KeyError, match="contiguous"):
        odd.prefix("a_")
    back = pickle.loads(pickle.dumps(c))
    assert back.names == c.names and back.blocked_mw == c.blocked_mw and len(back) == len(c)
    for block, names in FEATURES.items():
        assert len(set(names)) == len(names), f"duplicate feature in {block}"
