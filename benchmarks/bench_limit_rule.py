"""What the ``no-worse`` limit rule changes: every method on the same storms under both rules.

Under ``limit_rule="strict"`` (0.7 and earlier) a closing or a re-fusing is refused unless the lit
part ends within the LinDistFlow limits. Where the lit part is already outside them (a lightly
loaded part behind a fixed-tap regulator above ``v_max_pu`` 1.07, as on the generated feeders with
``--regulators`` once a sectionalizer is open), no closing is possible at all, even one that
brings the voltage down, and the area behind it stays dark to the end of the episode.
``"no-worse"`` (0.8 default) also allows an operation that makes no violation worse.

For each case (feeder, K, storms) this prints, per method, the total and median ENS under both
rules, the storms whose ENS differs, and the paired Wilcoxon p of the difference:

    python benchmarks/bench_limit_rule.py --case ieee13:6:300 --case ieee123:12:100 \\
        --case feeders/gen201:12:10 --methods greedy-value,switch-greedy,mappo
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import pandas as pd

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.stats import _wilcoxon_p, paired_differences


def run_case(feeder: str, crews: int, n: int, methods: tuple[str, ...], workers: int, checkpoint: str | None):
    opts = {"mappo": {"checkpoint": checkpoint}} if checkpoint and "mappo" in methods else {}
    out = {}
    for rule in ("strict", "no-worse"):
        cfg = EvalConfig(feeder=feeder, n_crews=crews, methods=methods, n_scenarios=n, workers=workers,
                         limit_rule=rule, policy_options=opts)
        t0 = time.perf_counter()
        out[rule] = evaluate(cfg, progress=True, title=f"{feeder} K={crews} {rule}")
        print(f"{feeder} K={crews} {rule}: {time.perf_counter() - t0:.0f} s")
    rows = []
    for m in methods:
        a = out["strict"][out["strict"].method == m].set_index("seed")
        b = out["no-worse"][out["no-worse"].method == m].set_index("seed").loc[a.index]
        d = paired_differences(b.ens_mwh.to_numpy(), a.ens_mwh.to_numpy())
        rows.append({"feeder": feeder, "K": crews, "method": m, "n": len(a),
                     "ENS strict": a.ens_mwh.sum(), "ENS no-worse": b.ens_mwh.sum(),
                     "median strict": a.ens_mwh.median(), "median no-worse": b.ens_mwh.median(),
                     "storms changed": int(np.count_nonzero(d)), "better": int((d < 0).sum()),
                     "worse": int((d > 0).sum()), "p": _wilcoxon_p(d),
                     "switch ops strict": int(a.switch_ops.sum()), "switch ops no-worse": int(b.switch_ops.sum())})
    return pd.DataFrame(rows)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", action="append", required=True, help="feeder:K:storms (repeatable)")
    ap.add_argument("--methods", default="greedy-value,switch-greedy,mappo")
    ap.add_argument("--checkpoint", default=None, help="checkpoint of the mappo method (default: the shipped one)")
    ap.add_argument("--workers", type=int, default=2)
    a = ap.parse_args()
    methods = tuple(a.methods.split(","))
    tables = []
    for case in a.case:
        try:
            feeder, k, n = case.rsplit(":", 2)
            k, n = int(k), int(n)
        except ValueError:
            raise SystemExit(f"--case {case!r}: expected feeder:K:storms, e.g. ieee13:6:300")
        tables.append(run_case(feeder, k, n, methods, a.workers, a.checkpoint))
        with pd.option_context("display.width", 200, "display.max_columns", 30, "display.float_format", "{:,.2f}".format):
            print(pd.concat(tables).to_string(index=False))


if __name__ == "__main__":
    main()
