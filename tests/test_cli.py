"""The command line: each subcommand runs, and bad arguments exit non-zero with a clear message."""

import json

from typer.testing import CliRunner

from marl_restore.cli import app

runner = CliRunner()


def test_help_lists_commands():
    r = runner.invoke(app, ["--help"])
    assert r.exit_code == 0
    for cmd in ("feeders", "scenario", "simulate", "eval", "replay"):
        assert cmd in r.output


def test_feeders():
    r = runner.invoke(app, ["feeders"])
    assert r.exit_code == 0 and "ieee13" in r.output and "ieee123" in r.output and "3466" in r.output


def test_scenario_summary_and_plot(tmp_path):
    png = tmp_path / "m.png"
    r = runner.invoke(app, ["scenario", "--feeder", "ieee123", "--family", "combined", "--seed", "2", "--plot", str(png)])
    assert r.exit_code == 0, r.output
    assert "Damage by class" in r.output and "closed roads" in r.output and "critical loads out" in r.output
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_scenario_bad_arguments():
    r = runner.invoke(app, ["scenario", "--family", "tornado"])
    assert r.exit_code == 2 and "unknown family 'tornado'" in r.output
    r = runner.invoke(app, ["scenario", "--feeder", "nowhere"])
    assert r.exit_code == 2 and "neither a built-in feeder" in r.output
    r = runner.invoke(app, ["scenario", "--seed", "-3"])
    assert r.exit_code == 2


def test_simulate_record_and_replay(tmp_path):
    log = tmp_path / "ep.jsonl"
    r = runner.invoke(app, ["simulate", "--feeder", "ieee13", "--crews", "3", "--family", "hurricane", "--seed", "1",
                            "--policy", "greedy-value", "--record", str(log), "--horizon-h", "72"])
    assert r.exit_code == 0, r.output
    assert "ENS (MWh)" in r.output and log.is_file()
    head = json.loads(log.read_text().splitlines()[0])
    assert head["format"] == "marl_restore.episode" and head["version"] == 1
    r = runner.invoke(app, ["simulate", "--policy", "psychic"])
    assert r.exit_code == 2 and "unknown policy" in r.output


def test_eval_and_replay_commands(tmp_path):
    out, rec = tmp_path / "ev", tmp_path / "rec"
    r = runner.invoke(app, ["eval", "--feeder", "ieee13", "--crews", "3", "--methods", "greedy-value,random",
                            "--scenarios", "2", "--workers", "1", "--horizon-h", "48", "--out", str(out),
                            "--record-dir", str(rec)])
    assert r.exit_code == 0, r.output
    assert "ENS (MWh)" in r.output and (out / "results.csv").is_file() and (out / "run.json").is_file()
    files = sorted(rec.glob("*.jsonl"))
    assert len(files) == 4
    r = runner.invoke(app, ["replay", str(files[0])])
    assert r.exit_code == 0 and "Timeline" in r.output
    r = runner.invoke(app, ["replay", str(files[0]), "--agent", "crew_0", "--at", "5", "--plot", str(tmp_path / "g.png")])
    assert r.exit_code == 0, r.output
    assert "state at t=5.00 h" in r.output and (tmp_path / "g.png").is_file()
    bad = tmp_path / "bad.jsonl"
    bad.write_text(files[0].read_text().splitlines()[0] + "\n{oops\n")
    r = runner.invoke(app, ["replay", str(bad)])
    assert r.exit_code == 2 and "line 2" in r.output


def test_eval_bad_inputs():
    r = runner.invoke(app, ["eval", "--methods", "greedy-value,oracle"])
    assert r.exit_code == 2 and "oracle" in r.output
    r = runner.invoke(app, ["eval", "--split", "holdout"])
    assert r.exit_code == 2 and "split" in r.output


def test_checkpoint_option(tmp_path):
    r = runner.invoke(app, ["simulate", "--policy", "mappo", "--checkpoint", str(tmp_path / "none.pt")])
    assert r.exit_code == 2 and "no such checkpoint file" in r.output
    import torch

    from marl_restore.models import RestorationPolicyNet
    from marl_restore.models.checkpoint import save_checkpoint
    from marl_restore.train.config import TrainConfig

    torch.manual_seed(0)  # a user's own (here untrained) checkpoint of this version's layout
    ck = save_checkpoint(tmp_path / "mine.pt", RestorationPolicyNet(hidden=8, layers=1, gru_hidden=8), None,
                         TrainConfig(feeders=("ieee13",), crews=(3,), hidden=8, layers=1, gru_hidden=8), 1, None)
    r = runner.invoke(app, ["simulate", "--feeder", "ieee13", "--crews", "3", "--family", "flood", "--seed", "1",
                            "--policy", "mappo", "--checkpoint", str(ck), "--horizon-h", "48"])
    assert r.exit_code == 0, r.output
    assert "ENS (MWh)" in r.output


def test_cli_defaults_are_the_config_defaults():
    """Every option that sets a config field has that field's default (a default is decided once)."""
    import typer.main

    from marl_restore.envs import EnvConfig
    from marl_restore.eval import EvalConfig
    from marl_restore.sim import SimConfig
    from marl_restore.train import TrainConfig
    from marl_restore.train.cli import format_crews

    cmds = typer.main.get_command(app).commands
    d = {name: {p.name: p.default for p in cmd.params} for name, cmd in cmds.items()}
    sim, ev, tr = SimConfig(), EvalConfig(), TrainConfig()
    expect = {
        "simulate": {"feeder": EnvConfig.feeder, "crews": sim.n_crews, "horizon_h": sim.horizon_h,
                     "torch_threads": ev.torch_threads},
        "eval": {"feeder": ev.feeder, "crews": ev.n_crews, "methods": ",".join(ev.methods), "family": ev.family,
                 "scenarios": ev.n_scenarios, "split": ev.split, "seed_offset": ev.seed_offset, "workers": ev.workers, "horizon_h": ev.horizon_h,
                 "torch_threads": ev.torch_threads, "batch_envs": ev.batch_envs, "backend": ev.backend,
                 "address": ev.address},
        "select": {"feeder": ev.feeder, "crews": ev.n_crews, "family": ev.family, "seed_offset": ev.seed_offset,
                   "workers": ev.workers,
                   "horizon_h": ev.horizon_h, "torch_threads": ev.torch_threads},  # scenarios, split: its own
        "train": {"feeder": ",".join(tr.feeders), "crews": format_crews(tr.crews), "family": tr.family,
                  "updates": tr.updates, "workers": tr.workers, "episodes_per_update": tr.episodes_per_update,
                  "bc_warmstart_updates": tr.bc_warmstart_updates, "expert": tr.expert, "dagger": tr.dagger,
                  "bc_aggregate": tr.bc_aggregate, "soft_labels": tr.soft_labels,
                  "lr": tr.lr, "temperature": tr.temperature, "entropy_coef": tr.entropy_coef_start, "value_coef": tr.value_coef,
                  "curriculum": tr.curriculum, "eval_every": tr.eval_every, "eval_scenarios": tr.eval_scenarios,
                  "seed": tr.seed, "horizon_h": tr.horizon_h, "rollout_envs": tr.rollout_envs,
                  "torch_threads": tr.torch_threads, "device": tr.device, "backend": tr.backend, "address": tr.address},
    }
    for cmd, fields in expect.items():
        for opt, value in fields.items():
            assert d[cmd][opt] == value, f"{cmd} --{opt.replace('_', '-')}: {d[cmd][opt]!r} != {value!r}"
    assert tr.entropy_coef_end == tr.entropy_coef_start / 10.0  # the CLI's decay to a tenth
    assert sim.horizon_h == ev.horizon_h == tr.horizon_h
