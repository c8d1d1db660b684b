"""Training throughput: the learner's minibatch forward+backward, and collection plus learning end to end.

Each figure is measured in a child process per implementation, so that ``--old PATH`` (a checkout
of an earlier version, e.g. a ``git worktree`` of the branch point) runs side by side with this
one in the same invocation: the children alternate (old, new, old, new, ...) and the best of
``--repeats`` is printed for each, with the machine's load average.

* ``learner``: expert-mode episodes (the same decisions for both implementations: the heuristic
  acts) on ``--feeder``/``--crews``, then ``ppo_update`` with one epoch over them at the default
  ``TrainConfig`` minibatch settings; samples/s = decisions / seconds, ``--threads`` torch threads.
* ``e2e``: ``train()`` for ``--updates`` PPO updates with the default ``TrainConfig`` (workers 2,
  8 episodes per update, 4 epochs, minibatch 256) on ``--feeder``/``--crews``; decisions/s =
  TensorBoard ``charts/updates_decisions_per_s`` (collection + batch + PPO update, per update),
  the median over the updates after the first (which also starts the workers).

    taskset -c 0,1 python benchmarks/bench_train.py --old /work/wt11-old learner --threads 1 2
    taskset -c 0,1 python benchmarks/bench_train.py --old /work/wt11-old e2e --feeder ieee123 --crews 12
"""

from __future__ import annotations

import argparse
import json
import os
import tempfile
import time
from pathlib import Path

from _sidebyside import run_child  # benchmarks/ is the script's folder, first on sys.path


# ---------------------------------------------------------------------------------------------- children
def _learner(args) -> dict:
    import numpy as np
    import torch

    from marl_restore.models import RestorationPolicyNet
    from marl_restore.train.config import TrainConfig
    from marl_restore.train.mappo import RunningMeanStd, build_batch, ppo_update
    from marl_restore.train.rollout import EpisodeTask, RolloutPool

    torch.set_num_threads(1)
    cfg = TrainConfig(feeders=(args.feeder,), crews=(args.crews,), workers=0, epochs=1, horizon_h=args.horizon_h)
    torch.manual_seed(0)
    net = RestorationPolicyNet(cfg.hidden, cfg.layers, cfg.conv, cfg.gru_hidden)
    tasks = [EpisodeTask(args.feeder, args.crews, "hurricane", 10 + i, i, "expert") for i in range(args.episodes)]
    t0 = time.perf_counter()
    results = RolloutPool(0).run(net, tasks, cfg)
    t_collect = time.perf_counter() - t0
    vn = RunningMeanStd()
    t0 = time.perf_counter()
    batch = build_batch(results, cfg, vn)
    t_batch = time.perf_counter() - t0
    out = {"decisions": len(batch), "collect_dec_per_s": len(batch) / t_collect, "build_ms_per_dec": 1e3 * t_batch / len(batch)}
    for threads in args.threads:
        torch.set_num_threads(threads)
        opt = torch.optim.Adam(net.parameters(), lr=3e-4, eps=1e-5)
        rng = np.random.default_rng(0)
        ppo_update(net, opt, batch, cfg, vn, 0.01, rng)  # warm-up
        t0 = time.perf_counter()
        ppo_update(net, opt, batch, cfg, vn, 0.01, rng)
        out[f"samples_per_s_{threads}t"] = len(batch) / (time.perf_counter() - t0)
    return out


def _e2e(args) -> dict:
    import numpy as np
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    from marl_restore.train.config import TrainConfig
    from marl_restore.train.mappo import train

    cfg = TrainConfig(feeders=(args.feeder,), crews=(args.crews,), updates=args.updates, eval_every=0,
                      horizon_h=args.horizon_h)
    with tempfile.TemporaryDirectory() as tmp:
        t0 = time.perf_counter()
        train(cfg, Path(tmp) / "run", progress=False, command="bench_train")
        wall = time.perf_counter() - t0
        vals = {}
        for f in (Path(tmp) / "run" / "tb").glob("events.out.tfevents.*"):
            ea = EventAccumulator(str(f))
            ea.Reload()
            for tag in ("charts/updates_decisions_per_s", "charts/decisions_per_s"):
                vals[tag] = [e.value for e in ea.Scalars(tag)]
    later = lambda v: v[1:] if len(v) > 1 else v  # noqa: E731
    return {"updates_dec_per_s": float(np.median(later(vals["charts/updates_decisions_per_s"]))),
            "collect_dec_per_s": float(np.median(later(vals["charts/decisions_per_s"]))),
            "per_update": [round(v, 1) for v in vals["charts/updates_decisions_per_s"]], "wall_s": wall}


# ---------------------------------------------------------------------------------------------- parent
def _load() -> str:
    return " ".join(f"{x:.2f}" for x in os.getloadavg())


def _child(path: str | None, argv: list[str]) -> dict:
    return run_child(__file__, path, argv)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", choices=("learner", "e2e"))
    p.add_argument("--old", help="checkout of the old code to run side by side (its folder holding marl_restore/)")
    p.add_argument("--feeder", default="ieee123")
    p.add_argument("--crews", type=int, default=12)
    p.add_argument("--episodes", type=int, default=2, help="learner: expert episodes collected for the batch")
    p.add_argument("--threads", type=int, nargs="+", default=[2], help="learner: torch thread counts")
    p.add_argument("--updates", type=int, default=3, help="e2e: PPO updates")
    p.add_argument("--horizon-h", type=float, default=168.0)
    p.add_argument("--repeats", type=int, default=2)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        print(json.dumps(_learner(args) if args.what == "learner" else _e2e(args)))
        return
    sub = [args.what, "--feeder", args.feeder, "--crews", str(args.crews), "--episodes", str(args.episodes),
           "--updates", str(args.updates), "--horizon-h", str(args.horizon_h), "--threads", *map(str, args.threads)]
    impls = ([("old", args.old)] if args.old else []) + [("new", None)]
    runs: dict[str, list[dict]] = {n: [] for n, _ in impls}
    for r in range(args.repeats):
        for name, path in impls:
            load = _load()
            res = _child(path, sub)
            res["load"] = load
            runs[name].append(res)
            print(f"  run {r + 1} {name}: {json.dumps(res)}", flush=True)
    print(f"\n{args.what}: {args.feeder} K={args.crews}, horizon {args.horizon_h:g} h, best of {args.repeats}")
    keys = [k for k in runs["new"][0] if k not in ("load", "per_update", "wall_s", "decisions")]
    for name, _ in impls:
        best = {k: max(r[k] for r in runs[name]) if "per_s" in k else min(r[k] for r in runs[name]) for k in keys}
        print(f"  {name:4s} " + "  ".join(f"{k} {v:9.1f}" for k, v in best.items())
              + f"   (load averages at the runs: {'; '.join(r['load'] for r in runs[name])})")


if __name__ == "__main__":
    main()
