"""Quality of the shipped MAPPO policy against the heuristics (the issue's "results to reach").

For each feeder (13-bus K=6, 123-bus K=12) runs mappo, greedy-value and travel-aware on the same
mixed test scenarios and prints median ENS and critical t95, the ENS reduction of mappo against
greedy-value, and the paired Wilcoxon tests.

    python benchmarks/bench_quality.py [--scenarios 300] [--workers 2]
"""

from __future__ import annotations

import argparse
import time

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.stats import paired_comparison, summary_table

CASES = (("ieee13", 6), ("ieee123", 12))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", type=int, default=300)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--methods", default="mappo,greedy-value,travel-aware,switch-greedy")
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    for feeder, k in CASES:
        t0 = time.perf_counter()
        df = evaluate(EvalConfig(feeder=feeder, n_crews=k, methods=methods, family="mixed",
                                 n_scenarios=args.scenarios, split="test", workers=args.workers), progress=True)
        s = summary_table(df)
        print(f"\n{feeder} K={k}, {args.scenarios} mixed test scenarios ({time.perf_counter() - t0:.0f} s)")
        for m in methods:
            print(f"  {m:14s} ENS {s.loc[m, 'ens_mwh_median']:8.1f} MWh [{s.loc[m, 'ens_mwh_q25']:.1f}-"
                  f"{s.loc[m, 'ens_mwh_q75']:.1f}]  crit t95 {s.loc[m, 'crit_t95_min_median']:7.0f} min")
        if "mappo" in methods and "greedy-value" in methods:
            red = 100 * (1 - s.loc["mappo", "ens_mwh_median"] / s.loc["greedy-value", "ens_mwh_median"])
            print(f"  median ENS reduction of mappo vs greedy-value: {red:.1f} %")
            for metric in ("ens_mwh", "crit_t95_min"):
                pc = paired_comparison(df, metric)
                for b in [m for m in methods if m != "mappo"]:
                    row = pc[(pc["a"] == "mappo") & (pc["b"] == b)].iloc[0]
                    print(f"  paired {metric:13s} mappo vs {b:13s}: median diff {row['median_diff']:9.2f}, "
                          f"p={row['p_value']:.2g}, mappo better in {100 * row['a_beats_b']:.0f} %")


if __name__ == "__main__":
    main()
