"""Behaviour-cloning datasets: they round-trip exactly, a bad file fails with one line, and a BC
run from the MILP writes one per iteration and aggregates them (DAgger)."""

import numpy as np
import pytest
import torch

from marl_restore.envs.restore_env import env as make_env
from marl_restore.models import RestorationPolicyNet
from marl_restore.policies import make_policy, run_episode
from marl_restore.train.config import EXPERTS, TrainConfig
from marl_restore.train.dataset import FORMAT, DatasetError, load_dataset, save_dataset
from marl_restore.train.mappo import RunningMeanStd, build_batch, train
from marl_restore.train.rollout import EpisodeTask, RolloutPool, _RolloutActor

from .test_mappo import _tiny


@pytest.fixture(scope="module")
def labelled(toy_feeder):
    """Two episodes where the learner acts and the MILP labels every decision."""
    torch.manual_seed(0)
    net = RestorationPolicyNet(hidden=16, layers=2, gru_hidden=16)
    cfg = TrainConfig(feeders=(toy_feeder,), crews=(2,), horizon_h=24.0, expert="milp").validate()
    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5, mode="sample", label=True),
             EpisodeTask(toy_feeder, 2, "hurricane", 1_000_004, 6, mode="sample", label=True)]
    return cfg, RolloutPool(0).run(net, tasks, cfg)


def test_the_milp_is_an_expert():
    assert "milp" in EXPERTS
    with pytest.raises(ValueError, match="TrainConfig.expert = 'oracle'"):
        TrainConfig(expert="oracle").validate()


def test_a_dataset_round_trips_exactly(labelled, tmp_path):
    cfg, results = labelled
    n = sum(len(tr["action"]) for r in results for tr in r["trajectories"])
    assert n > 0
    assert all((tr["expert"] >= 0).all() for r in results for tr in r["trajectories"])  # every decision labelled
    path = save_dataset(results, tmp_path / "d" / "iter_001.npz")
    back = load_dataset(path)
    assert len(back) == len(results)
    for a, b in zip(results, back):
        assert a["metrics"]["ens_mwh"] == b["metrics"]["ens_mwh"]
        assert len(a["trajectories"]) == len(b["trajectories"])
        for ta, tb in zip(a["trajectories"], b["trajectories"]):
            assert (ta["feeder"], ta["n_crews"], ta["agent"]) == (tb["feeder"], tb["n_crews"], tb["agent"])
            for k in ("action", "expert", "logp", "value", "h_in", "reward", "dt_h", "done", "active"):
                np.testing.assert_array_equal(ta[k], tb[k])
                assert ta[k].dtype == tb[k].dtype
            assert set(ta["blocks"]) == set(tb["blocks"])
            for blk in ta["blocks"]:
                np.testing.assert_array_equal(ta["blocks"][blk], tb["blocks"][blk])
    # the batch built from the file is the batch built from memory
    b1 = build_batch(results, cfg, RunningMeanStd())
    b2 = build_batch(back, cfg, RunningMeanStd())
    assert torch.equal(b1.expert, b2.expert) and torch.equal(b1.actions, b2.actions)


def test_a_bad_dataset_fails_with_one_line(tmp_path):
    with pytest.raises(DatasetError, match="no such file"):
        load_dataset(tmp_path / "missing.npz")
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"PK\x03\x04 not a zip")
    with pytest.raises(DatasetError, match="cannot be read") as ei:
        load_dataset(bad)
    assert "\n" not in str(ei.value)
    other = tmp_path / "other.npz"
    np.savez(other, header=np.frombuffer(b'{"format": "something/else"}', np.uint8))
    with pytest.raises(DatasetError, match=f"expected '{FORMAT}'"):
        load_dataset(other)


def test_bc_from_the_milp_writes_and_aggregates_its_datasets(toy_feeder, tmp_path, monkeypatch):
    """--algo bc: no PPO update; DAgger with aggregation 2 fits iteration i on iterations i-1 and i."""
    from marl_restore.train import mappo as mappo_mod

    read = []
    orig = mappo_mod.load_dataset
    monkeypatch.setattr(mappo_mod, "load_dataset", lambda p: read.append(p.name) or orig(p))
    cfg = _tiny(toy_feeder, bc_warmstart_updates=3, dagger=True, updates=0, expert="milp", bc_aggregate=2)
    best = train(cfg, tmp_path / "bc", progress=False)
    assert read == ["iter_001.npz", "iter_001.npz", "iter_002.npz", "iter_002.npz", "iter_003.npz"]
    assert sorted(p.name for p in (tmp_path / "bc" / "bc_data").iterdir()) == [f"iter_00{i}.npz" for i in (1, 2, 3)]
    assert best.is_file()
    with pytest.raises(ValueError, match="TrainConfig.updates"):
        _tiny(toy_feeder, updates=0).validate()


def test_the_hindsight_incumbent_is_a_privileged_expert(toy_feeder):
    """``--expert hindsight``: the rollouts give the incumbent each episode's truth. Playing on its own
    it gets exactly the ENS it gets in evaluation, and it labels every decision the learner reaches
    (without the truth it could not act at all)."""
    assert "hindsight" in EXPERTS
    cfg = TrainConfig(feeders=(toy_feeder,), crews=(2,), horizon_h=24.0, expert="hindsight").validate()
    torch.manual_seed(0)
    net = RestorationPolicyNet(hidden=16, layers=2, gru_hidden=16)
    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5, mode="expert"),
             EpisodeTask(toy_feeder, 2, "hurricane", 1_000_004, 6, mode="sample", label=True)]
    played, learner = RolloutPool(0).run(net, tasks, cfg)
    e = make_env(config=cfg.env_config(toy_feeder, 2))
    alone = run_episode(e, make_policy("hindsight"), options={"scenario_seed": 1_000_003, "family": "hurricane"},
                        seed=1_000_003)
    assert played["metrics"]["ens_mwh"] == pytest.approx(alone["ens_mwh"], rel=1e-12)
    labels = np.concatenate([tr["expert"] for tr in learner["trajectories"]])
    assert len(labels) > 0 and (labels >= 0).all()
    # where nothing reads the expert (validation, PPO without labels) it is not given the truth
    expert = make_policy("hindsight")
    for mode, label, wanted in (("greedy", False, False), ("sample", False, False), ("sample", True, True)):
        actor = _RolloutActor(net, None, expert, EpisodeTask(toy_feeder, 2, "hurricane", 1, 1, mode=mode, label=label),
                              1.0, 1.0)
        assert actor.uses_hindsight is wanted
