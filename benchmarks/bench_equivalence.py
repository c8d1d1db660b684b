"""Old vs new inference: identical greedy actions with the shipped checkpoints on recorded episodes.

A child process with the old code on its path (``--old PATH``, e.g. a ``git worktree`` of the
branch point) records ``--episodes`` greedy ``mappo`` episodes per feeder with the shipped
checkpoint (``marl-restore`` replay files: every decision's action, top-k probabilities and
value). This checkout then plays the same scenarios -- each episode alone (``run_episode``) and all
of them in lockstep (``run_episodes``, one batched forward per step) -- and compares every
decision with the recording: the action, and the probabilities and values (largest differences
printed). The episodes use the test split's first seeds, families in equal shares.

    python benchmarks/bench_equivalence.py --old /work/wt11-old [--episodes 10] [--feeders ieee13:6 ieee123:12]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path


def _cases(args):
    from marl_restore.hazards import mixed_family, split_seeds

    for spec in args.feeders:
        feeder, k = spec.split(":")
        for i, s in enumerate(split_seeds("test", args.episodes)):
            yield feeder, int(k), mixed_family("mixed", i), int(s)


def _env(feeder, k, horizon_h):
    from marl_restore.envs import EnvConfig, env
    from marl_restore.sim import SimConfig

    return env(config=EnvConfig(feeder=feeder, family="mixed", split="test",
                                sim=SimConfig(n_crews=k, horizon_h=horizon_h)))


def _record(args) -> None:
    """(old code) one replay file per case in ``args.out``."""
    import torch

    from marl_restore.policies import make_policy
    from marl_restore.replay import record_episode

    torch.set_num_threads(1)
    for feeder, k, family, seed in _cases(args):
        record_episode(_env(feeder, k, args.horizon_h), make_policy("mappo"),
                       Path(args.out) / f"{feeder}_K{k}_{family}_{seed}.jsonl", label="old",
                       options={"scenario_seed": seed, "family": family})


def _decisions(path):
    from marl_restore.replay import load_replay

    rep = load_replay(path)
    return rep.decisions.to_dict("records"), rep.summary


class _Log:
    """Wraps a policy: logs each decision's action, top-5 probabilities and value (via explain)."""

    def __init__(self, policy):
        self.policy, self.log, self.name = policy, [], "log"

    def reset(self, env_info, seed=None):
        self.policy.reset(env_info, seed)

    def act(self, obs, agent):
        a = self.policy.act(obs, agent)
        self.log.append((agent, a, self.policy.explain(obs, agent)))
        return a

    def batch_key(self):
        return self.policy.batch_key()

    @classmethod
    def act_batch(cls, logs, observations, agents):
        acts = type(logs[0].policy).act_batch([x.policy for x in logs], observations, agents)
        for x, o, ag, a in zip(logs, observations, agents, acts):
            x.log.append((ag, a, x.policy.explain(o, ag)))
        return acts


def _compare(recorded, log) -> dict:
    import numpy as np

    n = min(len(recorded), len(log))
    same = sum(r["action"] == a and r["crew"] == ag for r, (ag, a, _) in zip(recorded, log))
    dp, dv = 0.0, 0.0
    for r, (_, _, ex) in zip(recorded, log):
        p = np.asarray(ex["probs"])
        for a, prob, _ in (r.get("top_k") if isinstance(r.get("top_k"), list) else []):
            dp = max(dp, abs(float(p[a]) - prob))
        if isinstance(r.get("value"), float) and np.isfinite(r["value"]):
            dv = max(dv, abs(float(ex["value"]) - r["value"]) / max(1.0, abs(r["value"])))
    return {"decisions": len(recorded), "played": len(log), "identical": same == n == len(recorded) == len(log),
            "max_prob_diff": dp, "max_value_rel_diff": dv}


def main(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--old", required=True, help="checkout of the old code (its folder holding marl_restore/)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per feeder")
    p.add_argument("--feeders", nargs="+", default=["ieee13:6", "ieee123:12"], help="feeder:K")
    p.add_argument("--horizon-h", type=float, default=168.0)
    p.add_argument("--record", action="store_true", help=argparse.SUPPRESS)
    p.add_argument("--out", help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.record:
        _record(args)
        return
    import torch

    from marl_restore.policies import EpisodeJob, make_policy, run_episode, run_episodes

    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, PYTHONPATH=str(Path(args.old).resolve()) + os.pathsep + os.environ.get("PYTHONPATH", ""))
        res = subprocess.run([sys.executable, __file__, "--record", "--out", tmp, "--old", args.old, "--episodes",
                              str(args.episodes), "--horizon-h", str(args.horizon_h), "--feeders", *args.feeders],
                             env=env, capture_output=True, text=True, cwd=tempfile.gettempdir())
        if res.returncode:
            raise RuntimeError(res.stderr[-3000:])
        cases = list(_cases(args))
        recorded = [_decisions(Path(tmp) / f"{f}_K{k}_{fam}_{s}.jsonl") for f, k, fam, s in cases]
        alone, lock = [], []
        for (feeder, k, fam, seed), (rec, summary) in zip(cases, recorded):
            log = _Log(make_policy("mappo"))
            m = run_episode(_env(feeder, k, args.horizon_h), log, options={"scenario_seed": seed, "family": fam})
            alone.append(dict(_compare(rec, log.log), ens_same=m["ens_mwh"] == summary["ens_mwh"]))
        for spec in args.feeders:  # lockstep: all episodes of a feeder at once
            idx = [i for i, c in enumerate(cases) if f"{c[0]}:{c[1]}" == spec]
            logs = [_Log(make_policy("mappo")) for _ in idx]
            envs = [_env(cases[i][0], cases[i][1], args.horizon_h) for i in idx]
            jobs = [EpisodeJob(e, x, options={"scenario_seed": cases[i][3], "family": cases[i][2]})
                    for e, x, i in zip(envs, logs, idx)]
            got = dict(run_episodes(jobs, n_envs=len(jobs)))
            for j, i in enumerate(idx):
                lock.append(dict(_compare(recorded[i][0], logs[j].log), ens_same=got[j]["ens_mwh"] == recorded[i][1]["ens_mwh"]))
    print(f"{len(cases)} recorded episodes (old code: {args.old}), horizon {args.horizon_h:g} h, shipped checkpoints")
    for name, rows in (("alone", alone), ("lockstep", lock)):
        n_id = sum(r["identical"] and r["ens_same"] for r in rows)
        print(f"  {name:8s}: {n_id}/{len(rows)} episodes with identical greedy actions and ENS; "
              f"{sum(r['decisions'] for r in rows)} decisions; max |prob diff| {max(r['max_prob_diff'] for r in rows):.2e}, "
              f"max relative value diff {max(r['max_value_rel_diff'] for r in rows):.2e}")
    for (f, k, fam, s), a, b in zip(cases, alone, lock):
        print(f"    {f} K={k} {fam:9s} {s}: {json.dumps(a)} lockstep identical={b['identical']}")


if __name__ == "__main__":
    main()
