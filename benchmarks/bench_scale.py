"""Cost as the feeder grows: ieee13, ieee123, ieee8500.

Per feeder (each in a fresh process): load time (first import into an empty cache, then cached),
``sample_scenario`` time, whole-episode decisions/s of the AEC env with a random policy, mask and
observation time per decision, GNN decision latency p50 (SAGE, hidden 64, one thread; the
actor-only path that the policies use and the full actor-critic), and the process's peak memory.
Writes a log-log plot of every figure against the bus count to ``docs/scale.png``.

    taskset -c 0 python benchmarks/bench_scale.py [--feeders ieee13 ieee123 ieee8500] [--episodes 2]

Targets (issue 15, ieee8500 with K = 30): load < 10 s (cached after the first time), scenario
< 0.5 s, >= 200 decisions/s, GNN p50 < 20 ms, memory < 4 GB.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CREWS = {"ieee13": 6, "ieee123": 12, "ieee8500": 30}
ROOT = Path(__file__).resolve().parents[1]


def _load(feeder: str) -> dict:
    t0 = time.perf_counter()
    from marl_restore.grid import load_feeder

    t1 = time.perf_counter()
    f = load_feeder(feeder)
    t2 = time.perf_counter()
    f.components, f.roads, f.topology
    t3 = time.perf_counter()
    return {"import_s": t1 - t0, "load_s": t2 - t1, "derived_s": t3 - t2, "buses": f.n_buses,
            "components": f.components.n}


def _run(feeder: str, episodes: int, gnn_n: int) -> dict:
    import resource

    import numpy as np
    import torch

    from marl_restore.envs import env as make_env
    from marl_restore.grid import load_feeder
    from marl_restore.hazards import FAMILIES, sample_scenario, split_seeds
    from marl_restore.models import GraphBuilder, RestorationPolicyNet

    torch.set_num_threads(1)
    f = load_feeder(feeder)
    f.components, f.roads, f.topology
    out: dict = {"buses": f.n_buses, "components": f.components.n, "crews": CREWS[feeder]}
    # scenarios
    ts = []
    for i, seed in enumerate(split_seeds("test", 8)):
        t0 = time.perf_counter()
        sample_scenario(f, list(FAMILIES)[i % len(FAMILIES)], int(seed))
        ts.append(time.perf_counter() - t0)
    out["scenario_ms"] = 1e3 * float(np.median(ts))
    # whole episodes with a random policy
    e = make_env(feeder, CREWS[feeder], "mixed")
    u = e.unwrapped
    rng = np.random.default_rng(0)
    n_dec, t_mask, t_obs, wall = 0, 0.0, 0.0, 0.0
    for ep in range(episodes):
        t0 = time.perf_counter()
        e.reset(seed=ep)
        for agent in e.agent_iter():
            t1 = time.perf_counter()
            u.sim.mask(u.agent_index[agent])  # the mask first, with the per-event caches cold
            t2 = time.perf_counter()
            obs, _, term, trunc, _ = e.last()
            t3 = time.perf_counter()
            if term or trunc:
                e.step(None)
                continue
            t_mask += t2 - t1
            t_obs += t3 - t1
            e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
            n_dec += 1
        wall += time.perf_counter() - t0
    out["decisions"] = n_dec
    out["decisions_per_s"] = n_dec / wall
    out["mask_ms"] = 1e3 * t_mask / max(n_dec, 1)
    out["obs_mask_ms"] = 1e3 * t_obs / max(n_dec, 1)
    # GNN decision latency
    e.reset(seed=100)
    decisions = []
    while len(decisions) < gnn_n:
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            e.reset(seed=101 + len(decisions))
            continue
        obs = e.observe(a)
        decisions.append((obs, u.agent_index[a]))
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    builder = GraphBuilder(u.graph_edges(), CREWS[feeder])
    torch.manual_seed(0)
    net = RestorationPolicyNet(hidden=64, layers=2, conv="sage").eval()
    h = net.initial_state(CREWS[feeder])
    for key, with_value in (("gnn_ms", False), ("gnn_full_ms", True)):
        lat = []
        with torch.inference_mode():
            for obs, k in decisions[:10]:  # warm-up (first calls allocate)
                net.act(builder.build(obs, k), h[k:k + 1], greedy=True, value=with_value)
            for i, (obs, k) in enumerate(decisions):
                t0 = time.perf_counter()
                net.act(builder.build(obs, k), h[k:k + 1], greedy=True, value=with_value)
                lat.append(time.perf_counter() - t0)
        out[key] = 1e3 * float(np.median(lat))
    out["peak_rss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    return out


def _child(args: list[str], env: dict) -> dict:
    cmd = [sys.executable, str(Path(__file__).resolve())] + args
    r = subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=ROOT)
    if r.returncode:
        raise RuntimeError(f"{' '.join(args)} failed:\n{r.stderr[-3000:]}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def plot(rows: list[dict], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = [("load_cold_s", "load, first import (s)"), ("load_warm_s", "load, cached (s)"),
              ("scenario_ms", "sample_scenario (ms)"), ("mask_ms", "mask (ms / decision)"),
              ("obs_mask_ms", "observation + mask (ms / decision)"), ("gnn_ms", "GNN latency p50 (ms)"),
              ("decisions_per_s", "env decisions / s"), ("peak_rss_mb", "peak memory (MB)")]
    x = [r["buses"] for r in rows]
    fig, ax = plt.subplots(figsize=(7.5, 5.0))
    for key, label in series:
        ax.loglog(x, [r[key] for r in rows], "o-", label=label)
    ax.loglog(x, [x[0] and v / x[0] for v in x], "k:", lw=0.8, label="linear in buses (slope 1)")
    for r in rows:
        ax.annotate(f"{r['feeder']} (K={r['crews']})", (r["buses"], 0.02), fontsize=8, ha="center")
    ax.set_xlabel("buses")
    ax.set_title("marl_restore: cost as the feeder grows (one core)")
    ax.grid(True, which="both", lw=0.3)
    ax.legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--feeders", nargs="+", default=["ieee13", "ieee123", "ieee8500"])
    p.add_argument("--episodes", type=int, default=2)
    p.add_argument("--gnn", type=int, default=60, help="decisions timed for the GNN latency")
    p.add_argument("--plot", type=Path, default=ROOT / "docs" / "scale.png")
    p.add_argument("--worker", nargs=2, metavar=("MODE", "FEEDER"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.worker:
        mode, feeder = args.worker
        print(json.dumps(_load(feeder) if mode == "load" else _run(feeder, args.episodes, args.gnn)))
        return
    rows = []
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, MARL_RESTORE_CACHE=cache)
        for feeder in args.feeders:
            cold = _child(["--worker", "load", feeder], env)
            warm = _child(["--worker", "load", feeder], env)
            run = _child(["--worker", "run", feeder, "--episodes", str(args.episodes), "--gnn", str(args.gnn)], env)
            rows.append(dict(feeder=feeder, load_cold_s=cold["load_s"] + cold["derived_s"],
                             load_warm_s=warm["load_s"] + warm["derived_s"], import_s=warm["import_s"], **run))
    print(f"{'feeder':9s} {'buses':>6s} {'comps':>6s} {'K':>3s} {'load cold':>9s} {'load warm':>9s} {'scenario':>9s} "
          f"{'dec/s':>7s} {'mask':>7s} {'obs+mask':>8s} {'GNN p50':>8s} {'GNN+critic':>10s} {'peak RSS':>9s}")
    for r in rows:
        print(f"{r['feeder']:9s} {r['buses']:6d} {r['components']:6d} {r['crews']:3d} {r['load_cold_s']:8.2f}s "
              f"{r['load_warm_s']:8.2f}s {r['scenario_ms']:7.1f}ms {r['decisions_per_s']:7.0f} {r['mask_ms']:5.2f}ms "
              f"{r['obs_mask_ms']:6.2f}ms {r['gnn_ms']:6.1f}ms {r['gnn_full_ms']:8.1f}ms {r['peak_rss_mb']:7.0f}MB")
    print(f"(load = load_feeder + components, roads, topology; `import marl_restore.grid` itself takes "
          f"{rows[-1]['import_s']:.2f} s; decisions/s over {args.episodes} whole random-policy episodes per feeder)")
    plot(rows, args.plot)
    print(f"plot written to {args.plot}")


if __name__ == "__main__":
    main()
