"""Zero-shot transfer of the shipped checkpoints between the 13- and 123-bus feeders.

Each checkpoint is evaluated in-domain and on the other feeder against the heuristics, on the same
mixed test scenarios. Fine-tuned checkpoints can be added with --extra NAME=PATH@FEEDER.

    python benchmarks/bench_transfer.py [--scenarios 100]
"""

from __future__ import annotations

import argparse
import os
from importlib import resources

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.stats import summary_table

CASES = (("ieee13", 6), ("ieee123", 12))


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--extra", action="append", default=[], help="label=checkpoint.pt (evaluated on both feeders)")
    args = ap.parse_args()
    root = resources.files("marl_restore.models") / "pretrained"
    checkpoints = {f"trained on {n}": str(root / f"{n}.pt") for n, _ in CASES if (root / f"{n}.pt").is_file()}
    for item in args.extra:
        label, path = item.split("=", 1)
        checkpoints[label] = path
    print(f"{'policy':24s} {'evaluated on':12s} {'ENS median [IQR] (MWh)':>26s} {'crit t95 (min)':>15s}")
    for feeder, k in CASES:
        base = evaluate(EvalConfig(feeder=feeder, n_crews=k, methods=("greedy-value", "travel-aware", "switch-greedy"),
                                   n_scenarios=args.scenarios, workers=args.workers), progress=False)
        s = summary_table(base)
        for m in ("greedy-value", "travel-aware", "switch-greedy"):
            print(f"{m:24s} {feeder:12s} {s.loc[m, 'ens_mwh_median']:10.1f} [{s.loc[m, 'ens_mwh_q25']:.1f}-"
                  f"{s.loc[m, 'ens_mwh_q75']:.1f}] {s.loc[m, 'crit_t95_min_median']:15.0f}")
        for label, path in checkpoints.items():
            os.environ["MARL_RESTORE_CHECKPOINT"] = path
            df = evaluate(EvalConfig(feeder=feeder, n_crews=k, methods=("mappo",), n_scenarios=args.scenarios,
                                     workers=args.workers), progress=False)
            s = summary_table(df)
            print(f"{label:24s} {feeder:12s} {s.loc['mappo', 'ens_mwh_median']:10.1f} [{s.loc['mappo', 'ens_mwh_q25']:.1f}-"
                  f"{s.loc['mappo', 'ens_mwh_q75']:.1f}] {s.loc['mappo', 'crit_t95_min_median']:15.0f}")
        os.environ.pop("MARL_RESTORE_CHECKPOINT", None)


if __name__ == "__main__":
    main()
