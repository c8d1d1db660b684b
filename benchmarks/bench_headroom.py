"""How much ENS can dispatch save at all? A relaxation bound per feeder.

Runs a heuristic on the mixed test scenarios under the real rules (K crews at 40 km/h) and under
relaxed resources: ``--relax-crews`` times as many crews, driving at ``--relax-speed`` km/h (travel
nearly free). With more crews than known faults and no travel, every confirmed fault is started as
soon as the shift rule allows, so the relaxed ENS approximates a lower bound on what *any*
dispatch policy with the real crews can reach under the same discovery process, shift rule and
repair times. The gap between the real heuristic and the relaxed run is the headroom left to a
learned dispatcher (switching is included when the method switches).

    python benchmarks/bench_headroom.py --feeder ieee13 --crews 6 --scenarios 100
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np
from rich.progress import track

from marl_restore.envs.config import EnvConfig
from marl_restore.envs.restore_env import env as make_env
from marl_restore.policies import make_policy, run_episode
from marl_restore.eval import EvalConfig, scenario_list


def run(feeder: str, K: int, speed: float, methods: tuple[str, ...], scenarios: list) -> dict[str, np.ndarray]:
    base = EnvConfig()
    cfg = EnvConfig(feeder=feeder, family="mixed", split="test",
                    sim=replace(base.sim, n_crews=K, crew_speed_kmph=speed))
    e = make_env(config=cfg)
    out = {}
    for m in methods:
        ens = []
        for seed, fam in track(scenarios, description=f"{m:14s} K={K:3d} {speed:5.0f} km/h"):
            r = run_episode(e, make_policy(m), options={"scenario_seed": seed, "family": fam}, seed=seed)
            ens.append(r["ens_mwh"])
        out[m] = np.asarray(ens)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feeder", default="ieee13")
    ap.add_argument("--crews", type=int, default=6)
    ap.add_argument("--scenarios", type=int, default=100)
    ap.add_argument("--methods", default="greedy-value,switch-greedy")
    ap.add_argument("--relax-crews", type=int, default=4, help="crew multiplier of the relaxed run")
    ap.add_argument("--relax-speed", type=float, default=2000.0, help="crew speed of the relaxed run (km/h)")
    args = ap.parse_args()
    methods = tuple(args.methods.split(","))
    sc = scenario_list(EvalConfig(feeder=args.feeder, n_crews=args.crews, n_scenarios=args.scenarios))
    t0 = time.perf_counter()
    real = run(args.feeder, args.crews, 40.0, methods, sc)
    relax = run(args.feeder, args.crews * args.relax_crews, args.relax_speed, methods, sc)
    print(f"\n{args.feeder}: {args.scenarios} mixed test scenarios, ENS median [IQR] MWh "
          f"({time.perf_counter() - t0:.0f} s)")
    print(f"{'method':14s} {'K=' + str(args.crews) + ', 40 km/h':>26s} "
          f"{'K=' + str(args.crews * args.relax_crews) + f', {args.relax_speed:.0f} km/h':>26s}  headroom of median")
    for m in methods:
        a, b = real[m], relax[m]
        fmt = lambda x: f"{np.median(x):7.1f} [{np.percentile(x, 25):6.1f}-{np.percentile(x, 75):6.1f}]"  # noqa: E731
        print(f"{m:14s} {fmt(a):>26s} {fmt(b):>26s}  {100 * (1 - np.median(b) / max(np.median(a), 1e-9)):5.1f} %")
    best = min(methods, key=lambda m: np.median(relax[m]))
    ref = real["greedy-value"] if "greedy-value" in real else real[methods[0]]
    print(f"lowest relaxed median ({best}) is {100 * (1 - np.median(relax[best]) / np.median(ref)):.1f} % below "
          f"the real-resource greedy-value median; paired mean reduction "
          f"{100 * (1 - relax[best].sum() / ref.sum()):.1f} % of total ENS")


if __name__ == "__main__":
    main()
