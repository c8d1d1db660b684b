"""Training the coordination ablations, the fine-tuning baseline at update 0, and learning curves."""

import math

import pytest
from typer.testing import CliRunner

from marl_restore.cli import app
from marl_restore.models.checkpoint import load_checkpoint, load_model
from marl_restore.train.curves import learning_curve, plot_learning_curves, read_scalars
from marl_restore.train.mappo import train

from .test_mappo import _scalars, _tiny


@pytest.mark.parametrize("kw", [dict(critic="local"), dict(encoder="mlp", memory="none")])
def test_each_ablation_trains_and_is_kept_with_its_settings(toy_feeder, tmp_path, kw):
    best = train(_tiny(toy_feeder, **kw), tmp_path / "run", progress=False)
    net = load_model(best)
    assert all(net.config()[k] == v for k, v in kw.items())
    sc = _scalars(tmp_path / "run")
    assert all(math.isfinite(v) for _, v in sc["losses/value"]) and sc["eval/ens_mwh"]


def test_fine_tuning_validates_its_starting_weights_at_update_0(toy_feeder, tmp_path):
    src = train(_tiny(toy_feeder), tmp_path / "src", progress=False)
    train(_tiny(toy_feeder, updates=2, lr=1e-12, eval_every=2), tmp_path / "ft", progress=False, init_from=src)
    steps = [s for s, _ in _scalars(tmp_path / "ft")["eval/ens_mwh"]]
    assert steps == [0, 2]
    # with a zero learning rate nothing improves on the start: best.pt stays the update-0 candidate or ties it
    # (TensorBoard keeps float32 scalars: about 7 significant digits of the float64 metric)
    ev = dict(_scalars(tmp_path / "ft")["eval/reward"])
    assert load_checkpoint(tmp_path / "ft" / "best.pt")["best_metric"] == pytest.approx(max(ev.values()), rel=1e-6)


def test_learning_curves_are_read_back_and_plotted(toy_feeder, tmp_path):
    run = tmp_path / "run"
    train(_tiny(toy_feeder, updates=2, eval_every=1), run, progress=False)
    sc = read_scalars(run, ["eval/ens_mwh", "no/such/tag"])
    assert list(sc) == ["eval/ens_mwh"] and [s for s, _, _ in sc["eval/ens_mwh"]] == [1, 2]
    rows = learning_curve(run)
    assert [r["update"] for r in rows] == [1, 2]
    assert rows[0]["minutes"] >= 0 and rows[1]["minutes"] >= rows[0]["minutes"]
    assert [r["value"] for r in rows] == [v for _, _, v in sc["eval/ens_mwh"]]
    png = plot_learning_curves({"a": run}, tmp_path / "c.png", {"teacher": 1.0})
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    with pytest.raises(ValueError, match="no 'eval/nothing' scalars"):
        learning_curve(run, "eval/nothing")
    with pytest.raises(FileNotFoundError, match="no TensorBoard event files"):
        learning_curve(tmp_path)

    cli = CliRunner()
    r = cli.invoke(app, ["plot-training", str(run), "--out", str(tmp_path / "d.png"), "--reference", "milp=1.5"])
    assert r.exit_code == 0, r.output
    assert "2 evaluations" in r.output and (tmp_path / "d.png").is_file()
    r = cli.invoke(app, ["plot-training", str(run), "--out", str(tmp_path / "e.png"), "--reference", "milp"])
    assert r.exit_code != 0 and "--reference 'milp': expected LABEL=VALUE" in r.output
    r = cli.invoke(app, ["plot-training", str(run), "--out", str(tmp_path / "e.png"), "--label", "a", "--label", "b"])
    assert r.exit_code != 0 and "2 label(s) for 1 run(s)" in r.output
    r = cli.invoke(app, ["plot-training", str(tmp_path / "nope"), "--out", str(tmp_path / "e.png")])
    assert r.exit_code != 0 and "no TensorBoard event files" in r.output
