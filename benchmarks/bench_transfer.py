"""Transfer: learned policies on their own feeders, zero-shot on the other IEEE feeder, and on
procedural feeders held out from training, each paired against ``greedy-value``.

Policies: ``--policy LABEL=CHECKPOINT`` (repeatable; default: the shipped per-feeder ``imitation``
files and ``multi.pt`` where shipped). Cases: ieee13 K=6 and ieee123 K=12 (the 300-storm mixed test
split by default), ``--generated SEEDS`` (feeders written by ``generate-feeder`` with these seeds,
which must not be among the training feeders' seeds; K = ``--generated-crews``) and, with
``--ieee8500 N``, N storms of the IEEE 8500-node feeder with 30 crews.

For each case and policy the table gives median and total ENS, median critical t95, the paired
Wilcoxon p against ``greedy-value`` and the share of storms it wins; zero-shot 13 -> 123 is summed up
as the share of the in-domain gain over ``greedy-value`` (in total ENS) that it keeps.

    python benchmarks/bench_transfer.py [--scenarios 300] [--generated 101,102] [--ieee8500 10]
        [--policy NAME=PATH ...] [--out runs/transfer]
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import pandas as pd

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.report import to_markdown
from marl_restore.eval.stats import paired_comparison
from marl_restore.grid.generate import generate_feeder
from marl_restore.policies.pretrained import pretrained_path

BASELINE = "greedy-value"


def default_policies() -> dict[str, str]:
    out = {}
    for feeder in ("ieee13", "ieee123"):
        p = pretrained_path(feeder, "imitation")
        if p is not None:
            out[f"imitation/{feeder}"] = str(p)
    p = pretrained_path("multi")
    if p is not None:
        out["multi"] = str(p)
    return out


def run_case(feeder: str, k: int, n: int, policies: dict[str, str], workers: int, cache: Path) -> pd.DataFrame:
    name = Path(feeder).name
    path = cache / f"{name}_K{k}_n{n}.csv"
    if path.is_file():
        df = pd.read_csv(path)
        if set(policies) | {BASELINE} <= set(df["method"]):
            return df[df["method"].isin(set(policies) | {BASELINE})]
    common = dict(feeder=feeder, n_crews=k, n_scenarios=n, split="test", workers=workers)
    frames = [evaluate(EvalConfig(methods=(BASELINE,), **common), progress=True)]
    for label, ck in policies.items():
        df = evaluate(EvalConfig(methods=("mappo",), policy_options={"mappo": {"checkpoint": ck}}, **common),
                      progress=True)
        frames.append(df.assign(method=label))
    df = pd.concat(frames, ignore_index=True)
    df = df[df["method"] != "hindsight-bound"].assign(case=f"{name} K={k}")
    df.to_csv(path, index=False)
    return df


def case_rows(df: pd.DataFrame, labels: list[str]) -> list[dict]:
    rows = []
    pc = paired_comparison(df, "ens_mwh", [BASELINE] + labels)
    for m in [BASELINE] + labels:
        d = df[df["method"] == m]
        row = {"case": df["case"].iloc[0], "policy": m, "n": len(d), "median ENS": f"{d['ens_mwh'].median():.2f}",
               "total ENS": f"{d['ens_mwh'].sum():,.0f}", "crit t95 median (min)": f"{d['crit_t95_min'].median():.0f}"}
        if m == BASELINE:
            row.update({"vs greedy-value (total)": "-", "Wilcoxon p": "-", "wins / losses": "-"})
        else:
            r = pc[(pc["a"] == BASELINE) & (pc["b"] == m)].iloc[0]
            gv = df[df["method"] == BASELINE]["ens_mwh"].sum()
            row.update({"vs greedy-value (total)": f"{100 * (d['ens_mwh'].sum() / gv - 1):+.1f} %",
                        "Wilcoxon p": f"{r['p_value']:.2g}",
                        "wins / losses": f"{100 * r['b_beats_a']:.0f}% / {100 * r['a_beats_b']:.0f}%"})
        rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scenarios", type=int, default=300, help="test storms on ieee13")
    ap.add_argument("--scenarios-123", type=int, default=300, help="test storms on ieee123")
    ap.add_argument("--generated", default="101,102", help="generate-feeder seeds held out from training ('' for none)")
    ap.add_argument("--generated-crews", type=int, default=8)
    ap.add_argument("--generated-scenarios", type=int, default=100)
    ap.add_argument("--ieee8500", type=int, default=0, help="storms on ieee8500 with 30 crews (0: skip)")
    ap.add_argument("--policy", action="append", default=[], help="LABEL=checkpoint.pt (repeatable)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/transfer")
    args = ap.parse_args()
    policies = dict(p.split("=", 1) for p in args.policy) if args.policy else default_policies()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    cases = [("ieee13", 6, args.scenarios), ("ieee123", 12, args.scenarios_123)]
    gen_dir = Path(tempfile.mkdtemp(prefix="generated_"))
    for s in [int(x) for x in args.generated.split(",") if x.strip()]:
        cases.append((str(generate_feeder(gen_dir / f"gen{s}", s)), args.generated_crews, args.generated_scenarios))
    if args.ieee8500:
        cases.append(("ieee8500", 30, args.ieee8500))
    rows, frames = [], {}
    for feeder, k, n in cases:
        df = run_case(feeder, k, n, policies, args.workers, out)
        frames[(Path(feeder).name, k)] = df
        rows += case_rows(df, list(policies))
    table = pd.DataFrame(rows)
    text = f"# Transfer\n\n{to_markdown(table)}\n"
    # zero-shot 13 -> 123: the share of the in-domain gain over greedy-value kept
    if "imitation/ieee13" in policies and "imitation/ieee123" in policies and ("ieee123", 12) in frames:
        d = frames[("ieee123", 12)].groupby("method")["ens_mwh"].sum()
        gain_in, gain_zero = d[BASELINE] - d["imitation/ieee123"], d[BASELINE] - d["imitation/ieee13"]
        text += (f"\nZero-shot ieee13 -> ieee123 (K=12): in-domain gain over greedy-value {gain_in:,.0f} MWh, "
                 f"zero-shot gain {gain_zero:,.0f} MWh: {100 * gain_zero / gain_in:.0f} % kept.\n")
    (out / "transfer.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
