"""Bad input through the command line, as users meet it: one-line errors, a non-zero exit, no traceback,
and nothing half-written.

Every case runs ``python -m marl_restore.cli`` in a subprocess on a malformed feeder folder, a bad
value, a corrupt checkpoint or replay, or an unusable output path.
"""

from __future__ import annotations

import csv
import gzip
import json
import os
import pickle
import shutil
import subprocess
import sys
from importlib import resources
from pathlib import Path

import pytest

IEEE13 = Path(str(resources.files("marl_restore.grid") / "data" / "ieee13"))


# ---------------------------------------------------------------------------------------------- helpers
def run_cli(*args, cwd: Path, timeout: int = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "400", "PYTHONWARNINGS": "ignore"}
    return subprocess.run([sys.executable, "-m", "marl_restore.cli", *map(str, args)], cwd=cwd, env=env,
                          capture_output=True, text=True, timeout=timeout)


def assert_one_line_error(res: subprocess.CompletedProcess, *needles: str) -> str:
    out = res.stdout + res.stderr
    assert res.returncode != 0, out
    assert "Traceback" not in out, out
    lines = [ln for ln in res.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def no_temp_files(folder: Path) -> bool:
    return not [p for p in folder.rglob("*") if p.name.endswith(".tmp")]


def feeder_copy(tmp_path: Path, name: str = "f") -> Path:
    dst = tmp_path / name
    shutil.copytree(IEEE13, dst, ignore=shutil.ignore_patterns("raw", "SOURCE.md"))
    return dst


def edit_csv(path: Path, row: int | None = None, col: str | None = None, value: str | None = None,
             drop_col: str | None = None, add_row: dict | None = None) -> None:
    with path.open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    fields = list(rows[0].keys())
    if row is not None:
        rows[row - 1][col] = value
    if drop_col:
        fields.remove(drop_col)
        for r in rows:
            r.pop(drop_col)
    if add_row:
        rows.append({k: add_row.get(k, "") for k in fields})
    with path.open("w", newline="", encoding="utf-8") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)


# ---------------------------------------------------------------------------------------------- feeders
def _missing_buses(f):
    (f / "buses.csv").unlink()


def _settings(key, value):
    def edit(f):
        text = (f / "settings.csv").read_text()
        lines = [ln for ln in text.splitlines() if not ln.startswith(key + ",")]
        lines.append(f"{key},{value},test")
        (f / "settings.csv").write_text("\n".join(lines) + "\n")
    return edit


def _loop(f: Path) -> None:
    """Close the 671-692 switch and add a line 692-632 in parallel with the trunk: a loop."""
    edit_csv(f / "lines.csv", add_row={"name": "loopline", "from_bus": "692", "to_bus": "632", "phases": "3",
                                       "length": "100", "length_unit": "ft", "linecode": "mtx601",
                                       "is_switch": "false", "normally_open": "false"})
    edit_csv(f / "branches.csv", add_row={"element": "Line.loopline", "element_type": "line", "from_bus": "692",
                                          "to_bus": "632", "phases": "3", "normally_open": "false"})


FEEDER_CASES = {
    "missing_file": (_missing_buses, ["buses.csv", "required file is missing"]),
    "missing_column": (lambda f: edit_csv(f / "loads.csv", drop_col="kw"), ["loads.csv", "missing column(s) kw"]),
    "not_a_number": (lambda f: edit_csv(f / "buses.csv", 3, "x", "abc"), ["buses.csv, row 3", "not a number"]),
    "two_sources": (lambda f: edit_csv(f / "buses.csv", 2, "is_source", "true"), ["2 source buses"]),
    "unknown_bus": (lambda f: edit_csv(f / "loads.csv", 2, "bus", "999"), ["loads.csv, row 2", "unknown bus '999'"]),
    "loop": (_loop, ["closes a loop with", "path"]),
    "huge_length": (lambda f: edit_csv(f / "lines.csv", 1, "length", "1e9"), ["lines.csv, row 1", "longer than"]),
    "tiny_pole_spacing": (_settings("pole_spacing_m", "1e-6"), ["pole_spacing_m"]),
    "far_depot": (lambda f: edit_csv(f / "depots.csv", 1, "x_km", "1e6"), ["depots.csv, row 1", "outside"]),
    "huge_load": (lambda f: edit_csv(f / "loads.csv", 1, "kw", "1e300"), ["loads.csv, row 1", "beyond"]),
    "huge_coordinates": (lambda f: (edit_csv(f / "buses.csv", 1, "x", "1e308"), edit_csv(f / "buses.csv", 2, "x",
                                                                                         "-1e308")),
                         ["buses.csv", "span"]),
    "path_in_name": (_settings("name", "../../escaped"), ["feeder name '../../escaped'"]),
    "not_utf8": (lambda f: (f / "lines.csv").write_bytes(b"name,from_bus\n\xff\xfe\xfa,1\n"), ["lines.csv",
                                                                                             "not UTF-8"]),
    "link_outside": (lambda f: ((f / "loads.csv").unlink(), os.symlink("/etc/os-release", f / "loads.csv")),
                     ["loads.csv", "outside the feeder folder"]),
}


@pytest.mark.parametrize("case", sorted(FEEDER_CASES))
def test_malformed_feeder_folder(case, tmp_path):
    f = feeder_copy(tmp_path)
    edit, needles = FEEDER_CASES[case]
    edit(f)
    line = assert_one_line_error(run_cli("scenario", "--feeder", f, "--family", "flood", cwd=tmp_path), *needles)
    assert "/etc/os-release" not in line or case == "link_outside"
    assert "PRETTY_NAME" not in line and "NAME=" not in line  # a linked file's content is never echoed
    assert not (tmp_path.parent / "escaped").exists()


def test_malformed_feeder_with_eval_workers_gives_the_real_message(tmp_path):
    f = feeder_copy(tmp_path)
    edit_csv(f / "loads.csv", 2, "bus", "999")
    res = run_cli("eval", "--feeder", f, "--workers", "2", "--scenarios", "2", "--out", tmp_path / "out",
                  cwd=tmp_path)
    assert_one_line_error(res, "loads.csv, row 2", "unknown bus")
    assert "BrokenProcessPool" not in res.stderr and not (tmp_path / "out" / "results.csv").exists()


def test_a_folder_named_like_a_builtin_does_not_replace_it(tmp_path):
    f = feeder_copy(tmp_path, "ieee13")
    edit_csv(f / "loads.csv", 1, "kw", "1")  # a different feeder under the built-in's name
    res = run_cli("scenario", "--feeder", "ieee13", "--family", "flood", "--seed", "3", cwd=tmp_path)
    assert res.returncode == 0 and "3466 kW" in res.stdout.replace(",", "")
    res2 = run_cli("scenario", "--feeder", "./ieee13", "--family", "flood", "--seed", "3", cwd=tmp_path)
    assert res2.returncode == 0 and "3466 kW" not in res2.stdout.replace(",", "")


# ---------------------------------------------------------------------------------------------- values
VALUE_CASES = {
    "horizon_inf": (["simulate", "--horizon-h", "inf"], ["horizon_h"]),
    "horizon_huge": (["simulate", "--horizon-h", "1e9"], ["horizon_h", "at most"]),
    "family": (["simulate", "--family", "tornado"], ["tornado"]),
    "policy": (["simulate", "--policy", "oracle"], ["oracle", "available"]),
    "crews_zero_eval": (["eval", "--crews", "0", "--scenarios", "1"], ["--crews"]),
    "method": (["eval", "--methods", "greedy-value,nope", "--scenarios", "1"], ["'nope'"]),
    "split": (["eval", "--split", "dev", "--scenarios", "1"], ["split", "dev"]),
    "too_many_scenarios": (["eval", "--scenarios", "20000"], ["n_scenarios"]),
    "offset_past_split": (["eval", "--split", "validation", "--scenarios", "2", "--seed-offset", "9999"],
                          ["validation", "offset 9999"]),
    "train_crews_huge": (["train", "--crews", "1-1000000000", "--out", "runs/x"], ["--crews", "[1, 1000]"]),
    "train_crews_text": (["train", "--crews", "three", "--out", "runs/y"], ["--crews 'three'"]),
    "train_expert": (["train", "--expert", "oracle", "--out", "runs/z"], ["expert"]),
    "train_expert_file": (["train", "--expert", "ieee13=teachers/missing.pt,milp", "--out", "runs/w"],
                          ["expert", "checkpoint teachers/missing.pt does not exist"]),
    "train_soft_labels": (["train", "--soft-labels", "-0.5", "--out", "runs/v"], ["--soft-labels"]),
    "generate_switch_spacing": (["generate-feeder", "--out", "g", "--switch-spacing-km", "0.1"],
                                ["switch_spacing_km = 0.1"]),
    "generate_ties": (["generate-feeder", "--out", "g", "--ties", "11"], ["n_ties = 11"]),
    "checkpoint_wrong_method": (["simulate", "--policy", "greedy-value", "--checkpoint", "x.pt"], ["--checkpoint"]),
}


@pytest.mark.parametrize("case", sorted(VALUE_CASES))
def test_bad_value(case, tmp_path):
    args, needles = VALUE_CASES[case]
    assert_one_line_error(run_cli(*args, cwd=tmp_path), *needles)
    assert not (tmp_path / "runs").exists() or not any((tmp_path / "runs").rglob("*.pt"))


# ---------------------------------------------------------------------------------------------- checkpoints
def _corrupt(p: Path) -> None:
    p.write_bytes(os.urandom(2048))


def _malicious(p: Path) -> None:
    class Evil:
        def __reduce__(self):
            return (os.system, (f"touch {p.parent / 'PWNED'}",))

    p.write_bytes(pickle.dumps({"schema_version": 2, "x": Evil()}))


def _forged_size(p: Path) -> None:
    import torch

    from marl_restore.policies import pretrained_path

    from marl_restore.models.checkpoint import feature_layout

    ck = torch.load(pretrained_path("ieee13"), weights_only=True)
    ck["features"] = feature_layout()  # passes the layout check: the size check must catch it
    ck["model_config"] = {**ck["model_config"], "hidden": 30000}
    ck["state_dict"] = {}
    torch.save(ck, p)


def _wrong_schema(p: Path) -> None:
    import torch

    torch.save({"schema_version": 99}, p)


CHECKPOINT_CASES = {"corrupt": (_corrupt, "cannot be read"), "malicious_pickle": (_malicious, "cannot be read"),
                    "forged_size": (_forged_size, "hidden = 30000"), "wrong_schema": (_wrong_schema, "schema_version")}


@pytest.mark.parametrize("case", sorted(CHECKPOINT_CASES))
@pytest.mark.parametrize("cmd", ["simulate", "eval"])
def test_bad_checkpoint(case, cmd, tmp_path):
    make, needle = CHECKPOINT_CASES[case]
    ck = tmp_path / "bad.pt"
    make(ck)
    args = (["simulate", "--policy", "mappo"] if cmd == "simulate"
            else ["eval", "--methods", "mappo", "--scenarios", "1", "--out", tmp_path / "out"])
    assert_one_line_error(run_cli(*args, "--checkpoint", ck, cwd=tmp_path), needle)
    assert not (tmp_path / "PWNED").exists()  # the pickle was never executed
    assert not (tmp_path / "out" / "results.csv").exists()


def test_a_learned_policy_on_a_folder_feeder_without_checkpoint(tmp_path):
    f = feeder_copy(tmp_path, "myfeeder")
    _settings("name", "myfeeder")(f)
    # no imitation policy ships for it (nor a many-feeder one): a one-line error says what to give
    line = assert_one_line_error(run_cli("simulate", "--feeder", f, "--policy", "imitation", cwd=tmp_path),
                                 "--checkpoint PATH", "myfeeder")
    assert "checkpoint=PATH" not in line
    # mappo falls back to the shipped many-feeder policy, multi.pt
    res = run_cli("simulate", "--feeder", f, "--policy", "mappo", "--crews", "2", "--horizon-h", "24", cwd=tmp_path)
    assert res.returncode == 0, res.stderr


# ---------------------------------------------------------------------------------------------- replays
@pytest.fixture(scope="module")
def good_replay(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("rep")
    res = run_cli("simulate", "--feeder", "ieee13", "--crews", "2", "--horizon-h", "24", "--policy", "greedy-value",
                  "--record", d / "ep.jsonl", cwd=d)
    assert res.returncode == 0, res.stderr
    return d / "ep.jsonl"


def _replay_edit(kind: str, src: Path, dst: Path) -> None:
    lines = src.read_text().splitlines()
    if kind == "not_utf8":
        dst.write_bytes(b"\xff\xfe" + src.read_bytes())
    elif kind == "gzip":
        dst.write_bytes(gzip.compress(src.read_bytes()))
    elif kind == "no_feeder":
        head = json.loads(lines[0])
        head.pop("feeder")
        dst.write_text("\n".join([json.dumps(head)] + lines[1:]) + "\n")
    elif kind == "string_number":
        rec = json.loads(lines[3])
        rec["t_h"] = "soon"
        dst.write_text("\n".join(lines[:3] + [json.dumps(rec)] + lines[4:]) + "\n")
    elif kind == "truncated":
        dst.write_text("\n".join(lines[:-1]) + "\n")
    elif kind == "not_json":
        dst.write_text("\n".join(lines[:2] + ["{oops"] + lines[3:]) + "\n")


REPLAY_CASES = {"not_utf8": "not UTF-8", "gzip": "gzip", "no_feeder": "lacks 'feeder'",
                "string_number": "line 4: 't_h'", "truncated": "truncated", "not_json": "line 3: not valid JSON"}


@pytest.mark.parametrize("case", sorted(REPLAY_CASES))
def test_bad_replay(case, good_replay, tmp_path):
    bad = tmp_path / "bad.jsonl"
    _replay_edit(case, good_replay, bad)
    assert_one_line_error(run_cli("replay", bad, cwd=tmp_path), REPLAY_CASES[case])


def test_replay_at_nan_and_missing_file(good_replay, tmp_path):
    assert_one_line_error(run_cli("replay", good_replay, "--at", "nan", cwd=tmp_path), "--at")
    assert_one_line_error(run_cli("replay", tmp_path / "none.jsonl", cwd=tmp_path), "does not exist")


# ---------------------------------------------------------------------------------------------- output paths
def test_unusable_output_paths(tmp_path):
    blocker = tmp_path / "afile"
    blocker.write_text("x")
    assert_one_line_error(run_cli("simulate", "--record", blocker / "ep.jsonl", cwd=tmp_path), "--record",
                          "is a file")
    assert_one_line_error(run_cli("scenario", "--plot", blocker / "map.png", cwd=tmp_path), "--plot")
    assert_one_line_error(run_cli("eval", "--scenarios", "1", "--out", blocker, cwd=tmp_path), "--out")
    assert_one_line_error(run_cli("eval", "--scenarios", "1", "--record-dir", blocker / "r", cwd=tmp_path),
                          "--record-dir")
    assert blocker.read_text() == "x" and no_temp_files(tmp_path)
