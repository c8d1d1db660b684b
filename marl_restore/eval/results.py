"""Writing an evaluation's outputs: ``results.csv``, ``run.json``, the tables and the box plots.

Every file is written atomically (a reader never sees half a file), and a reused output
folder loses the files of an earlier run that this run does not write again (no stale
``paired_ens.csv`` beside new results).
"""

from __future__ import annotations

import hashlib
import json
import sys
from dataclasses import asdict
from datetime import datetime, timezone
from pathlib import Path

import pandas as pd

from .. import __version__
from .._atomic import atomic_open
from ..grid.loader import builtin_feeders
from . import report, stats
from .config import EvalConfig, scenario_list

__all__ = ["save_results", "OUTPUT_FILES", "feeder_source", "file_sha256"]

#: every file :func:`save_results` may write (the ones a reused folder is cleared of)
OUTPUT_FILES = ("results.csv", "run.json", "summary.md", "by_family.md", "by_feeder.md", "iqm_ens.csv", "iqm_ens.md",
                "paired_ens.csv", "tables.txt", "tables.md", "box_plots.png")


def file_sha256(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def feeder_source(feeder: str) -> str:
    """Where a feeder came from: ``builtin:ieee13`` or the resolved folder path."""
    return f"builtin:{feeder}" if feeder in builtin_feeders() else str(Path(feeder).resolve())


def _write_text(path: Path, text: str) -> Path:
    with atomic_open(path, "w", encoding="utf-8") as fh:
        fh.write(text)
    return path


def _write_csv(path: Path, frame: pd.DataFrame, index: bool) -> Path:
    with atomic_open(path, "w", encoding="utf-8") as fh:
        frame.to_csv(fh, index=index)
    return path


def run_record(df: pd.DataFrame, cfg: EvalConfig) -> dict:
    """The ``run.json`` content: version, configuration, sources (feeder, checkpoints), scenarios."""
    checkpoints = {}
    for method, opts in cfg.policy_options.items():
        ck = opts.get("checkpoint")
        if ck is not None and Path(ck).is_file():
            checkpoints[method] = {"path": str(Path(ck).resolve()), "sha256": file_sha256(ck)}
    return {
        "marl_restore_version": __version__,
        "config": asdict(cfg),
        "feeder_source": feeder_source(cfg.feeder),
        "checkpoints": checkpoints,
        "scenarios": [{"seed": s, "family": f} for s, f in scenario_list(cfg)],
        "argv": list(sys.argv),
        "python": sys.version.split()[0],
        "timestamp": datetime.now(timezone.utc).isoformat(timespec="seconds"),
        "n_rows": int(len(df)),
    }


def save_results(df: pd.DataFrame, cfg: EvalConfig, out_dir: str | Path) -> dict[str, Path]:
    """Write ``results.csv``, ``run.json``, the summary tables (text and markdown) and box plots."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {"results": _write_csv(out / "results.csv", df, index=False)}
    paths["run"] = _write_text(out / "run.json", json.dumps(run_record(df, cfg), indent=2) + "\n")

    tables = {
        "summary": ("Median [25th-75th pct]", stats.summary_table(df)),
        "by_family": ("Per family: median [25th-75th pct]", stats.per_family_table(df)),
        "by_feeder": ("Per feeder: median [25th-75th pct]", stats.per_feeder_table(df)),
    }
    text_parts, md_parts = [], []

    def add(key: str | None, stem: str, title: str, table_and_md) -> None:
        t, md = table_and_md
        text_parts.append(report.render_text(t))
        md_parts.append(f"## {title}\n\n{md}\n")
        if key is not None:
            paths[f"{key}_md"] = _write_text(out / f"{stem}.md", md + "\n")

    for name, (title, tab) in tables.items():
        add(name, name, title, report.format_table(tab, title=title))
    iqm = stats.iqm_table(df, metric="ens_mwh")
    paths["iqm_csv"] = _write_csv(out / "iqm_ens.csv", iqm, index=True)
    title = "ENS (MWh): IQM [95% bootstrap CI]"
    add("iqm", "iqm_ens", title, report.format_frame(iqm.drop(columns=["iqm", "ci_lo", "ci_hi"]), title=title))
    if df["method"].nunique() > 1:
        pc = stats.paired_comparison(df, metric="ens_mwh")
        paths["paired_csv"] = _write_csv(out / "paired_ens.csv", pc, index=False)
        title = "Paired comparison, ENS (MWh)"
        add(None, "", title, report.format_frame(stats.format_paired(pc), title=title))
    paths["tables_txt"] = _write_text(out / "tables.txt", "\n".join(text_parts))
    paths["tables_md"] = _write_text(out / "tables.md", "\n".join(md_parts))
    paths["box_plots"] = report.box_plots(df, out / "box_plots.png")
    written = {p.name for p in paths.values()}
    for name in OUTPUT_FILES:  # an earlier run's file that this run did not write is stale
        if name not in written and (out / name).is_file():
            (out / name).unlink()
    return paths
