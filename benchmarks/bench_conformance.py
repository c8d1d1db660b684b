"""PettingZoo's conformance tests on many consecutive reset seeds, on both feeders.

    python benchmarks/bench_conformance.py --seeds 200

For every reset seed ``s`` in ``[0, seeds)`` the AEC env, wrapped in :class:`SeedOffset`, runs
``api_test`` and ``seed_test``, and the parallel view runs ``parallel_api_test``, all on the
scenario that ``reset(seed=s)`` draws; prints the pass counts and how many seeds were episodes
with nothing to do (over at reset). The test suite checks the reset invariants on the same 200
seeds (``tests/envs/test_edge_cases.py``); this runs the full PettingZoo tests.
"""

from __future__ import annotations

import argparse
import functools
import warnings

from pettingzoo.test import api_test, parallel_api_test, seed_test
from rich.progress import track

from marl_restore.envs import SeedOffset, env, parallel_env


def _parallel(feeder: str, k: int, s: int):
    p = parallel_env(feeder, k)
    reset = p.reset
    p.reset = lambda seed=None, options=None: reset(seed=s if seed is None else s + seed, options=options)
    return p


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=200)
    ap.add_argument("--cycles", type=int, default=20, help="num_cycles of each PettingZoo test")
    args = ap.parse_args()
    warnings.filterwarnings("ignore")
    for feeder, k in (("ieee13", 3), ("ieee123", 6)):
        passed = {"api_test": 0, "seed_test": 0, "parallel_api_test": 0}
        over = 0
        failures = []
        probe = env(feeder, k)
        for s in track(range(args.seeds), description=f"{feeder} K={k}"):
            probe.reset(seed=s)
            over += bool(probe.unwrapped.over_at_reset)
            for name, run in (("api_test", lambda: api_test(SeedOffset(env(feeder, k), s), num_cycles=args.cycles)),
                              ("seed_test", lambda: seed_test(functools.partial(lambda: SeedOffset(env(feeder, k), s)),
                                                              num_cycles=args.cycles)),
                              ("parallel_api_test", lambda: parallel_api_test(_parallel(feeder, k, s),
                                                                              num_cycles=args.cycles))):
                try:
                    run()
                    passed[name] += 1
                except Exception as exc:  # report every failure, keep going
                    failures.append(f"seed {s} {name}: {type(exc).__name__}: {exc}")
        print(f"{feeder} K={k}: " + ", ".join(f"{n} {c}/{args.seeds}" for n, c in passed.items())
              + f"; {over} seeds over at reset")
        for f in failures[:10]:
            print("  FAILED", f)


if __name__ == "__main__":
    main()
