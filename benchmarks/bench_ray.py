"""The ray backend against the local one: wall time, identical results, Ray's per-task overhead.

``evaluate()`` of 24 scenarios x 3 methods (greedy-value, switch-greedy, random) on ieee13 with
K = 6, on the local backend (workers 1 and 2) and on a local Ray (num_cpus 1 and 2; Ray's start
is timed apart, outside ``evaluate``), ``--rounds`` times in alternating order (the minimum counts). Then: whether every results.csv equals the local
``--workers 1`` one ignoring the runtime columns, and Ray's overhead per task: N trivial tasks
through :class:`~marl_restore.workers.RayPool`, and (Ray wall - local wall) / tasks at equal
workers (a task is a chunk of episodes: ``_chunks`` in the runner).

    python benchmarks/bench_ray.py [--scenarios 24] [--horizon-h 168] [--trivial 500] [--rounds 2]
"""

from __future__ import annotations

import argparse
import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import pandas as pd

from marl_restore.eval import EvalConfig, evaluate, save_results
from marl_restore.eval.runner import TIMING_COLUMNS, _chunks
from marl_restore.workers import RayPool, import_ray


def _noop(x):
    return x


def _csv(df: pd.DataFrame, cfg: EvalConfig, folder: Path) -> pd.DataFrame:
    save_results(df, cfg, folder)
    return pd.read_csv(folder / "results.csv").drop(columns=list(TIMING_COLUMNS))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenarios", type=int, default=24)
    ap.add_argument("--horizon-h", type=float, default=168.0)
    ap.add_argument("--trivial", type=int, default=500, help="trivial Ray tasks timed for the per-task overhead")
    ap.add_argument("--rounds", type=int, default=2, help="runs of every configuration (the minimum is reported)")
    args = ap.parse_args()
    ray = import_ray()
    base = EvalConfig(feeder="ieee13", n_crews=6, methods=("greedy-value", "switch-greedy", "random"),
                      n_scenarios=args.scenarios, horizon_h=args.horizon_h)
    n_tasks = args.scenarios * len(base.methods)
    print(f"ieee13 K=6, {args.scenarios} scenarios x {len(base.methods)} methods = {n_tasks} episodes, "
          f"horizon {args.horizon_h:g} h")
    evaluate(replace(base, n_scenarios=1, workers=1), progress=False)  # warm this process (feeder, JIT), as a worker warms itself
    rows, frames = [], {}
    configs = (("local", 1), ("local", 2), ("ray", 1), ("ray", 2))
    walls: dict = {c: [] for c in configs}
    starts: dict = {c: [] for c in configs}
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.rounds):  # rounds alternate the configurations: a shared machine's load drifts
            for backend, n in configs if r % 2 == 0 else configs[::-1]:
                cfg = replace(base, workers=n, backend=backend)
                if backend == "ray":
                    t0 = time.perf_counter()
                    ray.init(num_cpus=n, include_dashboard=False, log_to_driver=False)
                    starts[(backend, n)].append(time.perf_counter() - t0)
                t0 = time.perf_counter()
                df = evaluate(cfg, progress=False)
                walls[(backend, n)].append(time.perf_counter() - t0)
                if backend == "ray":
                    ray.shutdown()
                frames[(backend, n, r)] = _csv(df, cfg, Path(tmp) / f"{backend}{n}_{r}")
        for backend, n in configs:
            chunks = len(_chunks([(m, i, 0, "") for m in base.methods for i in range(args.scenarios)], n, 8, set()))
            wall = min(walls[(backend, n)])
            rows.append({"backend": backend, "workers/num_cpus": n, "tasks (chunks)": chunks,
                         "evaluate wall s (min)": round(wall, 2),
                         "all rounds": " ".join(f"{w:.1f}" for w in walls[(backend, n)]),
                         "episodes/s": round(n_tasks / wall, 2),
                         "ray start s": round(min(starts[(backend, n)]), 2) if backend == "ray" else None})
            rows[-1]["evaluate wall s"] = wall
        ref = frames[("local", 1, 0)]
        identical = {f"{b}{n}": all(f.equals(ref) for (b2, n2, _), f in frames.items() if (b2, n2) == (b, n))
                     for b, n in configs}
        print(pd.DataFrame(rows).drop(columns=["evaluate wall s"]).to_string(index=False))
        print("results.csv identical to local --workers 1 (ignoring runtime columns):",
              ", ".join(f"{k} {'yes' if v else 'NO'}" for k, v in identical.items()))
        one = rows[0]["evaluate wall s"]
        print(f"speed-up over local --workers 1: local 2 workers {one / rows[1]['evaluate wall s']:.2f}x, "
              f"ray 1 CPU {one / rows[2]['evaluate wall s']:.2f}x, ray 2 CPUs {one / rows[3]['evaluate wall s']:.2f}x; "
              f"ray 2 CPUs over ray 1 CPU {rows[2]['evaluate wall s'] / rows[3]['evaluate wall s']:.2f}x")

    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        with RayPool() as pool:
            pool.map(_noop, [(i,) for i in range(50)])  # warm: the workers exist
            t0 = time.perf_counter()
            pool.map(_noop, [(i,) for i in range(args.trivial)])
            per = (time.perf_counter() - t0) / args.trivial
    finally:
        ray.shutdown()
    print(f"Ray per-task overhead: {1e3 * per:.2f} ms per trivial task ({args.trivial} tasks on 2 CPUs, "
          "submit to result)")
    for n in (1, 2):
        loc, ry = rows[n - 1], rows[n + 1]
        d = (ry["evaluate wall s"] - loc["evaluate wall s"]) / ry["tasks (chunks)"]
        print(f"(ray - local) wall / tasks at {n} worker(s): {1e3 * d:.0f} ms per task "
              f"({ry['tasks (chunks)']} tasks; includes starting and importing in Ray's worker processes)")
    print(f"task granularity: {n_tasks} episodes -> chunks of ceil(tasks / (4 x workers)) (at most 25): "
          f"{math.ceil(n_tasks / 8)} episodes per chunk at 2 workers; speed-up <= min(workers, chunks)")


if __name__ == "__main__":
    main()
