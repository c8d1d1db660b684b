"""How much do dispatch decisions matter? Heuristics, the hindsight incumbent and the hindsight bound.

On the mixed test scenarios of each feeder (ieee13 K=6, ieee123 K=12, the default fleet mix and
rules) it runs ``random``, ``greedy-value``, ``travel-aware``, ``switch-greedy`` and the hindsight
incumbent, and takes the hindsight bound (:mod:`marl_restore.opt.hindsight`) of every scenario;
it prints median and total ENS and the median critical-load t95 per method, and the two gaps the
operations-v2 issue asks for:

* ``greedy-value`` against ``random`` on median ENS (target: at least 20 % below);
* the incumbent against the best heuristic on total ENS (target: at least 20 % below).

A box plot of the ENS per method goes to ``--plot``.

    python benchmarks/bench_headroom.py --scenarios 100            # both feeders (about an hour)
    python benchmarks/bench_headroom.py --feeders ieee13 --scenarios 20
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
import pandas as pd

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.report import box_plots
from marl_restore.eval.runner import BOUND_METHOD
from marl_restore.workers import set_torch_threads

METHODS = ("random", "greedy-value", "travel-aware", "switch-greedy", "hindsight")
HEURISTICS = ("greedy-value", "travel-aware", "switch-greedy")
CREWS = {"ieee13": 6, "ieee123": 12}


def run(feeder: str, K: int, n: int, workers: int) -> pd.DataFrame:
    cfg = EvalConfig(feeder=feeder, n_crews=K, methods=METHODS, family="mixed", n_scenarios=n, split="test",
                     workers=workers)
    return evaluate(cfg, progress=True)


def report(feeder: str, K: int, df: pd.DataFrame) -> dict:
    n = int((df["method"] == "random").sum())
    print(f"\n{feeder}, K={K}, default fleet, {n} mixed test scenarios")
    print(f"{'method':16s} {'median ENS':>11s} {'total ENS':>10s} {'median crit t95':>16s} {'median gap':>11s}")
    out = {}
    for m in list(METHODS) + [BOUND_METHOD]:
        g = df[df["method"] == m]
        ens = g["ens_mwh"].to_numpy(float)
        t95 = pd.to_numeric(g["crit_t95_min"], errors="coerce").to_numpy(float)
        gap = g["gap_to_bound_mwh"].to_numpy(float)
        out[m] = {"median": float(np.median(ens)), "total": float(ens.sum()),
                  "t95": float(np.nanmedian(t95)) if np.isfinite(t95).any() else float("nan")}
        print(f"{m:16s} {out[m]['median']:11.1f} {out[m]['total']:10.0f} {out[m]['t95']:16.0f} "
              f"{np.median(gap):11.1f}")
    best = min(HEURISTICS, key=lambda m: out[m]["total"])
    g_vs_r = 100 * (1 - out["greedy-value"]["median"] / max(out["random"]["median"], 1e-9))
    i_vs_h = 100 * (1 - out["hindsight"]["total"] / max(out[best]["total"], 1e-9))
    b_vs_h = 100 * (1 - out[BOUND_METHOD]["total"] / max(out[best]["total"], 1e-9))
    print(f"greedy-value vs random, median ENS: {g_vs_r:.1f} % below (target >= 20 %)")
    print(f"hindsight incumbent vs best heuristic ({best}), total ENS: {i_vs_h:.1f} % below (target >= 20 %)")
    print(f"hindsight bound vs best heuristic, total ENS: {b_vs_h:.1f} % below")
    chosen = df.loc[df["method"] == "hindsight", "hindsight_schedule"].value_counts()
    print("incumbent schedule chosen: " + ", ".join(f"{k} {v}" for k, v in chosen.items()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feeders", default="ieee13,ieee123")
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", type=Path, default=Path("runs/headroom"), help="results.csv and box plots per feeder")
    args = ap.parse_args()
    set_torch_threads(1)
    args.out.mkdir(parents=True, exist_ok=True)
    for feeder in args.feeders.split(","):
        K = CREWS.get(feeder, 6)
        t0 = time.perf_counter()
        df = run(feeder, K, args.scenarios, args.workers)
        df.to_csv(args.out / f"{feeder}_K{K}.csv", index=False)
        report(feeder, K, df)
        box_plots(df, args.out / f"{feeder}_K{K}.png", title=f"{feeder}, K={K}: heuristics, incumbent, bound")
        print(f"({time.perf_counter() - t0:.0f} s; {args.out / f'{feeder}_K{K}.csv'})")


if __name__ == "__main__":
    main()
