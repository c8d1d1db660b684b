"""Coordination experiments: MAPPO vs IPPO, GNN vs MLP encoder, GRU vs no memory, and crew count K.

Every variant is trained with the same recipe and budget on one feeder (behaviour cloning of
``--expert`` with DAgger, then PPO; the same seeds, crew counts, episodes and updates), then each
trained policy and ``greedy-value`` play the same mixed test storms at every K of ``--eval-crews``.
The table gives, per K, each method's median and mean ENS and critical t95, and the paired
Wilcoxon test of each ablation against the full network (``mappo``: GNN, GRU, centralized critic).

    python benchmarks/bench_coordination.py [--feeder ieee13] [--scenarios 100] [--eval-crews 3,6,9]
        [--updates 20] [--bc-iters 4] [--out runs/coordination]

Training runs and evaluations are kept in ``--out`` (``<variant>-s<seed>/`` and ``results.csv``);
a rerun skips what is there (``--retrain`` starts over). The table is written to
``--out/coordination.md``.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import numpy as np
import pandas as pd

from marl_restore.eval import EvalConfig, evaluate
from marl_restore.eval.report import to_markdown
from marl_restore.eval.stats import paired_comparison
from marl_restore.train import TrainConfig, train
from marl_restore.train.cli import parse_crews

#: name -> the network's settings (everything else as in the full network)
VARIANTS = {
    "mappo": {},
    "ippo": {"critic": "local"},
    "mlp-encoder": {"encoder": "mlp"},
    "no-memory": {"memory": "none"},
}
BASELINE = "greedy-value"


def train_variant(name: str, args, seed: int) -> tuple[Path, float]:
    run = Path(args.out) / f"{name}-s{seed}"
    best = run / "best.pt"
    if best.is_file() and not args.retrain:
        return best, float("nan")
    if run.exists():
        import shutil

        shutil.rmtree(run)
    cfg = TrainConfig(feeders=(args.feeder,), crews=parse_crews(args.train_crews), updates=args.updates,
                      episodes_per_update=args.episodes, bc_warmstart_updates=args.bc_iters, expert=args.expert,
                      dagger=True, bc_aggregate=2, eval_every=args.eval_every, eval_scenarios=args.eval_scenarios,
                      workers=args.workers, seed=seed, lr=args.lr, entropy_coef_start=args.entropy,
                      entropy_coef_end=args.entropy / 10, **VARIANTS[name])
    t0 = time.perf_counter()
    train(cfg, run, progress=not args.quiet, command=f"bench_coordination.py {name} seed {seed}")
    return best, time.perf_counter() - t0


def evaluate_all(checkpoints: dict[str, Path], args) -> pd.DataFrame:
    path = Path(args.out) / "results.csv"
    if path.is_file() and not args.retrain:
        df = pd.read_csv(path)
        want = set(checkpoints) | {BASELINE}
        ks = set(parse_crews(args.eval_crews))
        if want <= set(df["method"]) and ks <= set(df["n_crews"]) and df.groupby(["method", "n_crews"]).size().min() \
                >= args.scenarios:
            return df
    frames = []
    for k in parse_crews(args.eval_crews):
        common = dict(feeder=args.feeder, n_crews=k, n_scenarios=args.scenarios, split="test", workers=args.workers)
        frames.append(evaluate(EvalConfig(methods=(BASELINE,), **common), progress=not args.quiet))
        for label, ck in checkpoints.items():
            df = evaluate(EvalConfig(methods=("mappo",), policy_options={"mappo": {"checkpoint": str(ck)}}, **common),
                          progress=not args.quiet)
            frames.append(df.assign(method=label))
    df = pd.concat(frames, ignore_index=True)
    df = df[df["method"] != "hindsight-bound"]
    df.to_csv(path, index=False)
    return df


def tables(df: pd.DataFrame, labels: list[str]) -> tuple[pd.DataFrame, pd.DataFrame]:
    """(per K and method: medians, means and the paired test against the full network; K effect)."""
    rows = []
    ref = labels[0]
    for k, dk in df.groupby("n_crews"):
        pc = paired_comparison(dk, "ens_mwh", [ref] + [m for m in labels[1:]] + [BASELINE])
        ref_total = dk[dk["method"] == ref]["ens_mwh"].sum()
        for m in [BASELINE] + labels:
            d = dk[dk["method"] == m]
            row = {"K": int(k), "method": m, "n": len(d), "ENS median": f"{d['ens_mwh'].median():.2f}",
                   "ENS total": f"{d['ens_mwh'].sum():,.0f}", "crit t95 median (min)": f"{d['crit_t95_min'].median():.0f}"}
            if m == ref:
                row.update({f"total vs {ref}": "-", "Wilcoxon p": "-", f"{ref} better / worse": "-"})
            else:
                r = pc[(pc["a"] == ref) & (pc["b"] == m)].iloc[0]
                row.update({f"total vs {ref}": f"{100 * (d['ens_mwh'].sum() / ref_total - 1):+.1f} %",
                            "Wilcoxon p": f"{r['p_value']:.2g}",
                            f"{ref} better / worse": f"{100 * r['a_beats_b']:.0f}% / {100 * r['b_beats_a']:.0f}%"})
            rows.append(row)
    per_k = pd.DataFrame(rows)
    effect = df.pivot_table(index="method", columns="n_crews", values="ens_mwh", aggfunc="median")
    effect = effect.reindex([BASELINE] + labels)
    effect.columns = [f"K={int(c)} median ENS" for c in effect.columns]
    return per_k, effect.map(lambda v: f"{v:.2f}").reset_index()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--feeder", default="ieee13")
    ap.add_argument("--train-crews", default="3-9", help="crew counts sampled in training")
    ap.add_argument("--eval-crews", default="3,6,9", help="crew counts evaluated")
    ap.add_argument("--scenarios", type=int, default=100, help="test storms per K (>= 100 for the table)")
    ap.add_argument("--variants", default=",".join(VARIANTS), help="comma-separated, the first is the reference")
    ap.add_argument("--seeds", default="0", help="training seeds, comma-separated (results are per seed)")
    ap.add_argument("--bc-iters", type=int, default=4, help="behaviour-cloning (DAgger) iterations")
    ap.add_argument("--expert", default="greedy-value")
    ap.add_argument("--updates", type=int, default=20, help="PPO updates after cloning")
    ap.add_argument("--episodes", type=int, default=16, help="episodes per update")
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--entropy", type=float, default=0.003)
    ap.add_argument("--eval-every", type=int, default=5)
    ap.add_argument("--eval-scenarios", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default="runs/coordination")
    ap.add_argument("--retrain", action="store_true", help="train and evaluate again even where results exist")
    ap.add_argument("--quiet", action="store_true", help="no progress bars")
    args = ap.parse_args()
    names = [v.strip() for v in args.variants.split(",") if v.strip()]
    bad = [v for v in names if v not in VARIANTS]
    if bad:
        ap.error(f"--variants: unknown {', '.join(bad)}; choose from {', '.join(VARIANTS)}")
    Path(args.out).mkdir(parents=True, exist_ok=True)
    seeds = [int(s) for s in args.seeds.split(",")]
    checkpoints, walls = {}, {}
    for seed in seeds:
        for name in names:
            label = name if len(seeds) == 1 else f"{name}-s{seed}"
            checkpoints[label], walls[label] = train_variant(name, args, seed)
            print(f"{label}: {checkpoints[label]}  ({walls[label]:.0f} s)" if np.isfinite(walls[label])
                  else f"{label}: {checkpoints[label]} (kept)")
    df = evaluate_all(checkpoints, args)
    per_k, effect = tables(df, list(checkpoints))
    text = (f"# Coordination experiments on {args.feeder}\n\n"
            f"Training: crews {args.train_crews}, {args.bc_iters} DAgger iterations of `{args.expert}` then "
            f"{args.updates} PPO updates of {args.episodes} episodes (lr {args.lr}, entropy {args.entropy}), "
            f"seeds {args.seeds}. Evaluation: the first {args.scenarios} mixed test storms at each K.\n\n"
            f"## Per K (paired against `{list(checkpoints)[0]}`)\n\n{to_markdown(per_k)}\n\n"
            f"## The effect of K (median ENS, MWh)\n\n{to_markdown(effect)}\n")
    (Path(args.out) / "coordination.md").write_text(text)
    (Path(args.out) / "train_wall_s.json").write_text(json.dumps(walls, indent=2))
    print(text)


if __name__ == "__main__":
    main()
