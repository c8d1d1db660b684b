"""Episode collection for MAPPO in CPU worker processes.

Each worker receives the current weights with every batch of tasks and plays
``TrainConfig.rollout_envs`` episodes at once in lockstep (:func:`~marl_restore.policies.run_episodes`):
the pending decisions of all of them go through one batched forward of the network
(:meth:`_RolloutActor.act_batch`). It keeps one environment and one expert heuristic
(``TrainConfig.expert_for`` its feeder) per environment configuration and lockstep slot. An episode's result does
not depend on the episodes it shared the lockstep with: the network is row-stable on the batched
path and every episode samples from its own generator (seeded by ``sample_seed``).

An episode yields one trajectory per crew, at that crew's decision epochs: the observation blocks
stacked over its decisions (``blocks``, see :data:`.batch.BLOCK_KEYS`), action, log-prob, value,
GRU state ``h_in``, the team reward accrued until the crew's next decision (AEC ``last()`` at its
next turn, or the episode's final accumulation), ``dt_h`` to that decision, ``done``, ``active``
(0 where the mask allowed only HOLD) and the expert's action (when the task asks for labels), with
``expert_probs``, the expert's action distribution (T, n_actions), when ``TrainConfig.soft_labels``
asks for soft targets.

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
from ..models.graph import builder_for, stack_observations
from ..models.policy_net import RestorationPolicyNet
from ..policies import EpisodeJob, env_info, make_policy, run_episodes
from ..policies.learned import LearnedPolicy, forward_groups
from ..workers import RayPool, WorkerPool
from .config import TrainConfig

__all__ = ["EpisodeTask", "RolloutPool", "sample_tasks", "eval_tasks", "play_episode", "play_episodes", "graph_edges_for",
           "MODES", "make_expert"]

#: ``sample``: behaviour policy samples (PPO); ``greedy``: argmax, metrics only (evaluation);
#: ``expert``: the expert heuristic acts (behaviour cloning).
MODES = ("sample", "greedy", "expert")


@dataclass(frozen=True)
class EpisodeTask:
    """One episode to play: where, which scenario, and how to act.

    ``label``: record the expert's action at every decision (behaviour cloning and DAgger need
    it; PPO does not, and its trajectories then hold -1).
    """

    feeder: str
    n_crews: int
    family: str
    scenario_seed: int
    sample_seed: int
    mode: str = "sample"
    label: bool = True


# ---------------------------------------------------------------------------------------------- sampling
def _curriculum(cfg, update: int) -> tuple[tuple[str, ...], tuple[int, ...]]:
    families = MIXED_FAMILIES if cfg.family == "mixed" else (cfg.family,)
    crews = tuple(sorted(cfg.crews))
    if cfg.curriculum and update <= cfg.updates // 2:
        return families[:1], crews[: max(1, (len(crews) + 1) // 2)]
    return families, crews


def sample_tasks(cfg, update: int, mode: str = "sample", label: bool = True) -> list[EpisodeTask]:
    """The training episodes of ``update`` (deterministic in ``cfg.seed`` and ``update``).

    Feeder, crew count, family and a train-split scenario seed are drawn per episode; ``label``
    asks for the expert's actions (see :class:`EpisodeTask`).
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
            mode=mode, label=bool(label)))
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
_KEYS = ("obs", "action", "logp", "value", "h_in", "reward", "dt_h", "done", "active", "expert", "expert_probs")


def _slot(cfg: TrainConfig, feeder: str, K: int, slot: int = 0):
    """(env, graph builder, expert, env_info) of one environment configuration and lockstep slot."""
    env_cfg = cfg.env_config(feeder, K)
    expert = cfg.expert_for(feeder)
    key = (env_cfg, expert, cfg.soft_labels, int(slot))
    s = _SLOTS.get(key)
    if s is None:
        e = make_env(config=env_cfg)
        info = env_info(e)
        s = _SLOTS[key] = (e, builder_for(info["graph_edges"], K), make_expert(expert, cfg.soft_labels or 1.0), info)
    return s


def make_expert(name: str, temperature: float = 1.0):
    """The expert policy ``name``: a checkpoint path (``*.pt``: its greedy actions, with its own GRU
    memory of the crews' decisions) or a registered policy name. A trained expert's
    ``action_probs`` (soft targets) are its softmax at ``temperature``; its actions stay greedy."""
    if name.endswith(".pt"):
        return make_policy("mappo", checkpoint=name, temperature=temperature)
    policy = make_policy(name)
    if isinstance(policy, LearnedPolicy):
        policy.temperature = float(temperature)
    return policy


def _soft_target(expert, obs: dict, agent: str, action: int) -> np.ndarray:
    """The expert's action distribution at a decision: a trained expert's softmax, else a one-hot."""
    if isinstance(expert, LearnedPolicy):
        return np.asarray(expert.action_probs(obs, agent), np.float32)
    p = np.zeros(len(obs["action_mask"]), np.float32)
    p[action] = 1.0
    return p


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
    accrued until its next turn. Actors of one network act together in :meth:`act_batch`."""

    name = "rollout"

    def __init__(self, net: RestorationPolicyNet, builder, expert, task: "EpisodeTask",
                 temperature: float, reward_scale: float, soft: bool = False):
        self.net, self.builder, self.expert, self.task = net, builder, expert, task
        self.temperature, self.reward_scale = temperature, reward_scale
        self.record = task.mode != "greedy"
        #: the expert is read in this episode: it plays, or it labels the recorded decisions
        self.reads_expert = task.mode == "expert" or (self.record and bool(task.label))
        #: record the expert's action distribution too (soft targets)
        self.soft = bool(soft) and self.record and self.reads_expert
        self.gen = torch.Generator().manual_seed(int(task.sample_seed))
        K = task.n_crews
        self.h = net.initial_state(K)
        self.trajs = [{k: [] for k in _KEYS} for _ in range(K)]
        self.pending = [False] * K
        self.index: dict[str, int] = {}
        self.team_reward = 0.0

    @property
    def uses_hindsight(self) -> bool:
        """A privileged expert (``hindsight``) is given the episode's truth: the episode loop calls
        :meth:`see_scenario` after :meth:`reset`, as for the expert on its own. Only in episodes
        where the expert acts or labels: elsewhere its plan (an LP and a few private episodes) is
        never read."""
        return self.reads_expert and bool(getattr(self.expert, "uses_hindsight", False))

    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.index = {a: k for k, a in enumerate(env_info["agents"])}
        self.expert.reset(env_info, seed)

    def see_scenario(self, scenario, feeder, sim_config, env_config=None) -> None:
        self.expert.see_scenario(scenario, feeder, sim_config, env_config)

    def on_turn(self, agent: str, reward: float, term: bool, trunc: bool, info: dict) -> None:
        k = self.index[agent]
        if self.pending[k]:
            tr = self.trajs[k]
            tr["reward"].append(float(reward) * self.reward_scale)
            tr["dt_h"].append(float(info["dt_h"]))
            tr["done"].append(float(term or trunc))
            self.pending[k] = False

    def act(self, obs: dict, agent: str) -> int:
        return self.act_batch([self], [obs], [agent])[0]

    def batch_key(self):
        return id(self.net), self.temperature

    @classmethod
    def act_batch(cls, actors: list["_RolloutActor"], observations: list[dict], agents: list[str]) -> list[int]:
        """Every actor's decision from one batched forward (the same numbers as one forward each)."""
        ks = [a.index[ag] for a, ag in zip(actors, agents)]
        h_in = torch.stack([a.h[k] for a, k in zip(actors, ks)])
        actions: list = [None] * len(actors)
        for idx, out in forward_groups(actors[0].net, [a.builder for a in actors], observations, ks, h_in):
            with torch.no_grad():
                dist = masked_distribution(out.logits, out.mask, actors[0].temperature)
                probs, logp_all = dist.probs, dist.logits  # Categorical's logits are the log-probabilities
            for j, i in enumerate(idx):
                actions[i] = actors[i]._decide(observations[i], agents[i], ks[i], h_in[i], probs[j], logp_all[j],
                                               float(out.values[j]), out.h[j])
        return actions

    def _decide(self, obs: dict, agent: str, k: int, h_in, probs, logp_all, value: float, h_new) -> int:
        mode = self.task.mode
        if mode == "greedy":
            a = int(logp_all.argmax())
        elif mode == "expert":
            a = int(self.expert.act(obs, agent))
        else:
            a = int(torch.multinomial(probs[None], 1, generator=self.gen)[0, 0])
        self.h[k] = h_new
        if self.record:
            tr = self.trajs[k]
            tr["obs"].append(obs)
            tr["action"].append(a)
            tr["logp"].append(float(logp_all[a]))
            tr["value"].append(value)
            tr["h_in"].append(h_in.numpy().copy())
            tr["active"].append(bool(np.count_nonzero(obs["action_mask"]) > 1))
            label = a if mode == "expert" else int(self.expert.act(obs, agent)) if self.reads_expert else -1
            tr["expert"].append(label)
            if self.soft:
                tr["expert_probs"].append(_soft_target(self.expert, obs, agent, label))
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
                "blocks": stack_observations(tr["obs"]), "agent": k, "feeder": task.feeder, "n_crews": task.n_crews,
                "action": np.asarray(tr["action"], np.int64), "logp": np.asarray(tr["logp"], np.float32),
                "value": np.asarray(tr["value"], np.float32), "h_in": np.stack(tr["h_in"]).astype(np.float32),
                "reward": np.asarray(tr["reward"], np.float32), "dt_h": np.asarray(tr["dt_h"], np.float32),
                "done": np.asarray(tr["done"], np.float32), "active": np.asarray(tr["active"], bool),
                "expert": np.asarray(tr["expert"], np.int64)})
            if self.soft:
                out[-1]["expert_probs"] = np.stack(tr["expert_probs"])
            tr["obs"] = []  # the blocks hold them now
        return out


def _result(task: EpisodeTask, actor: _RolloutActor, summary: dict, feeder_name: str) -> dict:
    metrics = {"ens_mwh": float(summary["ens_mwh"]), "crit_t95_min": float(summary["crit_t95_min"]),
               "crit_out_h": float(summary["crit_out_h"]),
               "travel_km": float(summary["travel_km"]), "decisions": int(summary["decisions"]),
               "reward": actor.team_reward, "feeder": feeder_name, "n_crews": task.n_crews, "family": task.family,
               "seed": task.scenario_seed}
    return {"task": task, "metrics": metrics, "trajectories": actor.trajectories()}


def play_episodes(net: RestorationPolicyNet, tasks: list[EpisodeTask], cfg: TrainConfig) -> list[dict]:
    """Play ``tasks``, ``cfg.rollout_envs`` at once in lockstep; results in task order, each
    ``{"task", "metrics", "trajectories"}`` (no trajectories when greedy)."""
    jobs, actors = [], []
    for task in tasks:
        builder, expert = _slot(cfg, task.feeder, task.n_crews)[1:3]
        actor = _RolloutActor(net, builder, expert, task, cfg.temperature, cfg.reward_scale, cfg.soft_labels > 0)
        actors.append(actor)
        jobs.append(EpisodeJob(task, actor, options={"scenario_seed": task.scenario_seed, "family": task.family},
                               seed=task.scenario_seed, on_turn=actor.on_turn))
    envs: dict[int, object] = {}

    def env_for(job: EpisodeJob, slot: int):
        e, _, expert, _ = _slot(cfg, job.env.feeder, job.env.n_crews, slot)
        job.policy.expert = expert  # the expert of this slot: no two running episodes share one
        u = e.unwrapped
        job.on_step = lambda _t, a=job.policy, u=u: a.add_step_reward(u.rewards)
        envs[id(job)] = u
        return e

    out: list = [None] * len(tasks)
    for i, summary in run_episodes(jobs, n_envs=cfg.rollout_envs, env_for=env_for):
        out[i] = _result(tasks[i], actors[i], summary, envs.pop(id(jobs[i])).feeder.name)
    return out


def play_episode(net: RestorationPolicyNet, task: EpisodeTask, cfg: TrainConfig) -> dict:
    """Play one episode; returns ``{"task", "metrics", "trajectories"}`` (no trajectories when greedy)."""
    return play_episodes(net, [task], cfg)[0]


def _run_chunk(model_config: dict, state_dict: dict, tasks: list, cfg: TrainConfig) -> list[dict]:
    return play_episodes(_net(model_config, state_dict), tasks, cfg)


def graph_edges_for(cfg: TrainConfig, feeder: str, K: int) -> dict:
    """The static graph edges of a (feeder, K) env (learner side, for building decision graphs)."""
    return _slot(cfg, feeder, K)[3]["graph_edges"]


class RolloutPool:
    """Runs episode tasks on ``workers`` spawned processes (0: in this process), or with
    ``backend="ray"`` on Ray actors (one per CPU of the cluster: a local Ray with ``workers`` CPUs,
    or the one at ``address``); results come back in task order, and depend on neither."""

    def __init__(self, workers: int, backend: str = "local", address: str | None = None):
        self.workers = int(workers)
        self.backend = backend
        if backend == "ray":
            # actors: each keeps its envs and network between updates, like a spawned worker
            self._pool = RayPool(num_cpus=max(1, self.workers), address=address, torch_threads=1, actors=True)
        else:
            self._pool = WorkerPool(self.workers, torch_threads=1)

    def run(self, net: RestorationPolicyNet, tasks: list[EpisodeTask], cfg: TrainConfig) -> list[dict]:
        state = {k: v.detach().cpu().clone() for k, v in net.state_dict().items()}
        mc = net.config()
        slots = self._pool.slots if self.backend == "ray" else self.workers
        n = max(1, min(slots, len(tasks)))
        chunks = [list(range(i, len(tasks), n)) for i in range(n)]
        weights = self._pool.put(state)  # Ray: in the object store once, every actor reads that copy
        out: list = [None] * len(tasks)
        for c, res in zip(chunks, self._pool.map(_run_chunk, [(mc, weights, [tasks[j] for j in c], cfg) for c in chunks])):
            for j, r in zip(c, res):
                out[j] = r
        return out

    def close(self) -> None:
        self._pool.close()

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, tb):
        self._pool.close(terminate=exc_type is not None)
