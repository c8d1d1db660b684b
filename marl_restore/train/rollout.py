"""Episode collection for MAPPO in CPU worker processes.

Each worker keeps one environment (plus its :class:`~marl_restore.models.GraphBuilder` and a
expert heuristic, ``TrainConfig.expert``) per (feeder, K, horizon) and receives the current weights with every
batch of tasks. An episode yields one trajectory per crew, at that crew's decision epochs:
observation, action, log-prob, value, GRU state ``h_in``, the team reward accrued until the
crew's next decision (AEC ``last()`` at its next turn, or the episode's final accumulation),
``dt_h`` to that decision, ``done`` and ``active`` (0 where the mask allowed only HOLD).

Episodes end at termination or at the horizon; both count as ``done`` (the objective is
finite-horizon, so the horizon is not bootstrapped).
"""

from __future__ import annotations

import multiprocessing as mp
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass

import numpy as np
import torch

from ..envs.config import MIXED_FAMILIES, EnvConfig, RewardWeights
from ..hazards.families import SPLITS, split_seeds
from ..models.actor import masked_distribution
from ..models.graph import GraphBuilder
from ..models.policy_net import RestorationPolicyNet
from ..sim.config import SimConfig

__all__ = ["EpisodeTask", "RolloutPool", "sample_tasks", "eval_tasks", "play_episode", "MODES"]

#: ``sample``: behaviour policy samples (PPO); ``greedy``: argmax, metrics only (evaluation);
#: ``expert``: the expert heuristic acts (behaviour cloning).
MODES = ("sample", "greedy", "expert")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to play: where, which scenario, and how to act."""

    feeder: str
    n_crews: int
    family: str
    scenario_seed: int
    sample_seed: int
    mode: str = "sample"


# ---------------------------------------------------------------------------------------------- sampling
def _curriculum(cfg, update: int) -> tuple[tuple[str, ...], tuple[int, ...]]:
    families = MIXED_FAMILIES if cfg.family == "mixed" else (cfg.family,)
    crews = tuple(sorted(cfg.crews))
    if cfg.curriculum and update <= cfg.updates // 2:
        return families[:1], crews[: max(1, (len(crews) + 1) // 2)]
    return families, crews


def sample_tasks(cfg, update: int, mode: str = "sample") -> list[EpisodeTask]:
    """The training episodes of ``update`` (deterministic in ``cfg.seed`` and ``update``).

    Feeder, crew count, family and a train-split scenario seed are drawn per episode.
    """
    rng = np.random.default_rng(np.random.SeedSequence([int(cfg.seed), int(update), MODES.index(mode)]))
    families, crews = _curriculum(cfg, update)
    lo, hi = SPLITS["train"]
    tasks = []
    for _ in range(cfg.episodes_per_update):
        tasks.append(EpisodeTask(
            feeder=str(cfg.feeders[int(rng.integers(len(cfg.feeders)))]),
            n_crews=int(crews[int(rng.integers(len(crews)))]),
            family=str(families[int(rng.integers(len(families)))]),
            scenario_seed=int(rng.integers(lo, hi)),
            sample_seed=int(rng.integers(2**31 - 1)),
            mode=mode))
    return tasks


def eval_tasks(cfg) -> list[EpisodeTask]:
    """Greedy evaluation: the first ``eval_scenarios`` validation seeds for every feeder and
    evaluated crew count (families cycle through ``MIXED_FAMILIES`` for ``family="mixed"``)."""
    seeds = split_seeds("validation", cfg.eval_scenarios)
    out = []
    for feeder in cfg.feeders:
        for K in cfg.resolved_eval_crews():
            for i, s in enumerate(seeds):
                fam = MIXED_FAMILIES[i % len(MIXED_FAMILIES)] if cfg.family == "mixed" else cfg.family
                out.append(EpisodeTask(str(feeder), int(K), fam, int(s), int(s), "greedy"))
    return out


# ---------------------------------------------------------------------------------------------- worker
_SLOTS: dict = {}
_NET: dict = {}


def _init_worker() -> None:
    torch.set_num_threads(1)


def _slot(feeder: str, K: int, env_settings: dict):
    expert_name = env_settings.get("expert", "switch-greedy")
    key = (feeder, K, env_settings["horizon_h"], tuple(sorted(env_settings["reward"].items())), expert_name)
    s = _SLOTS.get(key)
    if s is None:
        from ..envs.restore_env import env as make_env
        from ..eval import heuristics  # noqa: F401  (registers the experts)
        from ..eval.policy import env_info, make_policy

        cfg = EnvConfig(feeder=feeder, n_crews=K, family="mixed", split="train",
                        reward=RewardWeights(**env_settings["reward"]),
                        sim=SimConfig(horizon_h=float(env_settings["horizon_h"])))
        e = make_env(config=cfg)
        info = env_info(e)
        s = _SLOTS[key] = (e, GraphBuilder(info["graph_edges"], K), make_policy(expert_name), info)
    return s


def _net(model_config: dict, state_dict: dict) -> RestorationPolicyNet:
    key = tuple(sorted(model_config.items()))
    net = _NET.get(key)
    if net is None:
        net = _NET[key] = RestorationPolicyNet.from_config(model_config)
    net.load_state_dict(state_dict)
    return net.eval()


def play_episode(net: RestorationPolicyNet, task: EpisodeTask, env_settings: dict, temperature: float = 1.0,
                 reward_scale: float = 1.0) -> dict:
    """Play one episode; returns ``{"task", "metrics", "trajectories"}`` (no trajectories when greedy)."""
    e, builder, expert, info = _slot(task.feeder, task.n_crews, env_settings)
    u = e.unwrapped
    e.reset(seed=task.scenario_seed, options={"scenario_seed": task.scenario_seed, "family": task.family})
    expert.reset(info)
    K = task.n_crews
    record = task.mode != "greedy"
    gen = torch.Generator().manual_seed(int(task.sample_seed))
    h = net.initial_state(K)
    keys = ("obs", "action", "logp", "value", "h_in", "reward", "dt_h", "done", "active", "expert")
    trajs = [{k: [] for k in keys} for _ in range(K)]
    pending = [False] * K
    team_reward = 0.0
    with torch.no_grad():
        for agent in e.agent_iter():
            obs, r, term, trunc, inf = e.last()
            k = u.agent_index[agent]
            if pending[k]:
                tr = trajs[k]
                tr["reward"].append(float(r) * reward_scale)
                tr["dt_h"].append(float(inf["dt_h"]))
                tr["done"].append(float(term or trunc))
                pending[k] = False
            if term or trunc:
                e.step(None)
                continue
            data = builder.build(obs, k)
            h_in = h[k:k + 1].clone()
            out = net(data, h_in)
            dist = masked_distribution(out.logits, out.mask, temperature)
            if task.mode == "greedy":
                a = int(dist.logits.argmax(-1)[0])
            elif task.mode == "expert":
                a = int(expert.act(obs, agent))
            else:
                a = int(torch.multinomial(dist.probs, 1, generator=gen)[0, 0])
            h[k] = out.h[0]
            if record:
                tr = trajs[k]
                tr["obs"].append(obs)
                tr["action"].append(a)
                tr["logp"].append(float(dist.log_prob(torch.tensor([a]))[0]))
                tr["value"].append(float(out.value[0]))
                tr["h_in"].append(h_in[0].numpy().copy())
                tr["active"].append(bool(np.count_nonzero(obs["action_mask"]) > 1))
                tr["expert"].append(int(expert.act(obs, agent)) if task.mode != "expert" else a)
                pending[k] = True
            e.step(a)
            if u.rewards:
                team_reward += float(next(iter(u.rewards.values())))
    summary = u.sim.metrics.summary()
    metrics = {"ens_mwh": float(summary["ens_mwh"]), "crit_t95_min": float(summary["crit_t95_min"]),
               "travel_km": float(summary["travel_km"]), "decisions": int(summary["decisions"]),
               "reward": team_reward, "feeder": u.feeder.name, "n_crews": K, "family": task.family,
               "seed": task.scenario_seed}
    out_trajs = []
    if record:
        for k, tr in enumerate(trajs):
            T = len(tr["action"])
            if T == 0:
                continue
            while len(tr["reward"]) < T:  # defensive: a decision the AEC loop never closed
                tr["reward"].append(0.0), tr["dt_h"].append(0.0), tr["done"].append(1.0)
            out_trajs.append({
                "obs": tr["obs"], "agent": k, "feeder": task.feeder, "n_crews": K,
                "action": np.asarray(tr["action"], np.int64), "logp": np.asarray(tr["logp"], np.float32),
                "value": np.asarray(tr["value"], np.float32), "h_in": np.stack(tr["h_in"]).astype(np.float32),
                "reward": np.asarray(tr["reward"], np.float32), "dt_h": np.asarray(tr["dt_h"], np.float32),
                "done": np.asarray(tr["done"], np.float32), "active": np.asarray(tr["active"], bool),
                "expert": np.asarray(tr["expert"], np.int64)})
    return {"task": task, "metrics": metrics, "trajectories": out_trajs}


def _run_chunk(model_config: dict, state_dict: dict, tasks: list, env_settings: dict, temperature: float,
               reward_scale: float) -> list[dict]:
    net = _net(model_config, state_dict)
    return [play_episode(net, t, env_settings, temperature, reward_scale) for t in tasks]


def graph_edges_for(feeder: str, K: int, env_settings: dict) -> dict:
    """The static graph edges of a (feeder, K) env (learner side, for building decision graphs)."""
    return _slot(feeder, K, env_settings)[3]["graph_edges"]


class RolloutPool:
    """Runs episode tasks on ``workers`` spawned processes (0: in this process); results come
    back in task order, and do not depend on the number of workers."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._ex = None
        if self.workers > 0:
            self._ex = ProcessPoolExecutor(max_workers=self.workers, mp_context=mp.get_context("spawn"),
                                           initializer=_init_worker)

    def run(self, net: RestorationPolicyNet, tasks: list[EpisodeTask], env_settings: dict,
            temperature: float = 1.0, reward_scale: float = 1.0) -> list[dict]:
        state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        cfg = net.config()
        if self._ex is None:
            return _run_chunk(cfg, state, tasks, env_settings, temperature, reward_scale)
        n = min(self.workers, len(tasks))
        chunks = [list(range(i, len(tasks), n)) for i in range(n)]
        futs = [self._ex.submit(_run_chunk, cfg, state, [tasks[j] for j in c], env_settings, temperature,
                                reward_scale) for c in chunks]
        out: list = [None] * len(tasks)
        for c, f in zip(chunks, futs):
            for j, res in zip(c, f.result()):
                out[j] = res
        return out

    def close(self) -> None:
        if self._ex is not None:
            self._ex.shutdown(wait=True, cancel_futures=True)
            self._ex = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
