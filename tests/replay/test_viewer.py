"""The viewer's arrays reproduce ``replay --at``; crews follow the simulator's routes; bad input fails cleanly."""

import gzip
import json
import os
import re
import subprocess
import sys

import numpy as np
import pytest
from typer.testing import CliRunner

from marl_restore.cli import app
from marl_restore.envs import env as make_env
from marl_restore.policies import make_policy, run_episode
from marl_restore.grid import load_feeder
from marl_restore.replay import load_replay
from marl_restore.replay.recorder import RecordingEnv
from marl_restore.replay.viewer import ViewerError, build_viewer, write_viewer
from marl_restore.replay.viewer_data import (STATUSES, US_PER_H, crew_keyframes, energized_buses, replay_data,
                                             undelta)

runner = CliRunner()


def payload(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="viewer-data">(.*?)</script>', html, re.S)
    return json.loads(m.group(1))


def last_le(arr, x) -> int:
    return int(np.searchsorted(np.asarray(arr), x, side="right")) - 1


def shown_state(pane: dict, t_us: int) -> dict:
    """What viewer.js shows at ``t_us``: the last entry at or before it in each array."""
    kw = np.asarray(undelta(pane["st_kw"])) / 100
    share = kw[last_le(undelta(pane["st_t"]), t_us)] / pane["total_kw"]
    crews = {}
    for k, c in enumerate(pane["crews"]):
        j = last_le(undelta(c["iv_t"]), t_us)
        crews[f"crew_{k}"] = STATUSES[c["iv_s"][j]] if j >= 0 else "off"
    rep = sum(1 for _, _, tr in pane["damage"] if 0 <= tr <= t_us)
    known = sum(1 for _, tk, tr in pane["damage"] if not 0 <= tr <= t_us and 0 <= tk <= t_us)
    return {"share": share, "crews": crews, "counts": (known, len(pane["damage"]) - known - rep, rep)}


def sample_times(rep) -> list[float]:
    times = sorted(set(rep.events["t_h"]) | set(rep.decisions["t_h"]))
    mids = [round(0.5 * (a + b), 6) for a, b in zip(times[:-1], times[1:])]
    return times[::7] + mids[::11] + [0.0, float(rep.summary["hours"])]


def test_arrays_reproduce_replay_at(explained_replay, viewer_scenario):
    rep = load_replay(explained_replay)
    pane = replay_data(rep, load_feeder(viewer_scenario["feeder"]))
    times = sample_times(rep)
    assert len(times) > 50
    seen = set()
    for t in times:
        ref = rep.state_at(t)
        got = shown_state(pane, round(t * US_PER_H))
        assert got["share"] == pytest.approx(ref["energized_share"], abs=1e-6), t
        assert got["crews"] == ref["crews"], t
        assert got["counts"] == (len(ref["known_unrepaired"]), len(ref["unknown_unrepaired"]), len(ref["repaired"]))
        seen |= set(ref["crews"].values())
    assert {"travel", "repair", "idle"} <= seen  # the sample covers a working episode


def test_energization_rebuilt_from_the_log_matches_served_kw(explained_replay, viewer_scenario):
    rep = load_replay(explained_replay)
    times, bus_on, served_kw = energized_buses(rep, load_feeder(viewer_scenario["feeder"]))
    curve = rep.served_curve()
    np.testing.assert_allclose(times, curve["t_h"])
    np.testing.assert_allclose(served_kw, curve["served_kw"], atol=1e-6)
    assert len({row.tobytes() for row in bus_on}) > 3  # sections go dark and come back


def test_crews_follow_the_simulators_routes(tmp_path, viewer_scenario):
    """Every drive the simulator starts, sampled along its way, is where the viewer puts the crew."""
    fd = load_feeder(viewer_scenario["feeder"])
    e = make_env(viewer_scenario["feeder"], viewer_scenario["n_crews"], viewer_scenario["family"])
    sim = e.unwrapped.sim
    trips, idle = [], []  # (crew, Trip) in creation order; (crew, time) a crew stopped
    drive, become_idle = sim._drive, sim._become_idle

    def spy_drive(k, *args):
        drive(k, *args)
        trips.append((k, sim.trips[k]))

    def spy_idle(k, *args):
        idle.append((k, sim.t))
        become_idle(k, *args)

    sim._drive, sim._become_idle = spy_drive, spy_idle
    rec = RecordingEnv(e, tmp_path / "routes.jsonl", "greedy-value")
    run_episode(rec, make_policy("greedy-value"), options={"scenario_seed": viewer_scenario["seed"],
                                                           "family": viewer_scenario["family"]})
    frames = crew_keyframes(load_replay(rec.written[-1]), fd)
    n = 0
    for i, (k, trip) in enumerate(trips):
        t_end = trip.t_depart_h + trip.duration_h
        t_end = min([t_end] + [tr.t_depart_h for kk, tr in trips[i + 1:] if kk == k]
                    + [t for kk, t in idle if kk == k and t >= trip.t_depart_h])
        kt, kx, ky = (np.array([f[j] for f in frames[k]], float) for j in range(3))
        assert np.all(np.diff(kt) >= 0)
        for t in np.linspace(trip.t_depart_h, t_end, 7)[1:-1]:
            node, rem, _, j = trip.position(t)
            if j == 0 or rem <= 0:  # on an off-road leg: the simulator keeps no coordinates there
                continue
            prev = trip.nodes[j - 1]
            w = 1.0 - rem / (trip.eff_cum_km[j] - trip.eff_cum_km[j - 1])
            want = 1000.0 * (fd.roads.xy_km[prev] + w * (fd.roads.xy_km[node] - fd.roads.xy_km[prev]))
            tu = t * US_PER_H
            m = last_le(kt, tu)
            f = (tu - kt[m]) / (kt[m + 1] - kt[m])
            got = np.array([kx[m] + f * (kx[m + 1] - kx[m]), ky[m] + f * (ky[m + 1] - ky[m])])
            assert np.hypot(*(got - want)) < 3.0, (k, t)  # metres (coordinates are stored to the metre)
            n += 1
    assert len(trips) > 20 and n > 50


def test_html_is_one_offline_file(explained_replay):
    html = build_viewer([explained_replay])
    assert "<script src" not in html and "<link rel=\"stylesheet\"" not in html
    assert not re.search(r"(src|href)=[\"']?(https?:)?//", html)  # nothing fetched from a network
    data = payload(html)
    pane = data["panes"][0]
    assert data["feeder"]["name"] == "ieee123" and pane["label"] == "explained" and pane["n_crews"] == 4
    rep = load_replay(explained_replay)
    assert len(undelta(pane["decisions"]["t"])) == len(rep.decisions)
    first = rep.decisions.iloc[0]
    top = pane["decisions"]["top"][0]
    assert top[1] / 1e6 == pytest.approx(first["top_k"][0][1], abs=1e-6)
    assert len(html) < 600_000


def test_compare_same_scenario_and_refuse_others(explained_replay, other_replay, tmp_path):
    data = payload(build_viewer([explained_replay, other_replay]))
    assert [p["label"] for p in data["panes"]] == ["explained", "switch-greedy"]
    e = make_env("ieee13", 3, "hurricane")
    from marl_restore.replay import record_episode

    _, small = record_episode(e, make_policy("greedy-value"), tmp_path / "s.jsonl", "greedy-value",
                              options={"scenario_seed": 1, "family": "hurricane"})
    with pytest.raises(ViewerError, match="different scenarios"):
        build_viewer([explained_replay, small])
    r = runner.invoke(app, ["view", str(explained_replay), str(small), "--out", str(tmp_path / "x.html")])
    assert r.exit_code == 2 and "different scenarios" in r.output and not (tmp_path / "x.html").exists()


def test_view_command_writes_beside_the_replay(explained_replay, tmp_path):
    src = tmp_path / "ep.jsonl"
    src.write_bytes(explained_replay.read_bytes())
    r = runner.invoke(app, ["view", str(src)])
    assert r.exit_code == 0, r.output
    out = tmp_path / "ep.html"
    assert out.is_file() and "viewer written to" in r.output
    assert payload(out.read_text(encoding="utf-8"))["panes"][0]["file"] == "ep.jsonl"


def test_files_from_before_trips_were_recorded_still_view(explained_replay, tmp_path):
    lines = explained_replay.read_text().splitlines()
    head = json.loads(lines[0])
    for key in ("roads_closed_at_0", "crew_depots"):
        head.pop(key)
    body = [ln for ln in lines[1:] if json.loads(ln).get("event") != "trip"]
    old = tmp_path / "old.jsonl"
    old.write_text("\n".join([json.dumps(head)] + body) + "\n")
    pane = payload(build_viewer([old]))["panes"][0]
    assert pane["roads_closed0"] == [] and len(pane["crews"]) == 4
    assert any(len(c["kt"]) > 2 for c in pane["crews"])  # straight-line moves from the decisions


def _bad_files(src, tmp_path) -> dict:
    lines = src.read_text().splitlines()
    head = json.loads(lines[0])
    out = {}
    (tmp_path / "corrupt.jsonl").write_text("\n".join(lines[:4] + ["{oops"] + lines[5:]) + "\n")
    out["corrupt"] = (tmp_path / "corrupt.jsonl", "line 5: not valid JSON")
    (tmp_path / "latin1.jsonl").write_bytes("\n".join(lines[:3]).encode() + b'\n{"type": "event", "x": "\xe9"}\n')
    out["not utf-8"] = (tmp_path / "latin1.jsonl", "line 4: not UTF-8 text")
    (tmp_path / "ep.jsonl.gz").write_bytes(gzip.compress(src.read_bytes()))
    out["gzip"] = (tmp_path / "ep.jsonl.gz", "gzip")
    h2 = dict(head)
    h2.pop("component_names")
    (tmp_path / "nohead.jsonl").write_text("\n".join([json.dumps(h2)] + lines[1:]) + "\n")
    out["header field"] = (tmp_path / "nohead.jsonl", "lacks 'component_names'")
    body = [json.loads(ln) for ln in lines[1:]]
    i = next(i for i, r in enumerate(body) if r["type"] == "decision")
    body[i].pop("crew")
    (tmp_path / "nocrew.jsonl").write_text("\n".join([lines[0]] + [json.dumps(r) for r in body]) + "\n")
    out["decision field"] = (tmp_path / "nocrew.jsonl", "a string 'crew'")
    out["missing"] = (tmp_path / "nowhere.jsonl", "does not exist")
    return out


def test_bad_input_is_one_line_error_and_no_file(explained_replay, tmp_path):
    for what, (path, msg) in _bad_files(explained_replay, tmp_path).items():
        out = tmp_path / f"{path.stem}.html"
        r = runner.invoke(app, ["view", str(path), "--out", str(out)])
        assert r.exit_code == 2 and isinstance(r.exception, SystemExit), (what, r.output)
        assert msg in r.output and r.output.strip().startswith("error:"), (what, r.output)
        assert len(r.output.strip().splitlines()) == 1, (what, r.output)
        assert not out.exists()
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    for bad_out, msg in ((blocker / "sub" / "v.html", "cannot write"), (tmp_path, "it is a folder")):
        r = runner.invoke(app, ["view", str(explained_replay), "--out", str(bad_out)])
        assert r.exit_code == 2 and msg in r.output and "Traceback" not in r.output, r.output
    assert not list(tmp_path.glob(".*.tmp")) and not list(tmp_path.glob("*.html"))


def test_view_error_from_the_real_command_line(tmp_path):
    bad = tmp_path / "bad.jsonl"
    bad.write_bytes(b"\x1f\x8b\x08\x00garbage")
    p = subprocess.run([sys.executable, "-m", "marl_restore.cli", "view", str(bad)], capture_output=True, text=True,
                       env={**os.environ, "COLUMNS": "200"})
    assert p.returncode == 2
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error:") and "gzip" in lines[0], p.stderr
    assert "Traceback" not in p.stderr + p.stdout and not (tmp_path / "bad.html").exists()


def test_write_viewer_is_atomic(explained_replay, tmp_path, monkeypatch):
    out = tmp_path / "v.html"
    out.write_text("previous")
    import marl_restore.replay.viewer as viewer

    monkeypatch.setattr(viewer, "build_viewer", lambda *a, **k: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        write_viewer([explained_replay], out)
    assert out.read_text() == "previous" and not list(tmp_path.glob(".*.tmp"))


def test_eval_html_writes_a_viewer_beside_each_replay(tmp_path):
    rec = tmp_path / "rec"
    r = runner.invoke(app, ["eval", "--feeder", "ieee13", "--crews", "3", "--methods", "greedy-value", "--scenarios",
                            "2", "--workers", "1", "--horizon-h", "48", "--out", str(tmp_path / "ev"),
                            "--record-dir", str(rec), "--html"])
    assert r.exit_code == 0, r.output
    replays = sorted(rec.glob("*.jsonl"))
    assert len(replays) == 2 and all(p.with_suffix(".html").is_file() for p in replays)
    r = runner.invoke(app, ["eval", "--html", "--scenarios", "1"])
    assert r.exit_code == 2 and "--record-dir" in r.output


def test_view_is_listed_and_documented():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0 and "view" in r.output
    r = runner.invoke(app, ["view", "--help"])
    assert r.exit_code == 0 and "--out" in r.output and "compare" in r.output
