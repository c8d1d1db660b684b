"""Batch evaluation: determinism, shared scenarios, family shares, parallel = serial, validation, output."""

import json
from dataclasses import replace

import pandas as pd
import pytest

from marl_restore.envs.config import MIXED_FAMILIES
from marl_restore.eval import (KEY_COLUMNS, METRIC_COLUMNS, EvalConfig, deterministic_columns, evaluate, save_results,
                               scenario_list)

TINY = EvalConfig(feeder="ieee13", n_crews=3, methods=("random", "hold"), family="mixed", n_scenarios=4,
                  split="test", workers=1, horizon_h=48.0)


@pytest.fixture(scope="module")
def tiny_df():
    return evaluate(TINY, progress=False)


def _det(df):
    return df[deterministic_columns(df)]


def test_columns_and_order(tiny_df):
    assert list(tiny_df.columns) == list(KEY_COLUMNS) + list(METRIC_COLUMNS)
    assert len(tiny_df) == 8
    assert list(tiny_df["method"]) == ["random"] * 4 + ["hold"] * 4
    assert list(tiny_df["scenario"]) == [0, 1, 2, 3] * 2
    assert (tiny_df["feeder"] == "ieee13").all() and (tiny_df["n_crews"] == 3).all()
    hold = tiny_df[tiny_df.method == "hold"]
    assert (hold["travel_km"] == 0).all() and (hold["repairs"] == 0).all()


def test_same_config_same_results(tiny_df):
    again = evaluate(TINY, progress=False)
    pd.testing.assert_frame_equal(_det(tiny_df), _det(again))


def test_same_scenarios_across_methods(tiny_df):
    per = {m: g[["seed", "family", "fingerprint"]].reset_index(drop=True) for m, g in tiny_df.groupby("method")}
    pd.testing.assert_frame_equal(per["random"], per["hold"])
    assert per["random"]["fingerprint"].nunique() == 4
    assert list(zip(per["hold"]["seed"], per["hold"]["family"])) == scenario_list(TINY)


def test_mixed_family_shares():
    cfg = replace(TINY, n_scenarios=300)
    sc = scenario_list(cfg)
    assert len(sc) == 300 and len({s for s, _ in sc}) == 300
    assert sc[0] == (2_000_000, "hurricane")
    counts = pd.Series([f for _, f in sc]).value_counts()
    assert set(counts.index) == set(MIXED_FAMILIES) and (counts == 75).all()
    assert scenario_list(cfg) == sc  # deterministic
    assert {f for _, f in scenario_list(replace(TINY, family="flood"))} == {"flood"}
    assert scenario_list(replace(TINY, seed_offset=2))[0][0] == 2_000_002


def test_workers_2_matches_workers_1(tiny_df):
    cfg = replace(TINY, n_scenarios=2, workers=2)
    par = evaluate(cfg, progress=False)
    ser = tiny_df[tiny_df.scenario < 2].reset_index(drop=True)
    pd.testing.assert_frame_equal(_det(par), _det(ser))


@pytest.mark.parametrize("change, field, text", [
    (dict(methods=("random", "nope")), "methods", "available"),
    (dict(methods=()), "methods", "at least one"),
    (dict(split="dev"), "split", "test"),
    (dict(n_scenarios=0), "n_scenarios", "[1, "),
    (dict(n_scenarios=20_000), "n_scenarios", "holds"),
    (dict(family="tornado"), "family", "mixed"),
    (dict(n_crews=0), "n_crews", "[1, "),
    (dict(workers=0), "workers", ">= 1"),
    (dict(horizon_h=-1.0), "horizon_h", "> 0"),
    (dict(feeder="no_such_feeder"), "feeder", "ieee13"),
])
def test_bad_inputs(change, field, text):
    cfg = replace(TINY, **change)
    with pytest.raises(ValueError, match=field) as exc:
        cfg.validate()
    assert text in str(exc.value)
    with pytest.raises(ValueError, match=field):
        evaluate(cfg, progress=False)


def test_unknown_method_lists_available():
    with pytest.raises(ValueError, match="hold") as exc:
        replace(TINY, methods=("nope",)).validate()
    assert "random" in str(exc.value) and "'nope'" in str(exc.value)


def test_save_results(tiny_df, tmp_path):
    paths = save_results(tiny_df, TINY, tmp_path / "out")
    for key in ("results", "run", "summary_md", "by_family_md", "tables_txt", "tables_md", "box_plots",
                "paired_csv"):
        assert paths[key].is_file() and paths[key].stat().st_size > 0, key
    back = pd.read_csv(paths["results"])
    assert len(back) == len(tiny_df) and list(back.columns) == list(tiny_df.columns)
    run = json.loads(paths["run"].read_text())
    assert run["config"]["methods"] == ["random", "hold"] and run["config"]["n_scenarios"] == 4
    assert [(s["seed"], s["family"]) for s in run["scenarios"]] == scenario_list(TINY)
    assert "marl_restore_version" in run and "argv" in run and "timestamp" in run
    assert paths["box_plots"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "ENS (MWh)" in paths["tables_txt"].read_text()


def test_record_dir_writes_one_replay_per_episode(tmp_path):
    from marl_restore.replay import load_replay

    cfg = replace(TINY, methods=("greedy-value",), n_scenarios=2, record_dir=str(tmp_path / "rec"))
    df = evaluate(cfg, progress=False)
    files = sorted((tmp_path / "rec").glob("*.jsonl"))
    assert len(files) == 2
    for f in files:
        rep = load_replay(f)
        row = df[df["seed"] == rep.header["scenario_seed"]].iloc[0]
        assert rep.summary["ens_mwh"] == pytest.approx(row["ens_mwh"])
        assert rep.header["fingerprint"] == row["fingerprint"]


def test_interrupted_run_resumes_to_the_same_frame(tiny_df, tmp_path, monkeypatch):
    """Rows stream to the partial file; --resume runs only what is missing and gives the uninterrupted frame."""
    from marl_restore.eval import runner

    partial = tmp_path / "out" / "results.partial.jsonl"
    calls = {"n": 0}
    real = runner._run_chunk

    def flaky(*a):
        calls["n"] += 1
        if calls["n"] == 4:
            raise KeyboardInterrupt
        return real(*a)

    monkeypatch.setattr(runner, "_run_chunk", flaky)
    with pytest.raises(KeyboardInterrupt):
        evaluate(TINY, progress=False, partial=partial)
    assert len(partial.read_text().splitlines()) == 1 + 3  # the config line and three finished rows
    calls["n"] = -100
    done = evaluate(TINY, progress=False, partial=partial, resume=True)
    assert calls["n"] == -100 + len(tiny_df) - 3  # only the missing pairs ran
    pd.testing.assert_frame_equal(_det(done), _det(tiny_df))
    assert not partial.exists()
    with pytest.raises(KeyboardInterrupt):  # a partial file of another configuration is refused on resume
        calls["n"] = 0
        evaluate(TINY, progress=False, partial=partial)
    with pytest.raises(ValueError, match="another configuration"):
        evaluate(replace(TINY, n_scenarios=3), progress=False, partial=partial, resume=True)


def test_learned_policy_in_lockstep_gives_the_serial_frame(tmp_path):
    """mappo played 4 episodes at a time (one batched forward per step) = one at a time, recorded too."""
    cfg = replace(TINY, methods=("mappo", "hold"), n_scenarios=5, horizon_h=24.0, batch_envs=1)
    serial = evaluate(cfg, progress=False)
    batched = evaluate(replace(cfg, batch_envs=4, record_dir=str(tmp_path / "rec")), progress=False)
    pd.testing.assert_frame_equal(_det(batched), _det(serial))
    assert len(list((tmp_path / "rec").glob("mappo__*.jsonl"))) == 5
    assert (serial["runtime_ms_per_decision"] > 0).all()
    with pytest.raises(ValueError, match="batch_envs"):
        replace(cfg, batch_envs=0).validate()


def test_chunks_give_a_batched_method_every_worker():
    from marl_restore.eval.runner import _chunks

    def sizes(n, workers, batch_envs=8, batched=("mappo",)):
        tasks = [("mappo", s) for s in range(n)] + [("greedy-value", s) for s in range(n)]
        chunks = _chunks(tasks, workers, batch_envs, set(batched))
        assert sorted(t for c in chunks for t in c) == sorted(tasks)  # every task once
        assert all(len({t[0] for t in c}) == 1 for c in chunks)      # one method per chunk
        return [len(c) for c in chunks if c[0][0] == "mappo"]

    assert sizes(10, 2) == [5, 5]              # few storms: one chunk per worker, not one for all
    assert sizes(300, 2) == [32] * 9 + [12]    # many: 4 x batch_envs per chunk keeps the batch full
    assert sizes(10, 1) == [10]                # serial: one lockstep batch
    assert sizes(10, 2, batched=()) == [3, 3, 3, 1]  # unbatched: ceil(20 / 8) per chunk
