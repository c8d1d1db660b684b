"""Milliseconds per ``sample_scenario`` per feeder and family, and damage statistics.

Run on one core:  taskset -c 0 python benchmarks/bench_scenario.py [--seeds 200]
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from marl_restore.grid import load_feeder
from marl_restore.hazards import FAMILIES, sample_scenario, split_seeds


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=200, help="scenarios per feeder and family")
    args = ap.parse_args()
    print(f"{'feeder':8s} {'family':10s} {'ms/scenario':>11s} {'p50 ms':>7s}  damaged median [IQR]   min-max   "
          f"known@0  roads closed median")
    for name in ("ieee13", "ieee123"):
        feeder = load_feeder(name)
        sample_scenario(feeder, "combined", 0)  # warm caches (components, roads)
        for fam in FAMILIES:
            seeds = split_seeds("train", args.seeds)
            times, dmg, known, roads = [], [], [], []
            for s in seeds:
                t0 = time.perf_counter()
                sc = sample_scenario(feeder, fam, int(s))
                times.append(1000 * (time.perf_counter() - t0))
                dmg.append(sc.n_damaged)
                known.append(len(sc.initial_known))
                roads.append(int(sc.road_closed.sum()))
            q = np.percentile(dmg, [25, 50, 75])
            print(f"{name:8s} {fam:10s} {np.mean(times):11.2f} {np.median(times):7.2f}  "
                  f"{q[1]:5.0f} [{q[0]:.0f}-{q[2]:.0f}]{'':8s} {min(dmg):3d}-{max(dmg):<4d}  {np.median(known):5.0f}"
                  f"    {np.median(roads):.0f} of {feeder.roads.n_edges}")


if __name__ == "__main__":
    main()
