"""The rolling MILP against the heuristics, the learned policies and the hindsight bound; and its
quality against its per-replan time cap.

``acceptance`` runs ``milp`` (1 s cap), ``greedy-value``, ``travel-aware``, ``switch-greedy``,
``mappo`` and ``imitation`` on the first ``--scenarios`` mixed test scenarios of ieee123 with K=12
and prints, per method, median and total ENS, median critical t95, runtime per replan and the gap
of total ENS to the total hindsight bound; then the issue's figures: ``milp`` against the best
heuristic (median and total ENS, paired Wilcoxon p), the ratio of ``milp`` to ``mappo`` runtime per
replan, and ``imitation`` against ``milp`` and the heuristics. The bound comes from ``--bound CSV``
(rows of method ``hindsight-bound`` of an earlier run of the same scenarios, such as
``bench_headroom.py``'s CSV: they are paired on seed and family, and the greedy-value ENS of both
runs must agree, which proves the scenarios are the same) or is computed with ``--hindsight``
(about a minute per ieee123 scenario).

``cap-curve`` runs ``milp`` with each cap of ``--caps`` (default 0.1, 1, 10, 30 s) on the same
scenarios and prints median ENS and runtime per replan per cap, as a table and a PNG.

    python benchmarks/bench_milp.py acceptance --scenarios 100 --bound runs/hr123/ieee123_K12.csv
    python benchmarks/bench_milp.py cap-curve --scenarios 30 --plot runs/milp_caps.png
    python benchmarks/bench_milp.py cap-curve --caps 30 --table runs/milp_caps.csv   # one cap at a time
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import wilcoxon

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.runner import BOUND_METHOD
from marl_restore.workers import set_torch_threads

HEURISTICS = ("greedy-value", "travel-aware", "switch-greedy")
METHODS = ("milp",) + HEURISTICS + ("mappo", "imitation")


def _bound_rows(path: str, df: pd.DataFrame) -> pd.Series:
    """The bound per (seed, family) from an earlier run, checked to be of the same scenarios."""
    old = pd.read_csv(path)
    b = old[old["method"] == BOUND_METHOD].set_index(["seed", "family"])["ens_mwh"]
    g_new = df[df["method"] == "greedy-value"].set_index(["seed", "family"])["ens_mwh"]
    g_old = old[old["method"] == "greedy-value"].set_index(["seed", "family"])["ens_mwh"]
    common = g_new.index.intersection(g_old.index)
    if len(common) < len(g_new) or not np.allclose(g_new[common], g_old[common], rtol=1e-9, atol=1e-9):
        raise SystemExit(f"--bound {path}: not the same scenarios (greedy-value ENS differs or rows are missing)")
    return b


def acceptance(args) -> None:
    methods = tuple(m for m in METHODS if m not in args.skip) + (("hindsight",) if args.hindsight else ())
    cfg = EvalConfig(feeder="ieee123", n_crews=12, methods=methods, family="mixed", n_scenarios=args.scenarios,
                     split="test", workers=args.workers, policy_options={"milp": {"time_limit_s": args.cap}})
    t0 = time.perf_counter()
    df = evaluate(cfg, progress=True)
    wall = time.perf_counter() - t0
    if args.out:
        df.to_csv(args.out, index=False)
    bound = None
    if args.bound:
        bound = _bound_rows(args.bound, df)
    elif args.hindsight:
        bound = df[df["method"] == BOUND_METHOD].set_index(["seed", "family"])["ens_mwh"]
    n = int((df["method"] == "milp").sum())
    print(f"\nieee123, K=12, {n} mixed test scenarios, milp cap {args.cap:g} s; wall time {wall:.0f} s "
          f"({args.workers} workers)")
    print(f"{'method':14s} {'median ENS':>10s} {'total ENS':>10s} {'crit t95':>9s} {'ms/replan':>10s} {'gap to bound':>13s}")
    out = {}
    for m in dict.fromkeys(df["method"]):
        g = df[df["method"] == m].set_index(["seed", "family"])
        ens = g["ens_mwh"]
        rt = pd.to_numeric(g.get("runtime_ms_per_replan"), errors="coerce")
        t95 = pd.to_numeric(g.get("crit_t95_min"), errors="coerce")
        gap = (100 * (ens.sum() / bound[ens.index].sum() - 1)) if bound is not None else float("nan")
        out[m] = {"ens": ens, "median": float(ens.median()), "total": float(ens.sum()),
                  "t95": float(t95.median()), "rt": float(rt.median()), "gap": gap}
        print(f"{m:14s} {out[m]['median']:10.1f} {out[m]['total']:10.0f} {out[m]['t95']:9.0f} "
              f"{out[m]['rt']:10.3f} {gap:12.1f}%")
    if bound is not None:
        print(f"{'bound':14s} {float(bound.median()):10.1f} {float(bound.sum()):10.0f}")
    heur = [m for m in HEURISTICS if m in out]
    best_med = min(heur, key=lambda m: out[m]["median"])
    best_tot = min(heur, key=lambda m: out[m]["total"])

    def p_value(a, b):
        d = out[a]["ens"] - out[b]["ens"][out[a]["ens"].index]
        d = d[np.abs(d) > 1e-9]
        return float(wilcoxon(d).pvalue) if len(d) else 1.0

    m = out["milp"]
    print(f"\nmilp vs best heuristic on median ENS ({best_med}): {m['median']:.1f} vs {out[best_med]['median']:.1f} "
          f"= {100 * (m['median'] / out[best_med]['median'] - 1):+.1f} % (target -10 %)")
    print(f"milp vs best heuristic on total ENS ({best_tot}): {m['total']:.0f} vs {out[best_tot]['total']:.0f} "
          f"= {100 * (m['total'] / out[best_tot]['total'] - 1):+.1f} %; paired Wilcoxon p = {p_value('milp', best_tot):.2g}")
    if "mappo" in out:
        print(f"runtime per replan, milp / mappo (medians): {m['rt']:.2f} / {out['mappo']['rt']:.2f} ms "
              f"= {m['rt'] / max(out['mappo']['rt'], 1e-9):.1f}x (paper: about 2000x)")
    if "imitation" in out:
        im = out["imitation"]
        print(f"imitation: median {im['median']:.1f} (milp {m['median']:.1f}, {best_med} {out[best_med]['median']:.1f}); "
              f"total {im['total']:.0f} (milp {m['total']:.0f}, {best_tot} {out[best_tot]['total']:.0f}); "
              f"p vs milp {p_value('imitation', 'milp'):.2g}, p vs {best_tot} {p_value('imitation', best_tot):.2g}")


def cap_curve(args) -> None:
    caps = [] if args.plot_only else [float(c) for c in args.caps.split(",")]
    if args.plot_only and not args.table:
        raise SystemExit("--plot-only plots the rows of --table CSV: give --table")
    rows = []
    for cap in caps:
        cfg = EvalConfig(feeder="ieee123", n_crews=12, methods=("milp",), family="mixed", n_scenarios=args.scenarios,
                         split="test", workers=args.workers,
                         policy_options={"milp": {"time_limit_s": cap, "mip_rel_gap": args.gap}})
        t0 = time.perf_counter()
        df = evaluate(cfg, progress=True)
        wall = time.perf_counter() - t0
        rows.append({"cap_s": cap, "median_ens": float(df["ens_mwh"].median()), "total_ens": float(df["ens_mwh"].sum()),
                     "ms_per_replan": float(df["runtime_ms_per_replan"].median()),
                     "solve_ms_mean": float(df["milp_solve_ms_mean"].mean()),
                     "solve_ms_max": float(df["milp_solve_ms_max"].max()),
                     "cap_hits": int(df["milp_cap_hits"].sum()), "solves": int(df["milp_solves"].sum()), "wall_s": wall})
        print(rows[-1], flush=True)
    t = pd.DataFrame(rows, columns=["cap_s", "median_ens", "total_ens", "ms_per_replan", "solve_ms_mean",
                                    "solve_ms_max", "cap_hits", "solves", "wall_s"])
    if args.table:  # merge with the caps an earlier run measured (same scenarios), then plot all
        path = Path(args.table)
        if path.is_file():
            old = pd.read_csv(path)
            t = pd.concat([old[~old["cap_s"].isin(t["cap_s"])], t], ignore_index=True)
        t = t.sort_values("cap_s").reset_index(drop=True)
        path.parent.mkdir(parents=True, exist_ok=True)
        t.to_csv(path, index=False)
    print(f"\nmilp on ieee123 K=12, {args.scenarios} mixed test scenarios, HiGHS gap {args.gap:g}")
    print(t.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    if args.plot:
        from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: matplotlib is slow to import
        from matplotlib.figure import Figure  # lazy: as above

        fig = Figure(figsize=(9, 3.6))
        FigureCanvasAgg(fig)
        ax1, ax2 = fig.add_subplot(1, 2, 1), fig.add_subplot(1, 2, 2)
        ax1.plot(t["cap_s"], t["total_ens"], "o-")
        ax1.set_xscale("log")
        ax1.set_xlabel("time cap per replan (s)")
        ax1.set_ylabel(f"total ENS over the {args.scenarios} storms (MWh)")
        ax2.plot(t["cap_s"], t["ms_per_replan"], "o-", label="median per replan")
        ax2.plot(t["cap_s"], t["solve_ms_max"], "s--", label="slowest replan")
        ax2.set_xscale("log")
        ax2.set_yscale("log")
        ax2.set_xlabel("time cap per replan (s)")
        ax2.set_ylabel("ms")
        ax2.legend()
        for ax in (ax1, ax2):
            ax.grid(True, alpha=0.3)
        fig.suptitle(f"milp quality vs time cap (ieee123 K=12, {args.scenarios} scenarios)")
        fig.tight_layout()
        Path(args.plot).parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(args.plot, dpi=110)
        print(f"plot: {args.plot}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    a = sub.add_parser("acceptance")
    a.add_argument("--scenarios", type=int, default=100)
    a.add_argument("--workers", type=int, default=2)
    a.add_argument("--cap", type=float, default=1.0)
    a.add_argument("--bound", help="CSV with hindsight-bound rows of the same scenarios")
    a.add_argument("--hindsight", action="store_true", help="compute the bound (slow)")
    a.add_argument("--skip", default="", help="comma-separated methods to leave out")
    a.add_argument("--out", help="write the rows here (CSV)")
    c = sub.add_parser("cap-curve")
    c.add_argument("--scenarios", type=int, default=30)
    c.add_argument("--workers", type=int, default=2)
    c.add_argument("--caps", default="0.1,1,10,30")
    c.add_argument("--gap", type=float, default=1e-2, help="HiGHS relative gap (the policy's default)")
    c.add_argument("--plot", default="runs/milp_caps.png")
    c.add_argument("--table", help="CSV of caps measured so far: this run's rows are merged in, and all are plotted")
    c.add_argument("--plot-only", action="store_true", help="run nothing: print and plot the rows of --table")
    args = ap.parse_args()
    set_torch_threads(1)
    if args.cmd == "acceptance":
        args.skip = tuple(s.strip() for s in args.skip.split(",") if s.strip())
        acceptance(args)
    else:
        cap_curve(args)


if __name__ == "__main__":
    main()
