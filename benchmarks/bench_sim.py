"""Simulator and environment speed: decisions per second with a random feasible policy, and the
time to build one agent's observation and mask.

Run on one core:  taskset -c 0 python benchmarks/bench_sim.py
Targets: >= 3000 decisions/s (ieee13, K=3), >= 500 decisions/s (ieee123, K=18), observation + mask < 0.5 ms (ieee123).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from marl_restore.envs import env as make_env
from marl_restore.grid import load_feeder
from marl_restore.hazards import sample_scenario, split_seeds
from marl_restore.sim import SimConfig, Simulator


def bench_sim(feeder: str, k: int, family: str, n_episodes: int) -> tuple[float, int, float]:
    f = load_feeder(feeder)
    sim = Simulator(f, SimConfig(n_crews=k))
    rng = np.random.default_rng(0)
    scenarios = [sample_scenario(f, family, int(s)) for s in split_seeds("train", n_episodes)]
    n_dec, t0 = 0, time.perf_counter()
    events = 0
    for sc in scenarios:
        sim.reset(sc)
        while not sim.done:
            for c in sim.due_crews():
                sim.apply(c, int(rng.choice(np.flatnonzero(sim.mask(c)))))
                n_dec += 1
            sim.advance()
    dt = time.perf_counter() - t0
    return n_dec / dt, n_dec, dt


def bench_env(feeder: str, k: int, family: str, n_episodes: int) -> tuple[float, float, float]:
    e = make_env(feeder, k, family)
    rng = np.random.default_rng(0)
    n_dec, t_obs, t0 = 0, 0.0, time.perf_counter()
    for ep in range(n_episodes):
        e.reset(seed=ep)
        for agent in e.agent_iter():
            t1 = time.perf_counter()
            obs, _, term, trunc, _ = e.last()
            t_obs += time.perf_counter() - t1
            if term or trunc:
                e.step(None)
                continue
            e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
            n_dec += 1
    dt = time.perf_counter() - t0
    return n_dec / dt, 1000 * t_obs / max(n_dec, 1), dt


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--family", default="combined")
    args = ap.parse_args()
    print(f"{'case':18s} {'sim dec/s':>10s} {'env dec/s':>10s} {'obs+mask ms':>12s} {'decisions':>10s}")
    for feeder, k in (("ieee13", 3), ("ieee13", 9), ("ieee123", 6), ("ieee123", 18)):
        rate, n, _ = bench_sim(feeder, k, args.family, args.episodes)
        erate, obs_ms, _ = bench_env(feeder, k, args.family, max(2, args.episodes // 2))
        print(f"{feeder + ' K=' + str(k):18s} {rate:10.0f} {erate:10.0f} {obs_ms:12.3f} {n:10d}")


if __name__ == "__main__":
    main()
