"""Soft targets for behaviour cloning (``TrainConfig.soft_labels``): the expert's action distribution
is recorded at its temperature, kept by the datasets, and fitted by the cross-entropy
``-sum_a p_expert(a) log p_learner(a)``, which is the hard-label loss for a one-hot target."""

import copy

import numpy as np
import pytest
import torch

from marl_restore.models import RestorationPolicyNet
from marl_restore.models.checkpoint import save_checkpoint
from marl_restore.train.batch import evaluate_chunks
from marl_restore.train.config import TrainConfig
from marl_restore.train.dataset import load_dataset, save_dataset
from marl_restore.train.mappo import RunningMeanStd, build_batch, ppo_update
from marl_restore.train.rollout import EpisodeTask, RolloutPool

TASK = dict(family="hurricane", scenario_seed=1_000_003, sample_seed=5, mode="sample")


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    torch.manual_seed(3)
    net = RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)
    return str(save_checkpoint(tmp_path_factory.mktemp("soft") / "teacher.pt", net, None, {}, 0, None))


def _learner():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)


def _dagger(feeder, expert, soft, learner=None):
    cfg = TrainConfig(feeders=(feeder,), crews=(2,), horizon_h=24.0, expert=expert, soft_labels=soft).validate()
    task = EpisodeTask(feeder, 2, TASK["family"], TASK["scenario_seed"], TASK["sample_seed"], mode=TASK["mode"])
    return cfg, RolloutPool(0).run(learner or _learner(), [task], cfg)[0]


def _rows(result, key):
    return np.concatenate([tr[key] for tr in result["trajectories"]])


def test_soft_targets_are_the_teachers_tempered_softmax(toy_feeder, teacher):
    """At temperature 2 each target is p1^(1/2) renormalised, p1 the teacher's softmax at 1; every
    target is a distribution over the feasible actions whose argmax is the recorded label."""
    _, hard = _dagger(toy_feeder, teacher, 0.0)
    _, t1 = _dagger(toy_feeder, teacher, 1.0)
    _, t2 = _dagger(toy_feeder, teacher, 2.0)
    assert all("expert_probs" not in tr for tr in hard["trajectories"])
    np.testing.assert_array_equal(_rows(t1, "action"), _rows(hard, "action"))  # the learner acts the same
    p1, p2 = _rows(t1, "expert_probs"), _rows(t2, "expert_probs")
    mask = np.concatenate([tr["blocks"]["action_mask"] for tr in t1["trajectories"]]).astype(bool)
    assert p1.shape == mask.shape and len(p1) > 10
    np.testing.assert_allclose(p1.sum(1), 1.0, atol=1e-5)
    assert (p1[~mask] == 0).all() and (p2[~mask] == 0).all()
    np.testing.assert_array_equal(p1.argmax(1), _rows(t1, "expert"))
    np.testing.assert_array_equal(_rows(t2, "expert"), _rows(hard, "expert"))  # labels stay greedy
    want = np.sqrt(p1) / np.sqrt(p1).sum(1, keepdims=True)
    np.testing.assert_allclose(p2, want, atol=1e-5)
    assert (p2.max(1) <= p1.max(1) + 1e-6).all() and (p2.max(1) < p1.max(1) - 1e-3).any()  # softer


def test_a_heuristic_expert_gives_one_hot_targets(toy_feeder):
    _, res = _dagger(toy_feeder, "greedy-value", 1.5)
    p, label = _rows(res, "expert_probs"), _rows(res, "expert")
    np.testing.assert_array_equal(p, np.eye(p.shape[1], dtype=np.float32)[label])


def test_the_datasets_keep_the_soft_targets(toy_feeder, teacher, tmp_path):
    _, soft = _dagger(toy_feeder, teacher, 1.0)
    _, hard = _dagger(toy_feeder, teacher, 0.0)
    back = load_dataset(save_dataset([soft], tmp_path / "soft.npz"))[0]
    np.testing.assert_array_equal(_rows(back, "expert_probs"), _rows(soft, "expert_probs"))
    assert all("expert_probs" not in tr for tr in load_dataset(save_dataset([hard], tmp_path / "hard.npz"))[0]["trajectories"])


def test_the_soft_loss_is_the_cross_entropy_of_the_targets(toy_feeder, teacher):
    """The fifth output of evaluate_chunks is sum_a p(a) log q(a), with log q(a) read action by
    action from the same evaluation; the padded and masked entries add nothing."""
    cfg, res = _dagger(toy_feeder, teacher, 1.0)
    batch = build_batch([res], cfg, RunningMeanStd())
    assert batch.expert_probs is not None and batch.expert_probs.shape[0] == len(batch)
    net, chunks = _learner(), np.arange(len(batch.chunks))
    idx, logp, _, _, tll = evaluate_chunks(net, batch, chunks, batch.expert, 1.0, batch.expert_probs)
    np.testing.assert_allclose(logp.detach(), evaluate_chunks(net, batch, chunks, batch.expert)[1].detach(), atol=1e-6)
    P = batch.expert_probs[idx]
    by_hand = torch.zeros(len(idx), dtype=torch.float64)
    for a in range(P.shape[1]):
        la = evaluate_chunks(net, batch, chunks, torch.full_like(batch.expert, a))[1].detach().double()
        by_hand += torch.where(P[:, a] > 0, P[:, a].double() * la, torch.zeros_like(la))
    np.testing.assert_allclose(tll.detach().double(), by_hand, rtol=1e-5, atol=1e-5)
    assert (tll <= 1e-6).all() and (tll.detach() < logp.detach() + 1e-5).any()


def test_one_hot_targets_train_exactly_as_hard_labels(toy_feeder):
    """With a heuristic expert the soft targets are one-hot, so a cloning update moves the weights
    exactly as the hard-label one does."""
    cfg, res = _dagger(toy_feeder, "greedy-value", 1.0)
    soft = build_batch([res], cfg, RunningMeanStd())
    hard = copy.copy(soft)
    hard.expert_probs = None
    nets = []
    for b in (soft, hard):
        net = _learner()
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        st = ppo_update(net, opt, b, cfg, RunningMeanStd(), 0.0, np.random.default_rng(0), bc=True)
        nets.append((net, st))
    (a, sa), (b, sb) = nets
    assert sa["policy"] == pytest.approx(sb["policy"], rel=1e-5) and sa["accuracy"] == pytest.approx(sb["accuracy"])
    for pa, pb in zip(a.parameters(), b.parameters()):
        torch.testing.assert_close(pa, pb, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("value", [-1.0, float("inf"), float("nan"), True, "2"])
def test_bad_soft_labels_fail_with_one_line(value):
    with pytest.raises(ValueError, match=r"TrainConfig.soft_labels = .*: must be 0 \(hard labels\) or a positive") as ei:
        TrainConfig(soft_labels=value).validate()
    assert "\n" not in str(ei.value)
