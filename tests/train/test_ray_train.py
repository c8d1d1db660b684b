"""Training rollouts on the ray backend: Ray actors, the weights put in the object store once per
update, and the local backend's results (episodes, then the trained weights and logged metrics).

Runs on a real local Ray (2 CPUs, started once for the module); fails where Ray is missing.
"""

import os

import numpy as np
import pytest
import ray
import torch

from marl_restore.models import RestorationPolicyNet
from marl_restore.models.checkpoint import load_checkpoint
from marl_restore.train.config import TrainConfig
from marl_restore.train.mappo import train
from marl_restore.train.rollout import EpisodeTask, RolloutPool

from .test_mappo import _scalars, _tiny

CFG = TrainConfig(horizon_h=48.0, reward_scale=1.0)


@pytest.fixture(scope="module")
def ray_cluster():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    assert ray.cluster_resources()["CPU"] == 2
    yield
    ray.shutdown()


def _net():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)


def test_ray_actors_play_the_local_episodes_with_one_put_per_update(ray_cluster, toy_feeder, monkeypatch):
    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_000 + i, 7 + i) for i in range(3)]
    local = RolloutPool(0).run(_net(), tasks, CFG)
    puts = []
    real_put = ray.put
    monkeypatch.setattr(ray, "put", lambda obj, **kw: puts.append(obj) or real_put(obj, **kw))  # counts, then Ray's own
    with RolloutPool(2, backend="ray") as pool:
        remote = pool.run(_net(), tasks, CFG)
        again = pool.run(_net(), tasks, CFG)  # the same actors: what they cached does not change results
        pids = pool._pool.worker_pids()
    assert len(puts) == 2 and set(puts[0]) == set(_net().state_dict())  # the weights, once per run
    assert len(pids) == 2 and os.getpid() not in pids
    for res in (remote, again):
        for a, b in zip(local, res):
            assert a["metrics"] == b["metrics"]
            assert len(a["trajectories"]) == len(b["trajectories"]) == 2
            for ta, tb in zip(a["trajectories"], b["trajectories"]):
                for k in ("action", "logp", "value", "h_in", "reward", "dt_h", "done", "active"):
                    np.testing.assert_array_equal(ta[k], tb[k])


def test_training_on_ray_gives_the_local_weights_and_metrics(ray_cluster, toy_feeder, tmp_path):
    runs = {}
    for name, kw in {"local": dict(workers=0), "ray": dict(workers=2, backend="ray")}.items():
        train(_tiny(toy_feeder, updates=2, episodes_per_update=3, **kw), tmp_path / name, progress=False)
        runs[name] = tmp_path / name
    a, b = (load_checkpoint(r / "last.pt") for r in runs.values())
    assert a["update"] == b["update"] == 2
    wa, wb = a["state_dict"], b["state_dict"]
    assert wa.keys() == wb.keys()
    for k in wa:
        assert torch.equal(wa[k], wb[k]), k
    sa, sb = (_scalars(r) for r in runs.values())
    for tag in ("charts/episode_ens_mwh", "charts/episode_reward", "losses/policy", "losses/value", "eval/reward"):
        assert sa[tag] == sb[tag], tag
    init = _net().state_dict()  # train() seeds torch with cfg.seed (0) before building the same net
    assert init.keys() == wa.keys() and any(not torch.equal(init[k], wa[k]) for k in wa)  # it did learn
