"""How far apart are two policies' median critical t95? Paired bootstrap CIs and ECDFs, from runs on disk.

The learned-dispatcher issue asks for a better median critical t95 than every teacher. Over storms,
critical t95 is 0 where no critical load went out (about a quarter of the mixed storms on ieee13),
and thinly spread around its median above that, so one or two storms crossing the median move it by
tens of minutes. This script reads evaluation results (``results.csv`` of ``marl-restore eval`` or
``select``), pairs the storms, and prints, for a candidate against each reference:

* both medians, their difference and its paired bootstrap 95 % CI
  (:func:`marl_restore.eval.stats.paired_median_diff_ci`);
* the mean paired difference and the shares of storms better and worse;
* the share of storms where each leaves a critical load out to the end of the episode (t95 at the
  horizon; the horizon is the largest t95 in the file, 168 h by default), and how many of those
  storms the candidate restores.

It draws the empirical CDFs of critical t95 per storm set to ``--plot``, with the medians marked.

    python benchmarks/bench_median_t95.py --plot docs/t95_median_ieee13_064.png \\
        --set test=runs/e13base/results.csv --set validation=runs/confirm2/results.csv \\
        --candidate mappo,pretrained/ieee13 --references milp,travel-aware,greedy-value,switch-greedy

``--candidate`` lists the candidate's name in each set, in the order of the sets (a ``select`` run
names a checkpoint by its file, an ``eval`` run calls it ``mappo``); a reference missing from a set
is skipped there.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pandas as pd

from marl_restore.eval.stats import SCENARIO_KEYS, paired_median_diff_ci


def compare(df: pd.DataFrame, candidate: str, references: list[str]) -> pd.DataFrame:
    """One row per reference present in ``df``: the medians, their difference with its CI, the paired shares."""
    wide = df.pivot_table(index=list(SCENARIO_KEYS), columns="method", values="crit_t95_min", aggfunc="first")
    if candidate not in wide:
        raise SystemExit(f"--candidate {candidate!r}: not a method of this results file (it has "
                         f"{', '.join(map(str, wide.columns))})")
    horizon = float(np.nanmax(wide.to_numpy(float)))  # t95 at the horizon: never restored in the episode
    at_cap = wide >= horizon - 1e-6
    rows = []
    for ref in references:
        if ref not in wide:
            continue
        pair = wide[[candidate, ref]].dropna()
        d, lo, hi = paired_median_diff_ci(pair[candidate], pair[ref])
        diff = pair[candidate] - pair[ref]
        rows.append({"reference": ref, "n": len(pair), "candidate median": pair[candidate].median(),
                     "reference median": pair[ref].median(), "difference": d, "ci_lo": lo, "ci_hi": hi,
                     "mean paired difference": diff.mean(), "better": (diff < 0).mean(), "worse": (diff > 0).mean(),
                     "candidate out all episode": at_cap.loc[pair.index, candidate].mean(),
                     "reference out all episode": at_cap.loc[pair.index, ref].mean(),
                     "of those, candidate restores": int((at_cap.loc[pair.index, ref]
                                                          & ~at_cap.loc[pair.index, candidate]).sum())})
    return pd.DataFrame(rows)


def ecdf_plot(sets: dict[str, pd.DataFrame], candidates: dict[str, str], references: list[str], path: Path) -> None:
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: matplotlib is slow to import
    from matplotlib.figure import Figure  # lazy: as above

    fig = Figure(figsize=(5.5 * len(sets), 4.2))
    FigureCanvasAgg(fig)
    for i, (name, df) in enumerate(sets.items(), 1):
        ax = fig.add_subplot(1, len(sets), i)
        for method in [candidates[name]] + [r for r in references if r in set(df["method"])]:
            t = np.sort(df.loc[df["method"] == method, "crit_t95_min"].dropna().to_numpy(float)) / 60.0
            line, = ax.step(t, np.arange(1, len(t) + 1) / len(t), where="post", lw=1.2,
                            label=f"{method} (median {np.median(t):.1f} h)")
            ax.axvline(np.median(t), color=line.get_color(), lw=0.6, ls=":")
        ax.axhline(0.5, color="grey", lw=0.6)
        ax.set_xlim(0, None)
        ax.set_xlabel("critical t95 per storm (h)")
        ax.set_ylabel("share of storms")
        ax.set_title(f"{name}: {df.groupby('method').size().max()} storms")
        ax.legend(fontsize=7, loc="lower right")
        ax.grid(True, alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--set", action="append", required=True, metavar="NAME=results.csv",
                    help="a set of storms: a name and an evaluation's per-episode results")
    ap.add_argument("--candidate", required=True, help="the candidate's method name in each set, comma-separated")
    ap.add_argument("--references", default="milp,travel-aware,greedy-value,switch-greedy")
    ap.add_argument("--plot", type=Path, default=None, help="write the ECDFs to this PNG")
    args = ap.parse_args()
    sets: dict[str, pd.DataFrame] = {}
    for item in args.set:
        name, sep, file = item.partition("=")
        if not sep or not Path(file).is_file():
            raise SystemExit(f"--set {item!r}: give NAME=an existing results.csv")
        sets[name] = pd.read_csv(file)
    cands = [c.strip() for c in args.candidate.split(",")]
    if len(cands) == 1:
        cands = cands * len(sets)
    if len(cands) != len(sets):
        raise SystemExit(f"--candidate: {len(cands)} names for {len(sets)} sets")
    candidates = dict(zip(sets, cands))
    refs = [r.strip() for r in args.references.split(",") if r.strip()]
    pd.set_option("display.width", 200)
    for name, df in sets.items():
        table = compare(df, candidates[name], refs)
        print(f"\n{name}: {candidates[name]} against each reference, critical t95 (min); "
              "difference = candidate median - reference median, 95 % paired bootstrap CI")
        print(table.to_string(index=False, float_format=lambda v: f"{v:,.2f}" if abs(v) < 1 else f"{v:,.0f}"))
    if args.plot is not None:
        ecdf_plot(sets, candidates, refs, args.plot)
        print(f"\nECDFs in {args.plot}")


if __name__ == "__main__":
    main()
