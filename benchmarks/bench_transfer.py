"""Transfer: learned policies on their own feeders, zero-shot on the other IEEE feeder, and on
procedural feeders held out from training, each paired against ``greedy-value``.

Policies: ``--policy LABEL=CHECKPOINT`` (repeatable; default: the shipped per-feeder ``mappo`` and
``imitation`` files, labelled ``mappo/ieee13`` etc., and ``multi.pt``). Cases: ieee13 K=6 and
ieee123 K=12 (the 300-storm mixed test split by default), ``--generated SEEDS`` (feeders written by
``generate-feeder`` with these seeds, which must not be among the training feeders' seeds;
K = ``--generated-crews``) and, with ``--ieee8500 N``, N storms of the IEEE 8500-node feeder with
30 crews.

For each case and policy the table gives median and total ENS, median critical t95, the paired
Wilcoxon p against ``greedy-value`` and the share of storms it wins; zero-shot 13 -> 123 is summed up
as the share of the in-domain gain over ``greedy-value`` (in total ENS) that it keeps, for every label
prefix P with both ``P/ieee13`` and ``P/ieee123`` policies.

Each case's results are kept in ``--out`` as CSV; a run evaluates only the labels not yet there, so a
label must name one checkpoint (delete the CSV after changing what a label points to).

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
    for kind in ("mappo", "imitation"):
        for feeder in ("ieee13", "ieee123"):
            p = pretrained_path(feeder, kind)
            if p is not None:
                out[f"{kind}/{feeder}"] = str(p)
    p = pretrained_path("multi")
    if p is not None:
        out["multi"] = str(p)
    return out


def run_case(feeder: str, k: int, n: int, policies: dict[str, str], workers: int, cache: Path) -> pd.DataFrame:
    """Every policy and the baseline on one case; methods already in the case's cached CSV are not
    evaluated again (adding a ``--policy`` evaluates only that policy)."""
    name = Path(feeder).name
    path = cache / f"{name}_K{k}_n{n}.csv"
    wanted = set(policies) | {BASELINE}
    frames = [pd.read_csv(path)] if path.is_file() else []
    have = set(frames[0]["method"]) if frames else set()
    common = dict(feeder=feeder, n_crews=k, n_scenarios=n, split="test", workers=workers)
    if BASELINE not in have:
        frames.append(evaluate(EvalConfig(methods=(BASELINE,), **common), progress=True))
    for label, ck in policies.items():
        if label in have:
            continue
        df = evaluate(EvalConfig(methods=("mappo",), policy_options={"mappo": {"checkpoint": ck}}, **common),
                      progress=True)
        frames.append(df.assign(method=label))
    df = pd.concat(frames, ignore_index=True)
    df = df[df["method"] != "hindsight-bound"].assign(case=f"{name} K={k}")
    if not wanted <= have:
        df.to_csv(path, index=False)
    return df[df["method"].isin(wanted)]


def case_rows(df: pd.DataFrame, labels: list[str]) -> list[dict]:
    rows = []
    pc = paired_comparison(df, "ens_mwh", [BASELINE] + labels)
    gv = df[df["method"] == BASELINE]["ens_mwh"].sum()
    for m in [BASELINE] + labels:
        d = df[df["method"] == m]
        row = {"case": df["case"].iloc[0], "policy": m, "n": len(d), "median ENS": f"{d['ens_mwh'].median():.2f}",
               "total ENS": f"{d['ens_mwh'].sum():,.0f}", "crit t95 median (min)": f"{d['crit_t95_min'].median():.0f}"}
        if m == BASELINE:
            row.update({"vs greedy-value (total)": "-", "Wilcoxon p": "-", "wins / losses": "-"})
        else:
            r = pc[(pc["a"] == BASELINE) & (pc["b"] == m)].iloc[0]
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
    prefixes = sorted({lab[: -len("/ieee13")] for lab in policies if lab.endswith("/ieee13")}
                      & {lab[: -len("/ieee123")] for lab in policies if lab.endswith("/ieee123")})
    if ("ieee123", 12) in frames:
        d = frames[("ieee123", 12)].groupby("method")["ens_mwh"].sum()
        for pre in prefixes:
            gain_in, gain_zero = d[BASELINE] - d[f"{pre}/ieee123"], d[BASELINE] - d[f"{pre}/ieee13"]
            kept = f"{100 * gain_zero / gain_in:.0f} % kept" if gain_in > 0 else "no in-domain gain to keep"
            text += (f"\nZero-shot {pre}/ieee13 on ieee123 (K=12): in-domain gain over greedy-value "
                     f"{gain_in:,.0f} MWh ({pre}/ieee123), zero-shot gain {gain_zero:,.0f} MWh: {kept}.\n")
    (out / "transfer.md").write_text(text)
    print(text)


if __name__ == "__main__":
    main()
