"""Summary statistics of evaluation results: median [IQR] tables, paired tests, IQM with bootstrap CIs.

All functions take the frame returned by :func:`marl_restore.eval.runner.evaluate` (one row per
method and scenario). Groups keep their order of first appearance (the method order of the run).
"""

from __future__ import annotations

import itertools
import math
from typing import Sequence

import numpy as np
import pandas as pd
from scipy import stats as _st

from ..policies.episode import METRIC

__all__ = ["SUMMARY_METRICS", "GAP_METRIC", "summary_table", "formatted_summary", "per_family_table", "per_feeder_table",
           "paired_comparison", "paired_differences", "format_paired", "TIE_ATOL", "TIE_RTOL", "iqm", "iqm_bootstrap_ci", "iqm_table", "fmt_num",
           "paired_median_diff_ci",
           "SCENARIO_KEYS"]

#: (column, header) of the summary table, as in Table II of the paper (plus replans and violations)
#: the column :func:`marl_restore.eval.evaluate` adds when ``hindsight`` runs: ENS minus the scenario's bound
GAP_METRIC = ("gap_to_bound_mwh", "Gap to bound (MWh)")
SUMMARY_METRICS: tuple[tuple[str, str], ...] = ((METRIC["ens_mwh"].name, METRIC["ens_mwh"].header), GAP_METRIC) + tuple(
    (m, METRIC[m].header) for m in ("crit_t95_min", "crit_out_h", "travel_km", "runtime_ms_per_replan", "replans", "violations"))

#: columns that identify one scenario (rows of different methods pair on these)
SCENARIO_KEYS = ("feeder", "n_crews", "family", "seed")


def _as_tuple(by) -> tuple[str, ...]:
    return (by,) if isinstance(by, str) else tuple(by)


def summary_table(df: pd.DataFrame, by: Sequence[str] | str = ("method",),
                  metrics: Sequence[tuple[str, str]] = SUMMARY_METRICS) -> pd.DataFrame:
    """Median and 25th/75th percentiles of each metric per group (NaNs skipped).

    Returns one row per group (index: the ``by`` columns), columns ``n`` and, for each metric
    column ``m``, ``m_median``, ``m_q25``, ``m_q75``. The header of each metric is kept in
    ``result.attrs["headers"]`` (``{m: header}``) for :func:`formatted_summary`.
    """
    by = _as_tuple(by)
    metrics = [(c, h) for c, h in metrics if c in df.columns]
    rows = []
    for key, g in df.groupby(list(by), sort=False):
        key = key if isinstance(key, tuple) else (key,)
        row = dict(zip(by, key))
        row["n"] = int(len(g))
        for col, _ in metrics:
            x = pd.to_numeric(g[col], errors="coerce").to_numpy(float)
            x = x[np.isfinite(x)]
            q25, med, q75 = np.quantile(x, [0.25, 0.5, 0.75]) if len(x) else (np.nan,) * 3
            row[f"{col}_median"] = float(med)
            row[f"{col}_q25"] = float(q25)
            row[f"{col}_q75"] = float(q75)
        rows.append(row)
    out = pd.DataFrame(rows)
    if len(out):
        out = out.set_index(list(by))
    out.attrs["headers"] = dict(metrics)
    return out


def fmt_num(x: float) -> str:
    """Compact number: 3 significant figures, ``k`` above 10 000, ``-`` for NaN."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    x = float(x)
    if abs(x) >= 10_000:
        return f"{x / 1000:.3g}k" if abs(x) < 1e6 else f"{x / 1000:.0f}k"
    if abs(x) >= 100 or x == int(x):
        return f"{x:.0f}"
    return f"{x:.3g}"


def formatted_summary(summary: pd.DataFrame) -> pd.DataFrame:
    """The table of :func:`summary_table` as strings ``median [q25-q75]`` under readable headers."""
    headers = summary.attrs.get("headers") or {}
    if not headers:  # infer from the column names
        headers = {c[: -len("_median")]: c[: -len("_median")] for c in summary.columns if c.endswith("_median")}
    out = pd.DataFrame(index=summary.index)
    for col, head in headers.items():
        out[head] = [("-" if math.isnan(m) else f"{fmt_num(m)} [{fmt_num(a)}-{fmt_num(b)}]") for m, a, b in
                     zip(summary[f"{col}_median"], summary[f"{col}_q25"], summary[f"{col}_q75"])]
    if "n" in summary.columns:
        out["n"] = summary["n"].astype(int).astype(str)
    return out


def per_family_table(df: pd.DataFrame, **kw) -> pd.DataFrame:
    """:func:`summary_table` per (family, method)."""
    return summary_table(df, by=("family", "method"), **kw)


def per_feeder_table(df: pd.DataFrame, **kw) -> pd.DataFrame:
    """:func:`summary_table` per (feeder, n_crews, method)."""
    return summary_table(df, by=("feeder", "n_crews", "method"), **kw)


#: paired differences within ``max(TIE_ATOL, TIE_RTOL * |value|)`` are ties (1 Wh of ENS; float noise
#: between two methods that made the same decisions is ~1e-13 MWh)
TIE_ATOL = 1e-6
TIE_RTOL = 1e-9


def paired_differences(a: np.ndarray, b: np.ndarray, atol: float = TIE_ATOL, rtol: float = TIE_RTOL) -> np.ndarray:
    """``a - b`` with differences within the tie tolerance set to exactly 0."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = a - b
    tol = np.maximum(atol, rtol * np.maximum(np.abs(a), np.abs(b)))
    return np.where(np.abs(d) <= tol, 0.0, d)


def _wilcoxon_p(d: np.ndarray) -> float:
    """Two-sided Wilcoxon signed-rank p of paired differences (ties, i.e. zeros, dropped); 1.0 when all tie."""
    d = d[np.isfinite(d)]
    if len(d) == 0:
        return float("nan")
    if np.all(d == 0):
        return 1.0
    try:
        return float(_st.wilcoxon(d, zero_method="wilcox").pvalue)
    except ValueError:
        return 1.0


def paired_comparison(df: pd.DataFrame, metric: str = "ens_mwh", methods: Sequence[str] | None = None,
                      atol: float = TIE_ATOL, rtol: float = TIE_RTOL) -> pd.DataFrame:
    """Every pair of methods (A before B in method order, each pair once) on the scenarios both ran.

    Differences within ``max(atol, rtol * |value|)`` count as ties (float noise is not a win).
    Columns: ``a``, ``b``, ``metric``, ``n`` (paired scenarios with finite values),
    ``median_diff`` (median of A - B), ``p_value`` (two-sided Wilcoxon signed-rank on A - B, ties
    dropped; 1.0 when all tie), ``a_beats_b`` (share of scenarios with A lower), ``b_beats_a``, ``ties``.
    """
    keys = [k for k in SCENARIO_KEYS if k in df.columns]
    if methods is None:
        methods = list(dict.fromkeys(df["method"]))
    wide = df.pivot_table(index=keys, columns="method", values=metric, aggfunc="first", dropna=False)
    rows = []
    for a, b in itertools.combinations(methods, 2):
        if a not in wide.columns or b not in wide.columns:
            continue
        pair = wide[[a, b]].astype(float).dropna()
        d = paired_differences(pair[a].to_numpy(), pair[b].to_numpy(), atol, rtol)
        n = len(d)
        rows.append({
            "a": a, "b": b, "metric": metric, "n": n,
            "median_diff": float(np.median(d)) if n else float("nan"),
            "p_value": _wilcoxon_p(d),
            "a_beats_b": float(np.mean(d < 0)) if n else float("nan"),
            "b_beats_a": float(np.mean(d > 0)) if n else float("nan"),
            "ties": float(np.mean(d == 0)) if n else float("nan"),
        })
    return pd.DataFrame(rows, columns=["a", "b", "metric", "n", "median_diff", "p_value", "a_beats_b",
                                       "b_beats_a", "ties"])


def format_paired(pc: pd.DataFrame) -> pd.DataFrame:
    """:func:`paired_comparison` with readable strings (wins, losses and ties of A against B)."""
    def pct(v):
        return "-" if not np.isfinite(v) else f"{100 * v:.0f}%"

    return pd.DataFrame({
        "A": pc["a"], "B": pc["b"], "n": pc["n"].astype(str),
        "median A-B": [fmt_num(v) for v in pc["median_diff"]],
        "Wilcoxon p": [("-" if not np.isfinite(p) else f"{p:.3g}") for p in pc["p_value"]],
        "A better": [pct(v) for v in pc["a_beats_b"]],
        "B better": [pct(v) for v in pc["b_beats_a"]],
        "ties": [pct(v) for v in pc["ties"]],
    })


def iqm(x) -> float:
    """Interquartile mean: the mean of the middle 50 % (``trim_mean(x, 0.25)``; NaNs dropped)."""
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return float("nan")
    return float(_st.trim_mean(x, 0.25))


def iqm_bootstrap_ci(x, n_boot: int = 2000, alpha: float = 0.05, seed: int = 0) -> tuple[float, float]:
    """Percentile-bootstrap ``(lo, hi)`` confidence interval of :func:`iqm`, resampling scenarios."""
    x = np.asarray(x, dtype=float).ravel()
    x = x[np.isfinite(x)]
    if len(x) == 0:
        return float("nan"), float("nan")
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, len(x), size=(int(n_boot), len(x)))
    boots = _st.trim_mean(x[idx], 0.25, axis=1)
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return float(lo), float(hi)


def paired_median_diff_ci(a, b, n_boot: int = 4000, alpha: float = 0.05, seed: int = 0) -> tuple[float, float, float]:
    """``(median(a) - median(b), lo, hi)``: the difference of two methods' medians over the same
    scenarios, with a percentile-bootstrap CI that resamples scenarios jointly (both methods keep
    their pairing). Scenarios where either value is NaN are dropped.

    A median over storms can sit where the distribution is thin (critical t95 on ieee13 jumps
    from about 800 to 2,500 min between its 40th and 60th percentiles), so two policies' medians
    can differ by tens of minutes while the CI spans hundreds: this says whether a ranking on it
    means anything.
    """
    a, b = np.asarray(a, dtype=float).ravel(), np.asarray(b, dtype=float).ravel()
    if a.shape != b.shape:
        raise ValueError(f"paired_median_diff_ci: a has {a.size} values and b {b.size}; they must pair")
    keep = np.isfinite(a) & np.isfinite(b)
    a, b = a[keep], b[keep]
    if len(a) == 0:
        return float("nan"), float("nan"), float("nan")
    idx = np.random.default_rng(seed).integers(0, len(a), size=(int(n_boot), len(a)))
    boots = np.median(a[idx], axis=1) - np.median(b[idx], axis=1)
    lo, hi = np.quantile(boots, [alpha / 2, 1 - alpha / 2])
    return float(np.median(a) - np.median(b)), float(lo), float(hi)


def iqm_table(df: pd.DataFrame, metric: str = "ens_mwh", by: Sequence[str] | str = ("method",),
              n_boot: int = 2000, alpha: float = 0.05, seed: int = 0) -> pd.DataFrame:
    """IQM and its bootstrap CI per group: columns ``n``, ``iqm``, ``ci_lo``, ``ci_hi``, ``IQM [CI]``."""
    by = _as_tuple(by)
    rows = []
    for key, g in df.groupby(list(by), sort=False):
        key = key if isinstance(key, tuple) else (key,)
        x = pd.to_numeric(g[metric], errors="coerce").to_numpy(float)
        lo, hi = iqm_bootstrap_ci(x, n_boot=n_boot, alpha=alpha, seed=seed)
        v = iqm(x)
        rows.append({**dict(zip(by, key)), "n": int(len(g)), "iqm": v, "ci_lo": lo, "ci_hi": hi,
                     f"IQM [{100 * (1 - alpha):.0f}% CI]": f"{fmt_num(v)} [{fmt_num(lo)}-{fmt_num(hi)}]"})
    out = pd.DataFrame(rows)
    return out.set_index(list(by)) if len(out) else out
