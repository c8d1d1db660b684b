"""Memory soak: RSS of one process running many episodes back to back (it must stay flat).

    taskset -c 0 python benchmarks/bench_soak.py --feeder ieee123 --crews 12 --episodes 2000

Prints RSS after the first (warm-up) episode, every ``--every`` episodes and at the end, and the
growth in percent. Episodes cycle through the training split's seeds and the four families.
"""

from __future__ import annotations

import argparse
import resource
import time

from rich.progress import track

try:
    from marl_restore.policies import make_policy, run_episode
except ImportError:  # the code before the policies layer (for side-by-side runs)
    from marl_restore.eval import make_policy, run_episode
from marl_restore.envs import env as make_env
from marl_restore.hazards import split_seeds

MIXED_FAMILIES = ("hurricane", "flood", "combined", "shifted")


def rss_mb() -> float:
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--feeder", default="ieee123")
    ap.add_argument("--crews", type=int, default=12)
    ap.add_argument("--episodes", type=int, default=2000)
    ap.add_argument("--policy", default="greedy-value")
    ap.add_argument("--every", type=int, default=250)
    args = ap.parse_args()
    e = make_env(args.feeder, args.crews, "mixed")
    pol = make_policy(args.policy)
    seeds = split_seeds("train", args.episodes)
    t0 = time.perf_counter()
    start = None
    for i in track(range(args.episodes), description="episodes"):
        run_episode(e, pol, options={"scenario_seed": int(seeds[i]), "family": MIXED_FAMILIES[i % 4]}, seed=int(seeds[i]))
        if i == 0:
            start = rss_mb()
            print(f"after episode 1: RSS {start:.1f} MB")
        elif (i + 1) % args.every == 0:
            print(f"after episode {i + 1}: RSS {rss_mb():.1f} MB")
    end = rss_mb()
    print(f"{args.feeder} K={args.crews} {args.policy}: {args.episodes} episodes in {time.perf_counter() - t0:.0f} s; "
          f"RSS {start:.1f} -> {end:.1f} MB ({100 * (end - start) / start:+.1f} %, "
          f"{(end - start) / max(args.episodes - 1, 1) * 1000:.1f} kB per episode)")


if __name__ == "__main__":
    main()
