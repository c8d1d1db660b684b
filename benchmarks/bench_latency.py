"""Decision latency of the graph policy: graph build + forward + masked action, one thread.

Collects observations from a random-policy rollout (default ieee123, K=18), then times each
decision end to end (``GraphBuilder.build`` -> ``RestorationPolicyNet.act``) and prints p50 / p95
in ms per decision, plus the build time alone.

    python benchmarks/bench_latency.py [--feeder ieee123] [--crews 18] [--n 300] [--conv sage gatv2]
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from marl_restore.envs import env
from marl_restore.models import GraphBuilder, RestorationPolicyNet


def collect(feeder: str, k: int, n: int, seed: int = 0):
    e = env(feeder, k, "hurricane")
    u = e.unwrapped
    rng = np.random.default_rng(seed)
    out, s = [], seed
    e.reset(seed=s)
    while len(out) < n:
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            s += 1
            e.reset(seed=s)
            continue
        obs = e.observe(a)
        out.append((obs, u.agent_index[a]))
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    return u.graph_edges(), out


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--feeder", default="ieee123")
    p.add_argument("--crews", type=int, default=18)
    p.add_argument("--n", type=int, default=300)
    p.add_argument("--hidden", type=int, default=64)
    p.add_argument("--layers", type=int, default=2)
    p.add_argument("--conv", nargs="+", default=["sage", "gatv2"])
    args = p.parse_args(argv)
    torch.set_num_threads(1)
    edges, decisions = collect(args.feeder, args.crews, args.n)
    builder = GraphBuilder(edges, args.crews)
    print(f"{args.feeder} K={args.crews}: {len(decisions)} decisions, torch {torch.__version__}, 1 thread")
    t_b = []
    for obs, k in decisions:
        t0 = time.perf_counter()
        builder.build(obs, k)
        t_b.append(time.perf_counter() - t0)
    t_b = np.array(t_b) * 1e3
    print(f"  build only          p50 {np.percentile(t_b, 50):6.3f} ms  p95 {np.percentile(t_b, 95):6.3f} ms")
    for conv in args.conv:
        torch.manual_seed(0)
        net = RestorationPolicyNet(hidden=args.hidden, layers=args.layers, conv=conv).eval()
        h = net.initial_state(args.crews)
        ts = []
        with torch.inference_mode():
            for i, (obs, k) in enumerate(decisions[:20]):  # warm-up
                net.act(builder.build(obs, k), h[k:k + 1], greedy=True)
            for obs, k in decisions:
                t0 = time.perf_counter()
                a, _, _, hk = net.act(builder.build(obs, k), h[k:k + 1], greedy=True)
                h[k] = hk[0]
                ts.append(time.perf_counter() - t0)
                assert obs["action_mask"][int(a)]
        ts = np.array(ts) * 1e3
        print(f"  {conv:6s} build+act   p50 {np.percentile(ts, 50):6.3f} ms  p95 {np.percentile(ts, 95):6.3f} ms  "
              f"({sum(p.numel() for p in net.parameters())} params)")


if __name__ == "__main__":
    main()
