"""Decision latency of the graph policy, one thread: one decision alone, amortized inside ``eval``, and
``simulate --policy mappo``.

Each section runs in a child process per implementation, so that ``--old PATH`` (a checkout of an
earlier version, e.g. a ``git worktree`` of the branch point) is measured side by side with this
one in the same invocation; the load average is printed with each figure.

* ``single``: observations from a random-policy rollout (``--feeder``, ``--crews``); each decision
  timed end to end -- graph build (``GraphBuilder.build``, or ``GraphBuilder.stack`` where the
  library has it) + network forward (actor and critic) + masked greedy action -- with the shipped
  checkpoint of the feeder, else ``multi.pt`` (or a fresh network, ``--fresh``, for ``--conv gatv2``). p50 / p95 in
  ms; where the library has it, also ``actor_only`` (``value=False``: the critic's part skipped,
  as ``LearnedPolicy`` runs a decision unless ``explain()`` asks for the value).
* ``eval``: ``evaluate()`` of the ``mappo`` method on ``--scenarios`` test scenarios, one worker,
  ``--batch-envs`` episodes in lockstep where the library has it; the mean of the
  ``runtime_ms_per_decision`` column (policy time per decision, batched calls shared equally).
* ``simulate``: ``marl-restore simulate --policy mappo`` on the first scenarios' seeds: its
  Runtime/decision line, against the ``eval`` figure of the same implementation.

    taskset -c 0 python benchmarks/bench_latency.py --old /work/wt11-old single eval simulate
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
import time

from _sidebyside import run_child  # benchmarks/ is the script's folder, first on sys.path


def _single(args) -> dict:
    import numpy as np
    import torch

    from marl_restore.envs import env
    from marl_restore.models import GraphBuilder, RestorationPolicyNet
    from marl_restore.models.checkpoint import load_model
    from marl_restore.policies import pretrained_path

    torch.set_num_threads(1)
    e = env(args.feeder, args.crews, "hurricane")
    u = e.unwrapped
    rng = np.random.default_rng(0)
    decisions, s = [], 0
    e.reset(seed=s)
    while len(decisions) < args.n:
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            s += 1
            e.reset(seed=s)
            continue
        obs = e.observe(a)
        decisions.append((obs, u.agent_index[a]))
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    builder = GraphBuilder(u.graph_edges(), args.crews)
    stacked = hasattr(builder, "stack")
    build = (lambda o, k: builder.stack([o], [k])) if stacked else builder.build
    torch.manual_seed(0)
    # the feeder's own shipped policy, else multi.pt (what ``mappo`` plays; spelled with
    # pretrained_path, which older versions compared side by side also have)
    shipped = pretrained_path(args.feeder) or pretrained_path("multi")
    if args.fresh or shipped is None:
        net = RestorationPolicyNet(conv=args.conv, heads=2 if args.conv == "gatv2" else 1).eval()
    else:
        net = load_model(shipped)
    h = net.initial_state(args.crews)
    t_b, t_all = [], []
    with torch.inference_mode():
        for o, k in decisions[:20]:  # warm-up
            net.act(build(o, k), h[k:k + 1], greedy=True)
        for o, k in decisions:
            t0 = time.perf_counter()
            build(o, k)
            t_b.append(time.perf_counter() - t0)
        for o, k in decisions:
            t0 = time.perf_counter()
            a, _, _, hk = net.act(build(o, k), h[k:k + 1], greedy=True)
            h[k] = hk[0]
            t_all.append(time.perf_counter() - t0)
            assert o["action_mask"][int(a)]
        t_actor = []
        if stacked:  # what LearnedPolicy runs: the critic's part only when explain() asks for the value
            for o, k in decisions:
                t0 = time.perf_counter()
                a, _, _, hk = net.act(build(o, k), h[k:k + 1], greedy=True, value=False)
                h[k] = hk[0]
                t_actor.append(time.perf_counter() - t0)
    t_b, t_all = np.array(t_b) * 1e3, np.array(t_all) * 1e3
    out = {"path": "stack" if stacked else "heterodata", "build_p50_ms": float(np.median(t_b)),
           "p50_ms": float(np.median(t_all)), "p95_ms": float(np.percentile(t_all, 95))}
    if t_actor:
        out.update(actor_only_p50_ms=float(np.median(t_actor) * 1e3), actor_only_p95_ms=float(np.percentile(t_actor, 95) * 1e3))
    return out


def _eval(args) -> dict:
    import torch

    from marl_restore.eval import EvalConfig, evaluate

    torch.set_num_threads(1)
    kw = dict(feeder=args.feeder, n_crews=args.crews, methods=("mappo",), family="mixed", n_scenarios=args.scenarios,
              workers=1, horizon_h=args.horizon_h)
    fields = EvalConfig.__dataclass_fields__
    out = {}
    for b in args.batch_envs if "batch_envs" in fields else [1]:
        if "batch_envs" in fields:
            kw["batch_envs"] = b
        df = evaluate(EvalConfig(**kw), progress=False)
        out[f"eval_ms_per_decision_b{b}"] = float((df["runtime_ms_per_decision"] * df["decisions"]).sum()
                                                  / df["decisions"].sum())
        out[f"decisions_b{b}"] = int(df["decisions"].sum())
    return out


def _simulate(args) -> dict:
    from marl_restore.hazards import split_seeds as seeds_of

    ms, n = [], []
    for s in seeds_of("test", args.sim_episodes):
        res = subprocess.run([sys.executable, "-c", "from marl_restore.cli import main; main()", "simulate",
                              "--feeder", args.feeder, "--crews", str(args.crews), "--family", "hurricane",
                              "--seed", str(int(s)), "--policy", "mappo", "--horizon-h", str(args.horizon_h)],
                             capture_output=True, text=True, env=dict(os.environ, COLUMNS="200"),
                             cwd=tempfile.gettempdir())  # not the checkout: "-c" puts the cwd first on sys.path
        if res.returncode:
            raise RuntimeError(res.stderr[-2000:])
        ms.append(float(re.search(r"Runtime/decision \(ms\)\s*[│|]?\s*([0-9.]+)", res.stdout).group(1)))
        n.append(int(re.search(r"Decisions\s*[│|]?\s*([0-9]+)", res.stdout).group(1)))
    return {"simulate_ms_per_decision": sum(m * k for m, k in zip(ms, n)) / sum(n), "simulate_decisions": sum(n)}


SECTIONS = {"single": _single, "eval": _eval, "simulate": _simulate}


def _child(path: str | None, argv: list[str]) -> dict:
    return run_child(__file__, path, argv)


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("sections", nargs="+", choices=tuple(SECTIONS))
    p.add_argument("--old", help="checkout of the old code to run side by side (its folder holding marl_restore/)")
    p.add_argument("--feeder", default="ieee123")
    p.add_argument("--crews", type=int, default=18)
    p.add_argument("--n", type=int, default=300, help="single: decisions timed")
    p.add_argument("--conv", default="sage")
    p.add_argument("--fresh", action="store_true", help="single: a fresh network instead of the shipped checkpoint")
    p.add_argument("--scenarios", type=int, default=8, help="eval: test scenarios")
    p.add_argument("--batch-envs", type=int, nargs="+", default=[1, 8], help="eval: lockstep sizes (new code)")
    p.add_argument("--sim-episodes", type=int, default=2, help="simulate: episodes")
    p.add_argument("--horizon-h", type=float, default=168.0)
    p.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.child:
        out = {}
        for s in args.sections:
            out.update(SECTIONS[s](args))
        print(json.dumps(out))
        return
    sub = [*args.sections, "--feeder", args.feeder, "--crews", str(args.crews), "--n", str(args.n), "--conv", args.conv,
           "--scenarios", str(args.scenarios), "--sim-episodes", str(args.sim_episodes), "--horizon-h",
           str(args.horizon_h), "--batch-envs", *map(str, args.batch_envs)] + (["--fresh"] if args.fresh else [])
    print(f"{args.feeder} K={args.crews}, horizon {args.horizon_h:g} h, 1 torch thread")
    for name, path in ([("old", args.old)] if args.old else []) + [("new", None)]:
        load = " ".join(f"{x:.2f}" for x in os.getloadavg())
        res = _child(path, sub)
        print(f"  {name:4s} (load {load}): " + "  ".join(f"{k} {v:.3f}" if isinstance(v, float) else f"{k} {v}"
                                                       for k, v in res.items()), flush=True)


if __name__ == "__main__":
    main()
