"""eval.results: every output written atomically, stale files of an earlier run removed, run.json sources."""

from __future__ import annotations

import hashlib
import json
import shutil
from contextlib import contextmanager
from dataclasses import replace
from datetime import datetime
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

import marl_restore
from marl_restore.eval import EvalConfig, report, results, save_results, scenario_list
from marl_restore.eval.results import OUTPUT_FILES, feeder_source, file_sha256
from marl_restore.eval.runner import KEY_COLUMNS, METRIC_COLUMNS
from marl_restore.grid.loader import _data_root

CFG = EvalConfig(feeder="ieee13", n_crews=3, methods=("random", "hold"), family="mixed", n_scenarios=4,
                 split="test", workers=1, horizon_h=48.0)


def _frame(cfg: EvalConfig, seed: int = 0) -> pd.DataFrame:
    """A results frame shaped like :func:`evaluate`'s (values drawn, not simulated)."""
    rng = np.random.default_rng(seed)
    rows = []
    for m in cfg.methods:
        for i, (s, fam) in enumerate(scenario_list(cfg)):
            row = {"method": m, "feeder": cfg.feeder, "n_crews": cfg.n_crews, "family": fam, "seed": s,
                   "scenario": i, "fingerprint": f"fp{i}"}
            row.update({c: float(rng.uniform(1, 100)) for c in METRIC_COLUMNS})
            row.update(terminated=bool(i % 2), truncated=not bool(i % 2), decisions=int(rng.integers(1, 50)))
            rows.append(row)
    return pd.DataFrame(rows)[list(KEY_COLUMNS) + list(METRIC_COLUMNS)]


@pytest.fixture()
def spy(monkeypatch):
    """Names of the files written through ``atomic_open`` (by results and by report)."""
    written = []
    real = results.atomic_open

    @contextmanager
    def recording(path, *a, **kw):
        written.append(Path(path).name)
        with real(path, *a, **kw) as fh:
            yield fh

    monkeypatch.setattr(results, "atomic_open", recording)
    monkeypatch.setattr(report, "atomic_open", recording)
    return written


def test_every_file_is_written_atomically(tmp_path, spy):
    out = tmp_path / "out"
    paths = save_results(_frame(CFG), CFG, out)
    on_disk = sorted(p.name for p in out.iterdir())
    assert on_disk == sorted(OUTPUT_FILES)                       # two methods: every output, nothing else
    assert sorted(spy) == on_disk                                # each through atomic_open, once
    assert {p.name for p in paths.values()} == set(OUTPUT_FILES)
    assert all(p.parent == out and p.stat().st_size > 0 for p in paths.values())
    assert all(p.stat().st_mode & 0o777 == 0o644 for p in paths.values())


def test_results_csv_round_trips(tmp_path):
    df = _frame(CFG)
    paths = save_results(df, CFG, tmp_path)
    back = pd.read_csv(paths["results"])
    assert list(back.columns) == list(df.columns)
    pd.testing.assert_frame_equal(back, df, check_dtype=False)
    tables = paths["tables_md"].read_text()
    assert tables.count("## ") == 5 and "Paired comparison" in tables  # summary, family, feeder, IQM, paired
    assert (tmp_path / "summary.md").read_text().startswith("| method |")


def test_a_failed_write_keeps_the_earlier_file(tmp_path, monkeypatch):
    (tmp_path / "results.csv").write_text("old\n")

    def broken(self, fh, **kw):
        fh.write("method,feeder\npartial")
        raise OSError("disk full")

    monkeypatch.setattr(pd.DataFrame, "to_csv", broken)
    with pytest.raises(OSError, match="disk full"):
        save_results(_frame(CFG), CFG, tmp_path)
    assert (tmp_path / "results.csv").read_text() == "old\n"
    assert [p.name for p in tmp_path.iterdir()] == ["results.csv"]  # no temporary file left


def test_stale_files_of_an_earlier_run_are_removed(tmp_path):
    save_results(_frame(CFG), CFG, tmp_path)
    assert (tmp_path / "paired_ens.csv").is_file()
    (tmp_path / "notes.txt").write_text("mine")
    one = replace(CFG, methods=("random",))
    paths = save_results(_frame(one), one, tmp_path)
    # one method: no paired comparison this time, so the earlier one must not stay beside the new results
    assert not (tmp_path / "paired_ens.csv").exists() and "paired_csv" not in paths
    assert (tmp_path / "notes.txt").read_text() == "mine"         # files that are not outputs stay
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(set(OUTPUT_FILES) - {"paired_ens.csv"} | {"notes.txt"})
    assert "Paired comparison" not in (tmp_path / "tables.md").read_text()
    assert json.loads((tmp_path / "run.json").read_text())["config"]["methods"] == ["random"]


def test_run_json_records_the_sources(tmp_path):
    ck = tmp_path / "best.pt"
    ck.write_bytes(b"not really weights \x00\x01")
    cfg = replace(CFG, methods=("random", "mappo"), policy_options={"mappo": {"checkpoint": str(ck)}})
    paths = save_results(_frame(cfg), cfg, tmp_path / "out")
    run = json.loads(paths["run"].read_text())
    assert run["feeder_source"] == "builtin:ieee13"
    assert run["checkpoints"] == {"mappo": {"path": str(ck.resolve()),
                                            "sha256": hashlib.sha256(ck.read_bytes()).hexdigest()}}
    assert run["marl_restore_version"] == marl_restore.__version__
    assert run["config"]["policy_options"] == {"mappo": {"checkpoint": str(ck)}}
    assert [(s["seed"], s["family"]) for s in run["scenarios"]] == scenario_list(cfg)
    assert run["n_rows"] == 8 and isinstance(run["argv"], list) and run["python"].count(".") == 2
    assert datetime.fromisoformat(run["timestamp"]).tzinfo is not None


def test_feeder_source_of_a_folder(tmp_path, monkeypatch):
    folder = tmp_path / "myfeeder"
    shutil.copytree(_data_root() / "ieee13", folder)
    monkeypatch.chdir(tmp_path)
    assert feeder_source("myfeeder") == str(folder.resolve())
    assert feeder_source(str(folder)) == str(folder.resolve())
    cfg = replace(CFG, feeder="myfeeder")
    run = json.loads(save_results(_frame(cfg), cfg, tmp_path / "out")["run"].read_text())
    assert run["feeder_source"] == str(folder.resolve())


def test_feeder_source_agrees_with_load_feeder_when_a_folder_has_a_builtin_name(tmp_path, monkeypatch):
    """A built-in name always means the built-in feeder, for the loader and for run.json alike."""
    from marl_restore.grid import load_feeder

    shutil.copytree(_data_root() / "ieee13", tmp_path / "ieee13")
    monkeypatch.chdir(tmp_path)
    assert Path(load_feeder("ieee13").folder) == (_data_root() / "ieee13").resolve()
    assert feeder_source("ieee13") == "builtin:ieee13"
    assert feeder_source("./ieee13") == str((tmp_path / "ieee13").resolve())
    assert load_feeder("./ieee13").folder == str((tmp_path / "ieee13").resolve())


def test_file_sha256_by_hand(tmp_path):
    p = tmp_path / "x.bin"
    data = bytes(range(256)) * 5000  # more than one 1 MiB block
    p.write_bytes(data)
    assert file_sha256(p) == hashlib.sha256(data).hexdigest()
    (tmp_path / "e").write_bytes(b"")
    assert file_sha256(tmp_path / "e") == hashlib.sha256(b"").hexdigest()
