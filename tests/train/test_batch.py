"""The learner's batch: batched chunk evaluation (encode once, GRU scan, heads once) equals the per-step path."""

import numpy as np
import pytest
import torch

from marl_restore.models import RestorationPolicyNet, collate
from marl_restore.train import batch as batch_mod
from marl_restore.train.batch import BLOCK_KEYS, evaluate_chunks
from marl_restore.train.config import TrainConfig
from marl_restore.train.mappo import RunningMeanStd, build_batch, ppo_update
from marl_restore.train.rollout import EpisodeTask, RolloutPool


def _net():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=16, layers=2, gru_hidden=16)


@pytest.fixture(scope="module")
def mixed(toy_feeder):
    """Sampled episodes on two feeders and crew counts (so minibatches mix decision groups)."""
    cfg = TrainConfig(feeders=(toy_feeder, "ieee13"), crews=(2, 3), horizon_h=24.0, chunk_len=3, minibatch_size=24)
    tasks = [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5), EpisodeTask("ieee13", 3, "hurricane", 11, 6)]
    results = RolloutPool(0).run(_net(), tasks, cfg)
    return cfg, results


def _graph(batch, i):
    """Decision i as the HeteroData graph the per-step path collates."""
    grp = batch.groups[int(batch.group[i])]
    r = int(batch.row[i])
    o = {b: grp.blocks[b][r] for b in BLOCK_KEYS if b != "action_mask"}
    return grp.builder.build({"observation": o, "action_mask": grp.blocks["action_mask"][r]}, int(grp.agent[r]))


def per_step(net, batch, chunk_ids, actions):
    """The reference: every chunk stepped one decision at a time, a collated HeteroData batch per step."""
    chunks = [batch.chunks[c] for c in chunk_ids]
    h = batch.h_in[[int(ch[0]) for ch in chunks]]
    out = [[], [], [], []]
    for j in range(max(len(ch) for ch in chunks)):
        alive = [i for i, ch in enumerate(chunks) if len(ch) > j]
        idx = torch.as_tensor([int(chunks[i][j]) for i in alive])
        lp, ent, v, hn = net.evaluate(collate([_graph(batch, int(t)) for t in idx]), h[alive], actions[idx])
        h = h.index_copy(0, torch.as_tensor(alive), hn)
        for lst, x in zip(out, (idx, lp, ent, v)):
            lst.append(x)
    return [torch.cat(x) for x in out]


def _by_decision(idx, *vals):
    order = torch.argsort(idx)
    return [idx[order]] + [v[order] for v in vals]


def test_batch_groups_and_chunks(mixed):
    cfg, results = mixed
    b = build_batch(results, cfg, RunningMeanStd())
    assert len(b.groups) == 2 and {g.builder.n_crews for g in b.groups} == {2, 3}
    assert len(b) == sum(len(t["action"]) for r in results for t in r["trajectories"])
    assert sorted(np.concatenate(b.chunks).tolist()) == list(range(len(b)))  # every decision in one chunk
    assert all(len(ch) <= cfg.chunk_len and len(set(b.group[ch])) == 1 for ch in b.chunks)
    assert {len(ch) for ch in b.chunks} != {cfg.chunk_len}  # some chunks are shorter (trajectory ends)


def test_batched_chunks_equal_the_per_step_path_with_the_same_loss(mixed, monkeypatch):
    cfg, results = mixed
    b = build_batch(results, cfg, RunningMeanStd())
    net = _net().train()
    chunk_ids = np.random.default_rng(0).permutation(len(b.chunks))[:12]
    monkeypatch.setattr(batch_mod, "ENCODE_BYTES", 40_000)  # several encoder passes per group, too
    new = _by_decision(*evaluate_chunks(net, b, chunk_ids, b.actions))
    ref = _by_decision(*per_step(net, b, chunk_ids, b.actions))
    assert torch.equal(new[0], ref[0])
    for x, y in zip(new[1:], ref[1:]):
        torch.testing.assert_close(x, y, rtol=1e-4, atol=1e-5)
    # the same PPO-style loss and the same gradients
    grads = []
    for f in (evaluate_chunks, per_step):
        net.zero_grad()
        idx, logp, ent, v = f(net, b, chunk_ids, b.actions)
        ratio = (logp - b.old_logp[idx]).exp()
        loss = -(b.advantages[idx] * ratio).mean() + 0.5 * ((v - b.returns[idx]) ** 2).mean() - 0.01 * ent.mean()
        loss.backward()
        grads.append((float(loss), {n: p.grad.clone() for n, p in net.named_parameters()}))
    assert grads[0][0] == pytest.approx(grads[1][0], rel=1e-5, abs=1e-6)
    for n in grads[0][1]:
        torch.testing.assert_close(grads[0][1][n], grads[1][1][n], rtol=1e-3, atol=1e-6, msg=n)


@pytest.mark.parametrize("temperature", [1.0, 0.5])
def test_ppo_ratio_is_one_before_the_policy_moves(toy_feeder, temperature):
    """Rollouts at a temperature: with a zero learning rate every PPO ratio is 1 (no KL, nothing clipped),
    i.e. the update's log-probs are the behaviour policy's at that same temperature."""
    cfg = TrainConfig(feeders=(toy_feeder,), crews=(2,), horizon_h=24.0, chunk_len=3, minibatch_size=24,
                      temperature=temperature, epochs=2)
    results = RolloutPool(0).run(_net(), [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5)], cfg)
    vn = RunningMeanStd()
    b = build_batch(results, cfg, vn)
    vn.update(b.returns.numpy())
    net = _net()
    st = ppo_update(net, torch.optim.Adam(net.parameters(), lr=0.0), b, cfg, vn, 0.0, np.random.default_rng(0))
    assert st["approx_kl"] < 1e-6 and st["clip_frac"] == 0.0
    _, logp_t, _, _ = evaluate_chunks(net, b, np.arange(len(b.chunks)), b.actions, temperature)
    _, logp_1, _, _ = evaluate_chunks(net, b, np.arange(len(b.chunks)), b.actions, 1.0)
    if temperature != 1.0:  # the check can fail: at another temperature the log-probs differ
        assert not torch.allclose(logp_t, logp_1, atol=1e-3)


def test_ppo_update_on_a_mixed_feeder_batch(mixed):
    cfg, results = mixed
    vn = RunningMeanStd()
    b = build_batch(results, cfg, vn)
    vn.update(b.returns.numpy())
    net = _net()
    before = {k: v.clone() for k, v in net.state_dict().items()}
    st = ppo_update(net, torch.optim.Adam(net.parameters(), lr=1e-3), b, cfg, vn, 0.01, np.random.default_rng(0))
    assert all(np.isfinite(st[k]) for k in ("policy", "value", "entropy", "approx_kl", "clip_frac"))
    assert any(not torch.equal(before[k], v) for k, v in net.state_dict().items())
