import numpy as np
import torch

from marl_restore.models import RestorationPolicyNet
from marl_restore.train.config import TrainConfig
from marl_restore.train.rollout import EpisodeTask, RolloutPool, eval_tasks, sample_tasks

CFG = TrainConfig(horizon_h=48.0, reward_scale=1.0)


def _net():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)


def test_trajectories_per_crew(toy_feeder):
    task = EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5)
    res = RolloutPool(0).run(_net(), [task], CFG)[0]
    trajs = res["trajectories"]
    assert sorted(t["agent"] for t in trajs) == [0, 1]
    total = 0.0
    for tr in trajs:
        T = len(tr["action"])
        assert T == len(tr["blocks"]["action_mask"]) == len(tr["reward"]) == len(tr["dt_h"]) == tr["h_in"].shape[0]
        assert tr["done"][-1] == 1.0 and not tr["done"][:-1].any()  # one episode: done only at its end
        assert (tr["dt_h"] >= 0).all()
        np.testing.assert_array_equal(tr["h_in"][0], 0.0)  # GRU state starts at zero
        hold_only = np.array([np.count_nonzero(m) == 1 for m in tr["blocks"]["action_mask"]])
        np.testing.assert_array_equal(tr["active"], ~hold_only)
        total = max(total, tr["reward"].sum())
    # each crew's rewards are the team reward accrued after its first decision: bounded by the episode total
    assert total <= 1e-6 or total >= res["metrics"]["reward"] - 1e-6
    assert res["metrics"]["decisions"] == sum(len(t["action"]) for t in trajs)


def test_tasks_are_seeded_and_in_split():
    cfg = TrainConfig(feeders=("a", "b"), crews=(2, 3), family="mixed", episodes_per_update=6)
    a, b = sample_tasks(cfg, 3), sample_tasks(cfg, 3)
    assert a == b and a != sample_tasks(cfg, 4)
    assert all(0 <= t.scenario_seed < 1_000_000 for t in a)
    ev = eval_tasks(TrainConfig(crews=(3, 4, 5), eval_scenarios=4))
    assert len(ev) == 12 and {t.scenario_seed for t in ev} == {1_000_000, 1_000_001, 1_000_002, 1_000_003}
    assert {t.family for t in ev} == {"hurricane", "flood", "combined", "shifted"}


def test_worker_process_matches_in_process(toy_feeder):
    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_001, 9), EpisodeTask(toy_feeder, 2, "hurricane", 17, 3)]
    local = RolloutPool(0).run(_net(), tasks, CFG)
    with RolloutPool(1) as pool:
        remote = pool.run(_net(), tasks, CFG)
    for a, b in zip(local, remote):
        assert a["metrics"] == b["metrics"]
        np.testing.assert_array_equal(a["trajectories"][0]["action"], b["trajectories"][0]["action"])


def test_lockstep_rollouts_do_not_depend_on_the_envs_per_worker(toy_feeder):
    """Three episodes played one at a time or three in lockstep (one batched forward): the same bits."""
    from dataclasses import replace

    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_000 + i, 7 + i) for i in range(3)]
    tasks.append(EpisodeTask(toy_feeder, 2, "hurricane", 1_000_009, 1, mode="greedy"))
    one = RolloutPool(0).run(_net(), tasks, replace(CFG, rollout_envs=1))
    three = RolloutPool(0).run(_net(), tasks, replace(CFG, rollout_envs=3))
    for a, b in zip(one, three):
        assert a["metrics"] == b["metrics"] and len(a["trajectories"]) == len(b["trajectories"])
        for ta, tb in zip(a["trajectories"], b["trajectories"]):
            for k in ("action", "logp", "value", "h_in", "reward", "dt_h", "done", "active", "expert"):
                np.testing.assert_array_equal(ta[k], tb[k], err_msg=k)
            for k in ta["blocks"]:
                np.testing.assert_array_equal(ta["blocks"][k], tb["blocks"][k], err_msg=k)
    assert one[-1]["trajectories"] == []  # greedy episodes record nothing


def test_expert_labels_only_when_asked(toy_feeder):
    labelled, unlabelled = (RolloutPool(0).run(_net(), [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5, label=lab)],
                                               CFG)[0] for lab in (True, False))
    exp = np.concatenate([t["expert"] for t in labelled["trajectories"]])
    assert (exp >= 0).all() and (np.concatenate([t["expert"] for t in unlabelled["trajectories"]]) == -1).all()
    assert labelled["metrics"] == unlabelled["metrics"]  # labelling does not change the episode


def test_a_feeder_listed_twice_gets_twice_the_episodes():
    """Feeders are drawn uniformly over the list's entries, so listing one twice weights it (2 in 3)."""
    tasks = sample_tasks(TrainConfig(feeders=("a", "a", "b"), crews=(2,), episodes_per_update=3000), 1)
    share = sum(t.feeder == "a" for t in tasks) / len(tasks)
    assert abs(share - 2 / 3) < 4 * (2 / 9 / 3000) ** 0.5  # 4 binomial standard deviations
