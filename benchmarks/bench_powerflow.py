"""Milliseconds per LinDistFlow call on the built-in feeders (and one pandapower AC run for scale).

    python benchmarks/bench_powerflow.py
"""

from __future__ import annotations

import time

import numpy as np

from marl_restore.grid import load_feeder
from marl_restore.grid.powerflow import lindistflow


def bench(name: str, n: int = 5000) -> None:
    f = load_feeder(name)
    topo = f.topology
    normal = topo.normal_switch_closed
    lindistflow(f)  # build the caches
    t0 = time.perf_counter()
    for _ in range(n):
        lindistflow(f, normal)
    warm = (time.perf_counter() - t0) / n * 1e3
    # a cycle of configurations: each switch opened in turn (cache hits after the first pass)
    configs = []
    for s in range(len(normal)):
        sw = normal.copy()
        sw[s] = not sw[s]
        if topo.is_radial(sw):
            configs.append(sw)
    for sw in configs:
        lindistflow(f, sw)
    t0 = time.perf_counter()
    for i in range(n):
        lindistflow(f, configs[i % len(configs)])
    cyc = (time.perf_counter() - t0) / n * 1e3
    served = np.ones(len(f.loads), bool)
    served[::3] = False
    t0 = time.perf_counter()
    for _ in range(n):
        lindistflow(f, normal, served)
    part = (time.perf_counter() - t0) / n * 1e3
    # cold: the spanning tree rebuilt every call
    from marl_restore.grid.supply_tree import feeder_arrays
    d = feeder_arrays(f)
    t0 = time.perf_counter()
    for _ in range(200):
        d.trees.clear()
        lindistflow(f, normal)
    cold = (time.perf_counter() - t0) / 200 * 1e3
    line = (f"{name:8s} lindistflow: {warm:.4f} ms (normal state), {cyc:.4f} ms (cycling {len(configs)} "
            f"switch states), {part:.4f} ms (partial load_served), {cold:.3f} ms (tree rebuilt)")
    try:
        from marl_restore.grid.ac import run_ac
        run_ac(f)
        t0 = time.perf_counter()
        for _ in range(10):
            run_ac(f)
        line += f"; pandapower AC {(time.perf_counter() - t0) / 10 * 1e3:.1f} ms"
    except ImportError:
        pass
    print(line)


if __name__ == "__main__":
    for feeder in ("ieee13", "ieee123"):
        bench(feeder)
