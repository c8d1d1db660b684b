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


def episode_lengths(n: int) -> None:
    """Typical episode lengths (decisions, events, hours) per feeder and family, greedy-value crews."""
    from marl_restore.policies import make_policy, run_episode
    from marl_restore.hazards import FAMILIES

    print(f"\nepisode lengths with greedy-value, {n} test scenarios each: median [IQR]")
    print(f"{'case':14s} {'family':10s} {'decisions':>16s} {'events':>16s} {'hours':>18s}")
    for feeder, k in (("ieee13", 6), ("ieee123", 12)):
        e = make_env(feeder, k, "mixed")
        for fam in FAMILIES:
            rows = [run_episode(e, make_policy("greedy-value"), options={"scenario_seed": int(s), "family": fam})
                    for s in split_seeds("test", n)]
            def q(key):
                v = np.percentile([r[key] for r in rows], [25, 50, 75])
                return f"{v[1]:.0f} [{v[0]:.0f}-{v[2]:.0f}]"
            print(f"{feeder + ' K=' + str(k):14s} {fam:10s} {q('decisions'):>16s} {q('events'):>16s} {q('hours'):>18s}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--episodes", type=int, default=10)
    ap.add_argument("--family", default="combined")
    ap.add_argument("--lengths", type=int, default=40, help="scenarios per family for the episode-length table")
    args = ap.parse_args()
    print(f"{'case':18s} {'sim dec/s':>10s} {'env dec/s':>10s} {'obs+mask ms':>12s} {'decisions':>10s}")
    for feeder, k in (("ieee13", 3), ("ieee13", 9), ("ieee123", 6), ("ieee123", 18)):
        rate, n, _ = bench_sim(feeder, k, args.family, args.episodes)
        erate, obs_ms, _ = bench_env(feeder, k, args.family, max(2, args.episodes // 2))
        print(f"{feeder + ' K=' + str(k):18s} {rate:10.0f} {erate:10.0f} {obs_ms:12.3f} {n:10d}")
    if args.lengths:
        episode_lengths(args.lengths)


if __name__ == "__main__":
    main()
