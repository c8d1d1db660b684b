"""Episode collection for MAPPO in CPU worker processes.

Each worker keeps one environment (plus its :class:`~marl_restore.models.GraphBuilder` and the
expert heuristic, ``TrainConfig.expert``) per environment configuration and receives the current
weights with every batch of tasks. An episode is played by :func:`~marl_restore.policies.run_episode`
with the network (or the expert) as the policy. An episode yields one trajectory per crew, at that crew's decision epochs:
observation, action, log-prob, value, GRU state ``h_in``, the team reward accrued until the
crew's next decision (AEC ``last()`` at its next turn, or the episode's final accumulation),
``dt_h`` to that decision, ``done`` and ``active`` (0 where the mask allowed only HOLD).

Episodes end at termination or at the horizon; both count as ``done`` (the objective is
finite-horizon, so the horizon is not bootstrapped).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ..envs.restore_env import env as make_env
from ..hazards.families import MIXED_FAMILIES, SPLITS, mixed_family, split_seeds
from ..models.actor import masked_distribution
from ..models.graph import GraphBuilder
from ..models.policy_net import RestorationPolicyNet
from ..policies import env_info, make_policy, run_episode
from ..workers import WorkerPool
from .config import TrainConfig

__all__ = ["EpisodeTask", "RolloutPool", "sample_tasks", "eval_tasks", "play_episode", "graph_edges_for", "MODES"]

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
    return [EpisodeTask(str(feeder), int(K), mixed_family(cfg.family, i), int(s), int(s), "greedy")
            for feeder in cfg.feeders for K in cfg.resolved_eval_crews() for i, s in enumerate(seeds)]


# ---------------------------------------------------------------------------------------------- worker
_SLOTS: dict = {}
_NET: dict = {}
_KEYS = ("obs", "action", "logp", "value", "h_in", "reward", "dt_h", "done", "active", "expert")


def _slot(cfg: TrainConfig, feeder: str, K: int):
    env_cfg = cfg.env_config(feeder, K)
    key = (env_cfg, cfg.expert)
    s = _SLOTS.get(key)
    if s is None:
        e = make_env(config=env_cfg)
        info = env_info(e)
        s = _SLOTS[key] = (e, GraphBuilder(info["graph_edges"], K), make_policy(cfg.expert), info)
    return s


def _net(model_config: dict, state_dict: dict) -> RestorationPolicyNet:
    key = tuple(sorted(model_config.items()))
    net = _NET.get(key)
    if net is None:
        net = _NET[key] = RestorationPolicyNet.from_config(model_config)
    net.load_state_dict(state_dict)
    return net.eval()


class _RolloutActor:
    """The network (or, in ``expert`` mode, the expert) as the policy of one episode, recording
    every crew's trajectory; :meth:`on_turn` closes a crew's previous decision with the reward
    accrued until its next turn."""

    name = "rollout"

    def __init__(self, net: RestorationPolicyNet, builder: GraphBuilder, expert, task: "EpisodeTask",
                 temperature: float, reward_scale: float):
        self.net, self.builder, self.expert, self.task = net, builder, expert, task
        self.temperature, self.reward_scale = temperature, reward_scale
        self.record = task.mode != "greedy"
        self.gen = torch.Generator().manual_seed(int(task.sample_seed))
        K = task.n_crews
        self.h = net.initial_state(K)
        self.trajs = [{k: [] for k in _KEYS} for _ in range(K)]
        self.pending = [False] * K
        self.index: dict[str, int] = {}
        self.team_reward = 0.0

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.index = {a: k for k, a in enumerate(env_info["agents"])}
        self.expert.reset(env_info)

    def on_turn(self, agent: str, reward: float, term: bool, trunc: bool, info: dict) -> None:
        k = self.index[agent]
        if self.pending[k]:
            tr = self.trajs[k]
            tr["reward"].append(float(reward) * self.reward_scale)
            tr["dt_h"].append(float(info["dt_h"]))
            tr["done"].append(float(term or trunc))
            self.pending[k] = False

    def act(self, obs: dict, agent: str) -> int:
        k, mode = self.index[agent], self.task.mode
        h_in = self.h[k:k + 1].clone()
        with torch.no_grad():
            out = self.net(self.builder.build(obs, k), h_in)
            dist = masked_distribution(out.logits, out.mask, self.temperature)
        if mode == "greedy":
            a = int(dist.logits.argmax(-1)[0])
        elif mode == "expert":
            a = int(self.expert.act(obs, agent))
        else:
            a = int(torch.multinomial(dist.probs, 1, generator=self.gen)[0, 0])
        self.h[k] = out.h[0]
        if self.record:
            tr = self.trajs[k]
            tr["obs"].append(obs)
            tr["action"].append(a)
            tr["logp"].append(float(dist.log_prob(torch.tensor([a]))[0]))
            tr["value"].append(float(out.value[0]))
            tr["h_in"].append(h_in[0].numpy().copy())
            tr["active"].append(bool(np.count_nonzero(obs["action_mask"]) > 1))
            tr["expert"].append(int(self.expert.act(obs, agent)) if mode != "expert" else a)
            self.pending[k] = True
        return a

    def add_step_reward(self, rewards: dict) -> None:
        if rewards:
            self.team_reward += float(next(iter(rewards.values())))

    def trajectories(self) -> list[dict]:
        out = []
        if not self.record:
            return out
        task = self.task
        for k, tr in enumerate(self.trajs):
            T = len(tr["action"])
            if T == 0:
                continue
            while len(tr["reward"]) < T:  # defensive: a decision the AEC loop never closed
                tr["reward"].append(0.0), tr["dt_h"].append(0.0), tr["done"].append(1.0)
            out.append({
                "obs": tr["obs"], "agent": k, "feeder": task.feeder, "n_crews": task.n_crews,
                "action": np.asarray(tr["action"], np.int64), "logp": np.asarray(tr["logp"], np.float32),
                "value": np.asarray(tr["value"], np.float32), "h_in": np.stack(tr["h_in"]).astype(np.float32),
                "reward": np.asarray(tr["reward"], np.float32), "dt_h": np.asarray(tr["dt_h"], np.float32),
                "done": np.asarray(tr["done"], np.float32), "active": np.asarray(tr["active"], bool),
                "expert": np.asarray(tr["expert"], np.int64)})
        return out


def play_episode(net: RestorationPolicyNet, task: EpisodeTask, cfg: TrainConfig) -> dict:
    """Play one episode; returns ``{"task", "metrics", "trajectories"}`` (no trajectories when greedy)."""
    e, builder, expert, _ = _slot(cfg, task.feeder, task.n_crews)
    u = e.unwrapped
    actor = _RolloutActor(net, builder, expert, task, cfg.temperature, cfg.reward_scale)
    summary = run_episode(e, actor, options={"scenario_seed": task.scenario_seed, "family": task.family},
                          seed=task.scenario_seed, on_turn=actor.on_turn,
                          on_step=lambda _t: actor.add_step_reward(u.rewards))
    metrics = {"ens_mwh": float(summary["ens_mwh"]), "crit_t95_min": float(summary["crit_t95_min"]),
               "travel_km": float(summary["travel_km"]), "decisions": int(summary["decisions"]),
               "reward": actor.team_reward, "feeder": u.feeder.name, "n_crews": task.n_crews, "family": task.family,
               "seed": task.scenario_seed}
    return {"task": task, "metrics": metrics, "trajectories": actor.trajectories()}


def _run_chunk(model_config: dict, state_dict: dict, tasks: list, cfg: TrainConfig) -> list[dict]:
    net = _net(model_config, state_dict)
    return [play_episode(net, t, cfg) for t in tasks]


def graph_edges_for(cfg: TrainConfig, feeder: str, K: int) -> dict:
    """The static graph edges of a (feeder, K) env (learner side, for building decision graphs)."""
    return _slot(cfg, feeder, K)[3]["graph_edges"]


class RolloutPool:
    """Runs episode tasks on ``workers`` spawned processes (0: in this process); results come
    back in task order, and do not depend on the number of workers."""

    def __init__(self, workers: int):
        self.workers = int(workers)
        self._pool = WorkerPool(self.workers, torch_threads=1)

    def run(self, net: RestorationPolicyNet, tasks: list[EpisodeTask], cfg: TrainConfig) -> list[dict]:
        state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        mc = net.config()
        n = max(1, min(self.workers, len(tasks)))
        chunks = [list(range(i, len(tasks), n)) for i in range(n)]
        out: list = [None] * len(tasks)
        for c, res in zip(chunks, self._pool.map(_run_chunk, [(mc, state, [tasks[j] for j in c], cfg) for c in chunks])):
            for j, r in zip(c, res):
                out[j] = r
        return out

    def close(self) -> None:
        self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self._pool.close(terminate=exc_type is not None)
