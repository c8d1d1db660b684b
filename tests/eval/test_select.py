"""Choosing among checkpoints: which files a run folder gives, the ranking and its paired tests, the refusals."""

import shutil
from pathlib import Path
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
import torch
from typer.testing import CliRunner

from marl_restore.cli import app
from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.select import best_checkpoint, candidate_files, rank_checkpoints
from marl_restore.models import RestorationPolicyNet
from marl_restore.models.checkpoint import CANDIDATES, save_checkpoint
from marl_restore.train.config import TrainConfig

CFG = EvalConfig(feeder="ieee13", n_crews=3, family="mixed", n_scenarios=3, split="validation", workers=1,
                 horizon_h=48.0)
SIZE = dict(hidden=8, layers=1, gru_hidden=8)


def _ckpt(path, seed, update):
    torch.manual_seed(seed)  # untrained networks: different seeds, different dispatch
    return save_checkpoint(path, RestorationPolicyNet(**SIZE), None,
                           TrainConfig(feeders=("ieee13",), crews=(3,), **SIZE), update, None)


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A run folder with two candidates (updates 0 and 5), and a copy of the first outside it."""
    root = tmp_path_factory.mktemp("sel")
    a = _ckpt(root / "r1" / CANDIDATES / "update_0000.pt", 0, 0)
    _ckpt(root / "r1" / CANDIDATES / "update_0005.pt", 3, 5)
    shutil.copyfile(a, root / "same.pt")
    return root


def test_candidate_files(run, tmp_path):
    r1 = run / "r1"
    assert candidate_files([r1]) == [r1 / CANDIDATES / "update_0000.pt", r1 / CANDIDATES / "update_0005.pt"]
    assert candidate_files([run / "same.pt", r1, run / "same.pt"]) == [  # in order, once each
        run / "same.pt", r1 / CANDIDATES / "update_0000.pt", r1 / CANDIDATES / "update_0005.pt"]
    old = tmp_path / "old"  # a run of a version without candidates: its best.pt
    old.mkdir()
    shutil.copyfile(run / "same.pt", old / "best.pt")
    assert candidate_files([old]) == [old / "best.pt"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(FileNotFoundError, match="empty: a folder with no checkpoint"):
        candidate_files([tmp_path / "empty"])
    with pytest.raises(FileNotFoundError, match="nope.pt: no such checkpoint"):
        candidate_files([tmp_path / "nope.pt"])


def test_ranking_is_paired_on_the_same_storms(run):
    files = candidate_files([run / "r1", run / "same.pt"])
    results, ranking = rank_checkpoints(files, CFG, progress=False)
    assert set(ranking["candidate"]) == {"r1/update_0000", "r1/update_0005", f"{run.name}/same"}
    assert (ranking["n"] == 3).all()
    # every candidate on the same storms, and its totals are its rows' sums
    for label, g in results.groupby("method"):
        assert list(g["seed"]) == list(results[results.method == results.method.iloc[0]]["seed"])
        row = ranking.set_index("candidate").loc[label]
        assert row["total_ens_mwh"] == pytest.approx(g["ens_mwh"].sum())
        assert row["median_ens_mwh"] == pytest.approx(g["ens_mwh"].median())
        assert row["median_crit_t95_min"] == pytest.approx(g["crit_t95_min"].median())
        assert row["total_crit_out_h"] == pytest.approx(g["crit_out_h"].sum())
    assert list(ranking["total_ens_mwh"]) == sorted(ranking["total_ens_mwh"])
    assert list(ranking.set_index("path").loc[[str(f) for f in files], "update"]) == [0, 5, 0]
    # the same weights under two names play the same episodes: a tie, p = 1, no wins either way
    by_path = ranking.set_index("path")
    same, orig = by_path.loc[str(run / "same.pt")], by_path.loc[str(files[0])]
    assert same["total_ens_mwh"] == orig["total_ens_mwh"]
    lead = ranking.iloc[0]
    assert np.isnan(lead["p_ens"]) and np.isnan(lead["leader_better"])
    twin = ranking.iloc[1:][ranking.iloc[1:]["total_ens_mwh"] == lead["total_ens_mwh"]]
    assert len(twin) >= 1 and (twin["p_ens"] == 1.0).all() and (twin["leader_better"] == 0).all()
    assert np.isnan(lead["t95_diff_min"])
    rest = ranking.iloc[1:].dropna(subset=["t95_diff_min"])
    assert ((rest["t95_diff_lo"] <= rest["t95_diff_min"]) & (rest["t95_diff_min"] <= rest["t95_diff_hi"])).all()
    assert (twin[["t95_diff_min", "t95_diff_lo", "t95_diff_hi"]].fillna(0.0) == 0.0).all().all()  # same storms, same t95
    # the episodes are the evaluator's own: the same as `eval --checkpoint`
    direct = evaluate(replace(CFG, methods=("mappo",), policy_options={"mappo": {"checkpoint": str(files[1].resolve())}}),
                      progress=False)
    mine = results[results.method == by_path.loc[str(files[1]), "candidate"]]
    np.testing.assert_allclose(mine["ens_mwh"].to_numpy(), direct["ens_mwh"].to_numpy())


@pytest.mark.parametrize("by, column", [("median-t95", "median_crit_t95_min"), ("crit-out", "total_crit_out_h")])
def test_ranking_by_critical_loads(run, by, column):
    _, ranking = rank_checkpoints(candidate_files([run / "r1"]), CFG, by=by, progress=False)
    assert list(ranking[column]) == sorted(ranking[column])


def test_refusals(run, tmp_path):
    files = candidate_files([run / "r1"])
    with pytest.raises(ValueError, match="split = 'test'"):
        rank_checkpoints(files, replace(CFG, split="test"), progress=False)
    with pytest.raises(ValueError, match="by = 'mean'"):
        rank_checkpoints(files, CFG, by="mean", progress=False)
    bad = tmp_path / "bad.pt"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(ValueError, match="bad.pt"):
        rank_checkpoints([bad], CFG, progress=False)


def test_select_command(run, tmp_path):
    runner = CliRunner()
    r = runner.invoke(app, ["select", str(run / "r1"), "--split", "test"])
    assert r.exit_code == 2 and "--split test" in r.output
    r = runner.invoke(app, ["select", str(tmp_path / "nothing")])
    assert r.exit_code == 2 and "no such checkpoint file or run folder" in r.output
    r = runner.invoke(app, ["select", str(run / "r1"), "--by", "best"])
    assert r.exit_code == 2 and "--by 'best'" in r.output
    r = runner.invoke(app, ["select", str(run / "r1"), "--baselines", "greedy-value,oracle"])
    assert r.exit_code == 2 and "oracle" in r.output
    out, chosen = tmp_path / "out", tmp_path / "chosen.pt"
    r = runner.invoke(app, ["select", str(run / "r1"), "--crews", "3", "--scenarios", "2", "--workers", "1",
                            "--horizon-h", "48", "--out", str(out), "--copy-to", str(chosen), "--baselines", "random"])
    assert r.exit_code == 0, r.output
    ranking = pd.read_csv(out / "ranking.csv", keep_default_na=False)
    assert "random" in set(ranking["candidate"]) and "checkpoints and baselines" in r.output.replace("\n", "")
    ranking = ranking[ranking["path"] != ""]
    assert len(ranking) == 2 and (out / "results.csv").is_file() and (out / "ranking.md").is_file()
    assert (out / "ranking.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert chosen.read_bytes() == open(ranking["path"].iloc[0], "rb").read()
    assert f"chosen: {ranking['path'].iloc[0]}" in r.output.replace("\n", "")


def test_select_on_fresh_storms(run, tmp_path):
    """``--seed-offset`` skips the split's first seeds: a shortlist is confirmed on storms it was not chosen on."""
    out = tmp_path / "out"
    r = CliRunner().invoke(app, ["select", str(run / "r1"), "--crews", "3", "--scenarios", "2", "--seed-offset", "1",
                                 "--workers", "1", "--horizon-h", "48", "--out", str(out)])
    assert r.exit_code == 0, r.output
    assert "from seed 1" in r.output.replace("\n", "")
    got = pd.read_csv(out / "results.csv")
    first = evaluate(replace(CFG, methods=("greedy-value",)), progress=False)  # seeds 0-2 of the split
    assert sorted(set(got["seed"])) == sorted(first["seed"])[1:]  # seeds 1 and 2, not 0
    r = CliRunner().invoke(app, ["select", str(run / "r1"), "--scenarios", "2", "--seed-offset", "9999"])
    assert r.exit_code == 2 and "offset 9999" in r.output


def test_ranking_with_baselines(run):
    """Teachers ranked beside the checkpoints, on the same storms: their rows are their own evaluation."""
    files = candidate_files([run / "r1"])
    results, ranking = rank_checkpoints(files, CFG, by="median-ens", progress=False, baselines=("greedy-value", "random"))
    assert list(ranking["median_ens_mwh"]) == sorted(ranking["median_ens_mwh"])
    rows = ranking.set_index("candidate")
    direct = evaluate(replace(CFG, methods=("greedy-value",)), progress=False)
    assert rows.loc["greedy-value", "total_ens_mwh"] == pytest.approx(direct["ens_mwh"].sum())
    assert rows.loc["greedy-value", "path"] == "" and pd.isna(rows.loc["random", "update"])
    assert list(rows.loc[["r1/update_0000", "r1/update_0005"], "update"]) == [0, 5]
    assert set(results["method"]) == set(ranking["candidate"]) and (ranking["n"] == 3).all()
    # the chosen file is the best checkpoint, wherever the baselines rank
    first_file = ranking[ranking["path"] != ""].iloc[0]
    assert best_checkpoint(ranking) == Path(first_file["path"])
    both = pd.concat([ranking[ranking["path"] == ""], ranking[ranking["path"] != ""]])  # baselines first
    assert best_checkpoint(both) == Path(first_file["path"])
    with pytest.raises(ValueError, match="'oracle'"):
        rank_checkpoints(files, CFG, progress=False, baselines=("oracle",))
    with pytest.raises(ValueError, match="r1/update_0000 is also a candidate"):
        rank_checkpoints(files, CFG, progress=False, baselines=("r1/update_0000",))
