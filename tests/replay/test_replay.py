"""Recording round-trips, replays rebuild the live metrics, bad files are reported by line."""

import json

import numpy as np
import pytest

from marl_restore.envs import env as make_env
from marl_restore.policies import make_policy
from marl_restore.grid import load_feeder
from marl_restore.replay import ReplayFormatError, load_replay, read_episode, write_episode
from marl_restore.replay.recorder import RecordingEnv, record_episode


@pytest.fixture(scope="module")
def recorded(tmp_path_factory):
    out = tmp_path_factory.mktemp("rep")
    e = make_env("ieee123", 6, "combined")
    metrics, path = record_episode(e, make_policy("greedy-value"), out, "greedy-value",
                                   options={"scenario_seed": 2, "family": "combined"})
    return metrics, path


def test_round_trip(tmp_path):
    header = {"feeder": "x"}
    recs = [{"type": "event", "t_h": 0.0, "event": "ticket", "component": 3},
            {"type": "decision", "t_h": 0.5, "crew": "crew_0", "action": 1, "value": float("nan")}]
    p = write_episode(tmp_path / "a.jsonl", header, recs, {"ens_mwh": 1.5})
    h, r, s = read_episode(p)
    assert h["feeder"] == "x" and h["version"] == 1 and s["ens_mwh"] == 1.5
    assert r[0] == recs[0] and r[1]["value"] is None  # non-finite floats become null
    assert not list(tmp_path.glob(".*tmp"))  # no temp file left behind


def test_recorded_episode_loads_and_rebuilds_metrics(recorded):
    metrics, path = recorded
    rep = load_replay(path)
    assert rep.header["feeder"] == "ieee123" and rep.header["scenario_seed"] == 2
    assert len(rep.decisions) == metrics["decisions"]
    rebuilt = rep.rebuild_metrics()
    # event times are written to 1e-6 h: each state interval may be off by that much, at most the
    # whole feeder unserved
    n_states = int((rep.events["event"] == "state").sum())
    tol = n_states * 1e-6 * sum(ld.kw for ld in load_feeder("ieee123").loads) / 1000.0
    assert rebuilt["ens_mwh"] == pytest.approx(metrics["ens_mwh"], abs=tol)
    assert rebuilt["crit_t95_min"] == pytest.approx(metrics["crit_t95_min"], abs=60 * 1e-6)
    assert metrics["crit_out_h"] > 1.0
    assert rebuilt["crit_out_h"] == pytest.approx(metrics["crit_out_h"], abs=n_states * 1e-6 * len(rep.header["critical_loads"]))
    assert rebuilt["travel_km"] == pytest.approx(metrics["travel_km"], rel=1e-9)
    assert rebuilt["replans"] == metrics["replans"] and rebuilt["repairs"] == metrics["repairs"]


def test_critical_load_hours_match_the_state_log(tmp_path):
    # the simulator's critical load-hours (the reward's crit_out term) against the recorded states: the
    # number of critical loads not served in each state record times the time to the next record
    e = make_env("ieee13", 3, "combined")
    metrics, path = record_episode(e, make_policy("greedy-value"), tmp_path, "greedy-value",
                                   options={"scenario_seed": 0, "family": "combined"})
    rep = load_replay(path)
    st = rep.events[rep.events["event"] == "state"].reset_index(drop=True)
    times = list(st["t_h"]) + [float(rep.summary["hours"])]
    by_log = sum(sum(not s for s in st["critical_served"].iloc[i]) * (times[i + 1] - times[i]) for i in range(len(st)))
    live = e.unwrapped.sim.metrics.crit_out_h
    assert live > 1.0
    assert live == pytest.approx(by_log, abs=len(st) * 1e-6 * len(st["critical_served"].iloc[0]))


def test_decision_records_hold_the_details(recorded):
    _, path = recorded
    rep = load_replay(path)
    d = rep.decisions
    rep_rows = d[d["kind"] == "repair"]
    assert len(rep_rows) > 0
    row = rep_rows.iloc[0]
    for col in ("t_h", "crew", "x_km", "status", "remaining_shift_h", "n_feasible", "meaning", "component", "cls",
                "eta_h", "expected_repair_h", "marginal_value_kw", "reward_since_last", "greedy_action"):
        assert col in d.columns, col
    assert row["eta_h"] >= row["t_h"]
    assert d["agrees_with_greedy"].all()  # the recorded policy *is* greedy-value


def test_views(recorded, tmp_path):
    _, path = recorded
    rep = load_replay(path)
    assert set(rep.agent("crew_3")["crew"]) <= {"crew_3"}
    st = rep.state_at(10.0)
    assert 0.0 <= st["energized_share"] <= 1.0 and set(st["crews"]) == {f"crew_{k}" for k in range(6)}
    st0 = rep.state_at(0.0)
    assert len(st0["known_unrepaired"]) + len(st0["unknown_unrepaired"]) == len(rep.header["damaged"])
    png = rep.plot(tmp_path / "g.png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_explainer_adds_top_k_and_value(tmp_path):
    class Explained:
        name = "explained"

        def reset(self, info, seed=None):
            self.hold = info["hold"]

        def act(self, obs, agent):
            return int(np.flatnonzero(obs["action_mask"])[0])

        def explain(self, obs, agent):
            m = obs["action_mask"].astype(float)
            return {"probs": m / m.sum(), "value": -3.25}

    e = make_env("ieee13", 3, "hurricane")
    _, path = record_episode(e, Explained(), tmp_path / "x.jsonl", "explained", options={"scenario_seed": 0})
    d = load_replay(path).decisions
    assert (d["value"] == -3.25).all() and all(len(t) >= 1 for t in d["top_k"])


def test_corrupt_and_truncated_files(recorded, tmp_path):
    _, path = recorded
    lines = path.read_text().splitlines()
    bad = tmp_path / "bad.jsonl"
    bad.write_text("\n".join(lines[:5] + ["{not json"] + lines[6:]) + "\n")
    with pytest.raises(ReplayFormatError, match=r"line 6: not valid JSON"):
        load_replay(bad)
    trunc = tmp_path / "trunc.jsonl"
    trunc.write_text("\n".join(lines[:-1]) + "\n")
    with pytest.raises(ReplayFormatError, match="truncated"):
        load_replay(trunc)
    other = tmp_path / "v.jsonl"
    head = json.loads(lines[0])
    head["version"] = 99
    other.write_text("\n".join([json.dumps(head)] + lines[1:]) + "\n")
    with pytest.raises(ReplayFormatError, match="line 1: format version 99"):
        load_replay(other)
    with pytest.raises(FileNotFoundError):
        load_replay(tmp_path / "missing.jsonl")


def test_recording_env_is_transparent():
    """Wrapping must not change the episode."""
    e1, e2 = make_env("ieee13", 3, "flood"), RecordingEnv(make_env("ieee13", 3, "flood"), "/tmp/unused_dir", "x")
    from marl_restore.policies import run_episode

    m1 = run_episode(e1, make_policy("greedy-value"), options={"scenario_seed": 4, "family": "flood"})
    m2 = run_episode(e2, make_policy("greedy-value"), options={"scenario_seed": 4, "family": "flood"})
    for k in ("ens_mwh", "travel_km", "decisions", "crit_t95_min"):
        assert m1[k] == m2[k]
