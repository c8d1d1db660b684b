"""Tables (rich and markdown) and box plots of evaluation results."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Sequence

import numpy as np
import pandas as pd
from rich.console import Console
from rich.table import Table

from .._atomic import atomic_open
from ..policies.episode import METRIC, TIMING_METRICS
from .stats import formatted_summary

__all__ = ["format_table", "format_frame", "render_text", "to_markdown", "box_plots", "BOX_METRICS"]

#: (column, axis label, log scale) of the box plots
BOX_METRICS: tuple[tuple[str, str, bool], ...] = tuple(
    (m, METRIC[m].header, m in TIMING_METRICS) for m in ("ens_mwh", "crit_t95_min", "travel_km", "runtime_ms_per_replan"))


def _flat(frame: pd.DataFrame) -> pd.DataFrame:
    """Index levels become leading columns (so group names show in the table)."""
    if isinstance(frame.index, pd.RangeIndex) or frame.index.names == [None]:
        return frame.reset_index(drop=True)
    return frame.reset_index()


def to_markdown(frame: pd.DataFrame) -> str:
    """A GitHub-style markdown table of a frame of strings (index levels as leading columns)."""
    f = _flat(frame).astype(str)

    def cell(v: str) -> str:
        return str(v).replace("|", "\\|").replace("\r\n", "<br>").replace("\n", "<br>")

    head = [cell(c) for c in f.columns]
    esc = [[cell(v) for v in row] for row in f.to_numpy().tolist()]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join([" --- "] * len(head)) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in esc]
    return "\n".join(lines)


def format_frame(frame: pd.DataFrame, title: str | None = None) -> tuple[Table, str]:
    """Any frame as ``(rich Table, markdown string)`` (values shown with ``str``)."""
    f = _flat(frame)
    t = Table(title=title, show_lines=False)
    for k, c in enumerate(f.columns):
        t.add_column(str(c), justify="left" if k == 0 or f[c].dtype == object else "right")
    for row in f.astype(str).to_numpy().tolist():
        t.add_row(*row)
    return t, to_markdown(f)


def format_table(summary: pd.DataFrame, title: str | None = None) -> tuple[Table, str]:
    """A summary table as ``(rich Table, markdown string)``.

    Accepts the numeric table of :func:`marl_restore.eval.stats.summary_table` (formatted as
    ``median [q25-q75]``) or an already formatted frame of strings.
    """
    if any(str(c).endswith("_median") for c in summary.columns):
        summary = formatted_summary(summary)
    return format_frame(summary, title=title)


def render_text(table: Table, width: int = 160) -> str:
    """Plain text of a rich Table (no colour codes)."""
    buf = io.StringIO()
    Console(file=buf, width=width, color_system=None, force_terminal=False).print(table)
    return buf.getvalue()


def box_plots(df: pd.DataFrame, path: str | Path,
              metrics: Sequence[tuple[str, str, bool]] = BOX_METRICS, title: str | None = None) -> Path:
    """One PNG with a box plot per metric (ENS, crit t95, travel, runtime per replan) by method."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: matplotlib is slow to import
    from matplotlib.figure import Figure  # lazy: as above

    path = Path(path)
    metrics = [m for m in metrics if m[0] in df.columns]
    methods = list(dict.fromkeys(df["method"]))
    ncol = 2 if len(metrics) > 1 else 1
    nrow = max(1, int(np.ceil(len(metrics) / ncol)))
    fig = Figure(figsize=(max(6.0, 1.3 * len(methods) * ncol + 2), 3.6 * nrow))
    FigureCanvasAgg(fig)
    for k, (col, label, log) in enumerate(metrics):
        ax = fig.add_subplot(nrow, ncol, k + 1)
        data = []
        for m in methods:
            x = pd.to_numeric(df.loc[df["method"] == m, col], errors="coerce").to_numpy(float)
            x = x[np.isfinite(x)]
            if log:
                x = x[x > 0]
            data.append(x if len(x) else np.array([np.nan]))
        ax.boxplot(data, showfliers=True)
        ax.set_xticks(range(1, len(methods) + 1))
        ax.set_xticklabels(methods, rotation=20, ha="right")
        ax.set_ylabel(label)
        if log and any(np.isfinite(d).any() for d in data):
            ax.set_yscale("log")
        ax.grid(True, axis="y", alpha=0.3)
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=120, format="png")
    return path
