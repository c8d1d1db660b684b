"""The ray backend of ``evaluate`` and ``marl-restore eval``: the local backend's results, retry then
report, resume, and the errors where Ray is missing or an option is bad.

Runs on a real local Ray (2 CPUs, started once for the module). Ray is in the ``test`` extra: where
it is missing or cannot start, these tests fail rather than skip.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest
import ray
from typer.testing import CliRunner

import _ray_policies  # noqa: F401  (registers fail-on-seed here; the Ray workers import it by name)
from marl_restore.cli import app
from marl_restore.eval import EvalConfig, TaskError, deterministic_columns, evaluate, scenario_list
from marl_restore.eval.runner import TIMING_COLUMNS
from marl_restore.workers import BackendUnavailable, RayPool

HERE = Path(__file__).parent
CFG = EvalConfig(feeder="ieee13", n_crews=3, methods=("greedy-value", "random"), family="mixed",
                 n_scenarios=4, split="test", workers=1, horizon_h=48.0)


@pytest.fixture(scope="module")
def ray_cluster():
    old = os.environ.get("PYTHONPATH")
    # the Ray workers (started by the raylet, which takes this environment) import the test policy module
    os.environ["PYTHONPATH"] = os.pathsep.join([str(HERE)] + ([old] if old else []))
    try:
        ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    finally:
        if old is None:
            os.environ.pop("PYTHONPATH")
        else:
            os.environ["PYTHONPATH"] = old
    assert ray.cluster_resources()["CPU"] == 2
    yield
    ray.shutdown()


@pytest.fixture(scope="module")
def local_df():
    return evaluate(CFG, progress=False)


def _det(df):
    return df[deterministic_columns(df)]


def test_ray_backend_gives_the_local_frame(ray_cluster, local_df):
    df = evaluate(replace(CFG, backend="ray"), progress=False)
    assert len(df) == 8 and list(df["method"]) == ["greedy-value"] * 4 + ["random"] * 4
    pd.testing.assert_frame_equal(_det(df), _det(local_df))
    assert df["fingerprint"].nunique() == 4 and df["ens_mwh"].sum() > 0
    assert df["decisions"].iloc[:4].tolist() != df["decisions"].iloc[4:].tolist()  # two methods that differ


def test_ray_pool_runs_on_ray_workers_with_the_torch_threads_set(ray_cluster):
    code = "(__import__('os').getpid(), __import__('os').environ['OMP_NUM_THREADS'])"
    with RayPool(modules=("torch",), torch_threads=1) as pool:
        assert pool.slots == 2
        pids = pool.map(eval, [(code,)] * 4)
        threads = pool.map(eval, [("__import__('torch').get_num_threads()",)])
    assert os.getpid() not in {p for p, _ in pids}
    assert {t for _, t in pids} == {os.environ.get("OMP_NUM_THREADS", str(len(os.sched_getaffinity(0))))}
    assert threads == [1]


def test_cli_ray_backend_writes_the_local_results_csv(ray_cluster, tmp_path):
    runner = CliRunner()
    args = ["eval", "--feeder", "ieee13", "--crews", "3", "--methods", "greedy-value,switch-greedy", "--scenarios", "4",
            "--family", "hurricane", "--horizon-h", "48", "--workers", "1"]
    r = runner.invoke(app, args + ["--out", str(tmp_path / "local")])
    assert r.exit_code == 0, r.output
    r = runner.invoke(app, args + ["--out", str(tmp_path / "ray"), "--backend", "ray"])
    assert r.exit_code == 0, r.output
    assert "8/8" in r.output  # the same progress bar, advanced by the Ray tasks
    a, b = (pd.read_csv(tmp_path / d / "results.csv") for d in ("local", "ray"))
    assert set(TIMING_COLUMNS) <= set(a.columns)
    pd.testing.assert_frame_equal(a.drop(columns=list(TIMING_COLUMNS)), b.drop(columns=list(TIMING_COLUMNS)))
    assert not (tmp_path / "ray" / "results.partial.jsonl").exists()
    assert json.loads((tmp_path / "ray" / "run.json").read_text())


def _attempts(folder: Path, seed: int) -> list[str]:
    f = folder / f"attempts_{seed}.txt"
    return f.read_text().split() if f.is_file() else []


@pytest.mark.parametrize("how", ["raise", "kill"])
def test_a_failing_episode_is_retried_once_then_reported_and_resume_finishes_the_run(ray_cluster, tmp_path, how):
    flags = tmp_path / "flags"
    flags.mkdir()
    # 6 scenarios x 2 methods on 2 CPUs: chunks of 2 episodes, so the retry (one per episode) pins the seed down
    cfg = replace(CFG, methods=("greedy-value", "fail-on-seed"), n_scenarios=6, backend="ray",
                  policy_options={"fail-on-seed": {"flag_dir": str(flags)}})
    seeds = [s for s, _ in scenario_list(cfg)]
    bad = seeds[2]
    (flags / f"fail_{bad}").write_text(how)
    partial = tmp_path / "out" / "results.partial.jsonl"
    with pytest.raises(TaskError) as exc:
        evaluate(cfg, progress=False, partial=partial)
    msg = str(exc.value)
    assert f"method 'fail-on-seed' on seed {bad}" in msg and "retried once" in msg
    assert ("planted failure" in msg) if how == "raise" else ("worker process died" in msg)
    assert msg.startswith("1 episode(s) failed") and msg.count("method ") == 1  # only the failing episode
    tried = _attempts(flags, bad)
    assert len(tried) == 2 and os.getpid() not in map(int, tried)  # the first try and one retry, on Ray workers
    rows = [json.loads(line) for line in partial.read_text().splitlines()[1:]]
    assert len(rows) == 11 and ("fail-on-seed", 2) not in {(r["method"], r["scenario"]) for r in rows}
    assert not (tmp_path / "out" / "results.csv").exists()

    (flags / f"fail_{bad}").unlink()  # fixed: --resume plays the missing episode only (on either backend)
    before = {s: len(_attempts(flags, s)) for s in seeds}
    df = evaluate(replace(cfg, backend="local") if how == "raise" else cfg, progress=False, partial=partial,
                  resume=True)
    assert {s: len(_attempts(flags, s)) - before[s] for s in seeds} == {s: int(s == bad) for s in seeds}
    assert not partial.exists() and len(df) == 12
    ref = evaluate(replace(cfg, methods=("greedy-value",), backend="local", policy_options={}), progress=False)
    mine = df[df["method"] == "fail-on-seed"].reset_index(drop=True)
    cols = [c for c in deterministic_columns(ref) if c != "method"]
    pd.testing.assert_frame_equal(mine[cols], ref[ref["method"] == "greedy-value"].reset_index(drop=True)[cols])


def test_the_local_backend_retries_and_reports_the_same_way(tmp_path):
    flags = tmp_path / "flags"
    flags.mkdir()
    cfg = replace(CFG, methods=("fail-on-seed",), n_scenarios=2, policy_options={"fail-on-seed": {"flag_dir": str(flags)}})
    bad = scenario_list(cfg)[1][0]
    (flags / f"fail_{bad}").write_text("raise")
    with pytest.raises(TaskError, match=f"method 'fail-on-seed' on seed {bad} .*planted failure"):
        evaluate(cfg, progress=False)
    assert len(_attempts(flags, bad)) == 2


# ---------------------------------------------------------------------------------------------- errors
def _cli(*args, no_ray: bool = False, cwd: Path) -> subprocess.CompletedProcess:
    """``marl-restore ARGS`` in a subprocess; ``no_ray`` makes ``import ray`` fail there."""
    code = ("import sys; sys.modules['ray'] = None; " if no_ray else "import sys; ") + \
        "from marl_restore.cli import main; sys.argv = ['marl-restore'] + sys.argv[1:]; main()"
    env = {**os.environ, "COLUMNS": "400", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-c", code, *map(str, args)], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=120)


def _one_line_error(res: subprocess.CompletedProcess, *needles: str) -> str:
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    assert "Traceback" not in out, out
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.mark.parametrize("cmd", ["eval", "train"])
def test_without_ray_the_ray_backend_is_a_one_line_error_naming_the_fix(tmp_path, cmd):
    res = _cli(cmd, "--backend", "ray", "--out", tmp_path / "out", no_ray=True, cwd=tmp_path)
    _one_line_error(res, "ray backend", 'pip install -e ".[ray]"')
    assert not (tmp_path / "out").exists()


def test_without_ray_evaluate_raises_backend_unavailable(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # what ``import ray`` meets where Ray is not installed
    with pytest.raises(BackendUnavailable, match=r'pip install -e "\.\[ray\]"'):
        evaluate(replace(CFG, n_scenarios=1, backend="ray"), progress=False)


@pytest.mark.parametrize("args, needles", [
    (["--backend", "spark"], ["--backend", "'spark'", "local, ray"]),
    (["--address", "auto"], ["--address", "ray backend"]),
    (["--backend", "ray", "--address", "ray://head"], ["--address", "'ray://head'", "host:port"]),
    (["--backend", "ray", "--address", "head:99999"], ["--address", "port"]),
])
def test_a_bad_backend_or_address_is_a_one_line_error_naming_the_option(tmp_path, args, needles):
    _one_line_error(_cli("eval", "--scenarios", "1", "--out", tmp_path / "out", *args, cwd=tmp_path), *needles)


def test_configs_validate_backend_and_address():
    from marl_restore.train.config import TrainConfig

    for bad, field in [(dict(backend="spark"), "backend"), (dict(address="auto"), "address"),
                       (dict(backend="ray", address="nohost"), "address")]:
        with pytest.raises(ValueError, match=f"EvalConfig.{field}"):
            replace(CFG, **bad).validate()
        with pytest.raises(ValueError, match=f"TrainConfig.{field}"):
            TrainConfig(**bad).validate()
    for ok in ("auto", "ray://10.0.0.1:10001", "head-node:6379"):
        replace(CFG, backend="ray", address=ok).validate()
        TrainConfig(backend="ray", address=ok).validate()
    with pytest.raises(ValueError, match="TrainConfig.workers"):
        TrainConfig(backend="ray", workers=0).validate()
