"""The paper's study: every method on the mixed test split of both feeders, crews swept, written as
Tables II-IV (``marl-restore eval --preset paper``).

A :class:`Study` is a list of cells (feeder, K) evaluated with the same methods on the same
scenarios per cell (one :func:`~marl_restore.eval.runner.evaluate` each, with its progress bar and
worker processes). :func:`paper_tables` turns the combined rows into the paper's layout: one row
per method, one column per cell, each entry ``median [25th-75th pct]``:

* Table II: energy not supplied (MWh), and the gap to the hindsight bound;
* Table III: critical-load restoration time t95 (min);
* Table IV: travel (km) and policy runtime per replan (ms).

``paper`` runs under the default (v2) simulator rules, ``paper-rules`` under the paper's own rules
(12 h shifts, line crews, the 0.2 rules: :meth:`~marl_restore.sim.SimConfig.preset`), so that both
model versions can be tabulated.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pandas as pd

from .._atomic import atomic_open
from . import report
from .config import EvalConfig
from .stats import summary_table

__all__ = ["Study", "STUDIES", "study_configs", "paper_tables", "save_study", "gap_table", "parse_cells", "with_methods"]


@dataclass(frozen=True)
class Study:
    """A named sweep. ``cells``: ``(feeder, (K, ...))``; ``milp_preset``: the MILP's time cap
    (:data:`marl_restore.policies.milp.PRESETS`; ``paper``: 30 s per replan)."""

    name: str
    rules: str
    cells: tuple[tuple[str, tuple[int, ...]], ...]
    methods: tuple[str, ...]
    n_scenarios: int = 300
    milp_preset: str = "paper"


_CELLS = (("ieee13", (3, 6, 9)), ("ieee123", (6, 12, 18)))
_METHODS = ("mappo", "milp", "greedy-value", "travel-aware", "imitation", "random", "hindsight")
STUDIES = {
    "paper": Study("paper", "v2", _CELLS, _METHODS),
    "paper-rules": Study("paper-rules", "paper", _CELLS, _METHODS),
}


def study_configs(study: Study, n_scenarios: int | None = None, workers: int = 2, methods=None,
                  milp_cap_s: float | None = None, **kw) -> list[EvalConfig]:
    """One :class:`EvalConfig` per cell (``kw``: any other EvalConfig field, e.g. ``batch_envs``)."""
    methods = tuple(methods or study.methods)
    milp = {"preset": study.milp_preset} if milp_cap_s is None else {"time_limit_s": float(milp_cap_s)}
    out = []
    for feeder, ks in study.cells:
        for k in ks:
            cfg = EvalConfig(feeder=feeder, n_crews=int(k), methods=methods, family="mixed",
                             n_scenarios=int(n_scenarios or study.n_scenarios), split="test", workers=workers,
                             preset=study.rules, policy_options={"milp": milp} if "milp" in methods else {}, **kw)
            out.append(cfg.validate())
    return out


def _cell(feeder: str, k: int) -> str:
    return f"{feeder} K={int(k)}"


def _fmt(med: float, q25: float, q75: float) -> str:
    if not np.isfinite(med):
        return "-"
    digits = 1 if abs(med) >= 10 else 2 if abs(med) >= 1 else 3
    return f"{med:.{digits}f} [{q25:.{digits}f}-{q75:.{digits}f}]"


def _table(df: pd.DataFrame, metric: str) -> pd.DataFrame:
    """Methods x cells of ``median [q25-q75]`` of ``metric`` (a method without the metric: ``-``)."""
    s = summary_table(df, by=("method", "feeder", "n_crews"), metrics=((metric, metric),))
    if "method" not in s.columns:
        s = s.reset_index()
    methods = list(dict.fromkeys(df["method"]))
    cells = list(dict.fromkeys(_cell(f, k) for f, k in zip(df["feeder"], df["n_crews"])))
    out = pd.DataFrame("-", index=pd.Index(methods, name="method"), columns=cells)
    if f"{metric}_median" not in s.columns:
        return out
    for _, r in s.iterrows():
        out.loc[r["method"], _cell(r["feeder"], r["n_crews"])] = _fmt(r[f"{metric}_median"], r[f"{metric}_q25"],
                                                                      r[f"{metric}_q75"])
    return out


def gap_table(df: pd.DataFrame) -> pd.DataFrame:
    """Per method and cell: the gap of total ENS to the total hindsight bound (%) and the median
    per-scenario gap (MWh). Empty without the ``hindsight`` method."""
    if "gap_to_bound_mwh" not in df.columns:
        return pd.DataFrame()
    rows = []
    for (m, f, k), g in df.groupby(["method", "feeder", "n_crews"], sort=False):
        gap = pd.to_numeric(g["gap_to_bound_mwh"], errors="coerce")
        ens = pd.to_numeric(g["ens_mwh"], errors="coerce")
        bound = float((ens - gap).sum())
        rows.append({"method": m, "cell": _cell(f, k),
                     "gap_total_pct": 100.0 * float(gap.sum()) / bound if bound > 0 else np.nan,
                     "gap_median_mwh": float(np.nanmedian(gap)) if gap.notna().any() else np.nan})
    t = pd.DataFrame(rows)
    out = t.pivot(index="method", columns="cell", values="gap_total_pct")
    out = out.reindex(index=list(dict.fromkeys(t["method"])), columns=list(dict.fromkeys(t["cell"])))
    return out.map(lambda v: "-" if not np.isfinite(v) else f"{v:+.1f} %")


def paper_tables(df: pd.DataFrame) -> dict[str, pd.DataFrame]:
    """Tables II-IV (see the module docstring) from the combined rows of a study."""
    tables = {"table2_ens": _table(df, "ens_mwh"), "table3_crit_t95": _table(df, "crit_t95_min"),
              "table4_travel": _table(df, "travel_km"), "table4_runtime": _table(df, "runtime_ms_per_replan")}
    gap = gap_table(df)
    if len(gap):
        tables["table2_gap_to_bound"] = gap
    return tables


TITLES = {"table2_ens": "Table II: energy not supplied (MWh), median [25th-75th pct]",
          "table2_gap_to_bound": "Table II (cont.): gap of total ENS to the total hindsight bound",
          "table3_crit_t95": "Table III: critical-load restoration time t95 (min), median [25th-75th pct]",
          "table4_travel": "Table IV: travel (km), median [25th-75th pct]",
          "table4_runtime": "Table IV (cont.): policy runtime per replan (ms), median [25th-75th pct]"}


def save_study(df: pd.DataFrame, out: str | Path, study: Study, wall_s: float) -> dict[str, Path]:
    """``results.csv`` (all cells), each table as CSV and Markdown, ``tables.md`` (all of them, with
    the wall time) and ``box_plots.png`` (ENS by method, one panel per cell)."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {}
    with atomic_open(out / "results.csv", "w", encoding="utf-8") as fh:
        df.to_csv(fh, index=False)
    paths["results"] = out / "results.csv"
    tables = paper_tables(df)
    md = [f"# Study `{study.name}` (rules `{study.rules}`)", "",
          f"{df.groupby(['feeder', 'n_crews'])['seed'].nunique().min()} scenarios per cell (mixed test split); "
          f"wall time {wall_s:.0f} s.", ""]
    for name, t in tables.items():
        with atomic_open(out / f"{name}.csv", "w", encoding="utf-8") as fh:
            t.to_csv(fh)
        text = report.to_markdown(t.reset_index())
        with atomic_open(out / f"{name}.md", "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
        paths[name] = out / f"{name}.csv"
        md += [f"## {TITLES[name]}", "", text, ""]
    with atomic_open(out / "tables.md", "w", encoding="utf-8") as fh:
        fh.write("\n".join(md))
    paths["tables"] = out / "tables.md"
    paths["box_plots"] = _box_grid(df, out / "box_plots.png", study)
    return paths


def _box_grid(df: pd.DataFrame, path: Path, study: Study) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: matplotlib is slow to import
    from matplotlib.figure import Figure  # lazy: as above

    cells = list(dict.fromkeys(zip(df["feeder"], df["n_crews"])))
    methods = list(dict.fromkeys(df["method"]))
    ncol = min(3, len(cells))
    nrow = int(np.ceil(len(cells) / ncol))
    fig = Figure(figsize=(4.2 * ncol + 1, 3.4 * nrow))
    FigureCanvasAgg(fig)
    for i, (f, k) in enumerate(cells):
        ax = fig.add_subplot(nrow, ncol, i + 1)
        g = df[(df["feeder"] == f) & (df["n_crews"] == k)]
        data = [pd.to_numeric(g.loc[g["method"] == m, "ens_mwh"], errors="coerce").dropna().to_numpy() for m in methods]
        ax.boxplot([d if len(d) else np.array([np.nan]) for d in data], showfliers=False)
        ax.set_xticks(range(1, len(methods) + 1))
        ax.set_xticklabels(methods, rotation=30, ha="right", fontsize=7)
        ax.set_title(_cell(f, k), fontsize=9)
        ax.set_ylabel("ENS (MWh)")
        ax.grid(True, axis="y", alpha=0.3)
    fig.suptitle(f"Study {study.name}: ENS by method")
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=110, format="png")
    return path


def with_methods(study: Study, methods) -> Study:
    """The study with other methods (e.g. without one whose policy does not ship)."""
    return replace(study, methods=tuple(methods))


def parse_cells(text: str, study: Study) -> Study:
    """``"ieee13:3,6;ieee123:12"`` -> the study restricted to those cells (one-line errors)."""
    cells = []
    for part in (p.strip() for p in text.split(";") if p.strip()):
        feeder, _, ks = part.partition(":")
        try:
            k = tuple(int(x) for x in ks.split(",") if x.strip())
        except ValueError:
            raise ValueError(f"--cells {text!r}: {part!r} is not FEEDER:K,K,...") from None
        if not feeder.strip() or not k or min(k) < 1:
            raise ValueError(f"--cells {text!r}: {part!r} is not FEEDER:K,K,... with K >= 1")
        cells.append((feeder.strip(), k))
    if not cells:
        raise ValueError(f"--cells {text!r}: no cell given")
    return replace(study, cells=tuple(cells))
