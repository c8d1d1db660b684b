"""Graph policy models: shapes, masking, crew equivariance, feeder transfer, batching."""

import numpy as np
import pytest
import torch

from marl_restore.envs import FEATURES, env
from marl_restore.policies import LearnedPolicy, env_info
from marl_restore.models import (GraphBuilder, NODE_DIMS, RestorationPolicyNet, collate,
                                 masked_distribution, select_actions)

torch.set_num_threads(1)

# ---------------------------------------------------------------- a hand-made 4-bus feeder
# buses 0-1-2, 1-3; components: c0..c2 on the three branches (c2 is the switch), c3, c4 service
# transformers at buses 2 and 3; a fuse on c1; sections 0 (no component) and 1 (c0 first);
# roads: 5 nodes, 5 segments; K = 2 crews.
N_BUS, N_COMP, N_ROAD, N_SW, N_FUSE, N_SEC, K = 4, 5, 5, 1, 1, 2, 2
BRANCHES = np.array([[0, 1], [1, 2], [1, 3]]).T
SEGMENTS = np.array([[0, 1], [1, 2], [2, 3], [3, 4], [1, 4]]).T
N_ACT = N_COMP + N_SW + N_FUSE + N_SEC + SEGMENTS.shape[1] + 2


def tiny_edges():
    cb = np.array([[0, 0, 1, 1, 2, 2, 3, 4], [0, 1, 1, 2, 1, 3, 2, 3]])
    return {("bus", "feeder", "bus"): np.concatenate([BRANCHES, BRANCHES[::-1]], 1),
            ("component", "on", "bus"): cb,
            ("component", "at", "road"): np.stack([np.arange(N_COMP), np.arange(N_COMP)]),
            ("road", "segment", "road"): np.concatenate([SEGMENTS, SEGMENTS[::-1]], 1),
            ("switch", "is", "component"): np.array([[0], [2]]), ("fuse", "is", "component"): np.array([[0], [1]]),
            ("section", "is", "component"): np.array([[0, 1], [-1, 0]])}


def tiny_obs(seed=0):
    rng = np.random.default_rng(seed)
    f = lambda *s: rng.random(s).astype(np.float32)  # noqa: E731
    obs = {"bus": f(N_BUS, len(FEATURES["bus"])), "component": f(N_COMP, len(FEATURES["component"])),
           "road": f(N_ROAD, 3), "road_edge": f(SEGMENTS.shape[1], len(FEATURES["road_edge"])),
           "switch": f(N_SW, len(FEATURES["switch"])), "fuse": f(N_FUSE, len(FEATURES["fuse"])),
           "section": f(N_SEC, len(FEATURES["section"])),
           "crew": f(K, len(FEATURES["crew"])), "crew_node": np.array([0, 3], np.float32),
           "global": f(len(FEATURES["global"]))}
    mask = np.array([1, 0, 1, 0, 1, 1, 1, 0, 1, 0, 0, 1, 0, 0, 1, 0], np.int8)
    return {"observation": obs, "action_mask": mask}


def real(feeder, k, seed=1):
    e = env(feeder, k)
    e.reset(seed=seed)
    a = e.agent_selection
    u = e.unwrapped
    return e, GraphBuilder(u.graph_edges(), k), e.observe(a), u.agent_index[a]


@pytest.fixture(scope="module")
def feeders():
    return {"ieee13": real("ieee13", 3), "ieee123": real("ieee123", 6)}


@pytest.fixture(scope="module")
def net():
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=32, layers=2, conv="sage").eval()


# ---------------------------------------------------------------- tests
def test_build_tiny_graph_validates_with_shapes():
    d = GraphBuilder(tiny_edges(), K).build(tiny_obs(), 1)
    assert d.validate()
    assert d["bus"].x.shape == (N_BUS, NODE_DIMS["bus"])
    assert d["component"].x.shape == (N_COMP, NODE_DIMS["component"])
    assert d["road"].x.shape == (N_ROAD, 3) and d["crew"].x.shape == (K, NODE_DIMS["crew"])
    assert d["crew"].self_index.tolist() == [1]
    assert d.global_x.shape == (1, len(FEATURES["global"])) and d.action_mask.shape == (N_ACT,)
    # switch and fuse features appended on their components only, each with its flag
    o = tiny_obs()["observation"]
    n = len(FEATURES["component"])
    n_sw, n_fu = len(FEATURES["switch"]), len(FEATURES["fuse"])
    x = d["component"].x
    assert torch.equal(x[2, n:n + n_sw], torch.from_numpy(o["switch"][0]))
    assert x[:, n + n_sw].tolist() == [0, 0, 1, 0, 0] and not x[[0, 1, 3, 4], n:n + n_sw].any()
    f0 = n + n_sw + 1
    assert torch.equal(x[1, f0:f0 + n_fu], torch.from_numpy(o["fuse"][0]))
    assert x[:, -1].tolist() == [0, 1, 0, 0, 0] and x.shape[1] == f0 + n_fu + 1
    # targets: their block and a has-a-component flag; section 0 has none
    assert torch.equal(d["section"].x[:, :-1], torch.from_numpy(o["section"])) and d["section"].x[:, -1].tolist() == [0, 1]
    assert d["section", "is", "component"].edge_index.tolist() == [[0, 1], [0, 0]]
    assert d["fuse"].x[:, -1].tolist() == [1] and d["switch"].x[:, -1].tolist() == [1]
    assert d["segment", "to", "road"].edge_index[1].tolist() == SEGMENTS[1].tolist()
    # reverse edges and dynamic crew edges
    assert torch.equal(d["bus", "rev_on", "component"].edge_index, d["component", "on", "bus"].edge_index.flip(0))
    assert d["crew", "at", "road"].edge_index.tolist() == [[0, 1], [0, 3]]
    assert torch.equal(d["road", "rev_at", "crew"].edge_index, d["crew", "at", "road"].edge_index.flip(0))
    ea = d["road", "segment", "road"].edge_attr
    assert ea.shape == (10, len(FEATURES["road_edge"])) and torch.equal(ea[:5], ea[5:])


@pytest.mark.parametrize("conv", ["sage", "gatv2"])
def test_forward_shapes_tiny(conv):
    torch.manual_seed(0)
    m = RestorationPolicyNet(hidden=16, layers=2, conv=conv, gru_hidden=24)
    d = GraphBuilder(tiny_edges(), K).build(tiny_obs(), 0)
    h0 = m.initial_state(K)
    assert h0.shape == (K, 24) and not h0.any()
    out = m(d, h0[:1])
    assert out.logits.shape == (1, N_ACT) and out.mask.shape == (1, N_ACT)
    assert out.mask[0].tolist() == tiny_obs()["action_mask"].astype(bool).tolist()
    assert out.lengths.tolist() == [N_ACT] and out.value.shape == (1,) and out.h.shape == (1, 24)
    assert torch.isfinite(out.logits).all()
    # the GRU steps on [embedding of the acting crew, global features] from the given state
    with torch.no_grad():
        emb = m.embed(d)
        x = torch.cat([emb["crew"][d["crew"].self_index], d.global_x], -1)
        torch.testing.assert_close(out.h, m.memory(x, h0[:1]))
    assert not torch.equal(out.h, h0[:1])
    # gradients reach every parameter
    (out.logits.sum() + out.value.sum() + out.h.sum()).backward()
    assert all(p.grad is not None for p in m.parameters())
    emb = m.embed(d)
    assert {t: tuple(v.shape) for t, v in emb.items()} == {"bus": (N_BUS, 16), "component": (N_COMP, 16),
                                                           "road": (N_ROAD, 16), "crew": (K, 16)}


def test_masked_actions_have_zero_probability():
    torch.manual_seed(0)
    logits = torch.randn(4, 8) * 5
    mask = torch.rand(4, 8) > 0.5
    mask[:, 6] = True
    for temp in (0.1, 1.0, 3.0):
        p = masked_distribution(logits, mask, temp).probs
        assert (p[~mask] == 0).all() and torch.allclose(p.sum(-1), torch.ones(4))
    g = torch.Generator().manual_seed(0)
    for _ in range(50):
        a, logp = select_actions(logits, mask, generator=g)
        assert mask[torch.arange(4), a].all() and torch.isfinite(logp).all()
    a, _ = select_actions(logits, mask, greedy=True)
    assert torch.equal(a, logits.masked_fill(~mask, -1e9).argmax(-1))
    d = masked_distribution(logits, mask)
    assert torch.isfinite(d.entropy()).all()


def test_net_never_picks_masked_action(net):
    d = GraphBuilder(tiny_edges(), K).build(tiny_obs(), 0)
    out = net(d, net.initial_state(1))
    p = masked_distribution(out.logits, out.mask).probs[0]
    assert (p[~out.mask[0]] == 0).all()


def test_crew_permutation_equivariance(net):
    obs = tiny_obs(3)
    o = obs["observation"]
    b = GraphBuilder(tiny_edges(), K)
    h = torch.randn(1, net.gru_hidden)
    d = b.build(obs, 0)
    perm = np.array([1, 0])  # new crew j is old crew perm[j]
    o2 = dict(o, crew=o["crew"][perm], crew_node=o["crew_node"][perm])
    d2 = b.build({"observation": o2, "action_mask": obs["action_mask"]}, int(np.flatnonzero(perm == 0)[0]))
    with torch.no_grad():
        out, out2 = net(d, h), net(d2, h)
        e, e2 = net.embed(d), net.embed(d2)
    torch.testing.assert_close(out2.logits, out.logits)
    torch.testing.assert_close(out2.value, out.value)
    torch.testing.assert_close(out2.h, out.h)
    torch.testing.assert_close(e2["crew"], e["crew"][torch.from_numpy(perm)])
    for t in ("bus", "component", "road"):
        torch.testing.assert_close(e2[t], e[t])


def test_crew_permutation_equivariance_real_feeder(net, feeders):
    _, b, obs, k = feeders["ieee123"]
    o = obs["observation"]
    perm = np.random.default_rng(1).permutation(o["crew"].shape[0])
    o2 = dict(o, crew=o["crew"][perm], crew_node=o["crew_node"][perm])
    h = torch.randn(1, net.gru_hidden)
    with torch.no_grad():
        out = net(b.build(obs, k), h)
        d2 = b.build({"observation": o2, "action_mask": obs["action_mask"]}, int(np.flatnonzero(perm == k)[0]))
        out2 = net(d2, h)
    torch.testing.assert_close(out2.logits, out.logits, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out2.value, out.value, rtol=1e-4, atol=1e-5)


def test_same_weights_run_on_ieee13_and_ieee123(net, feeders):
    for name, (e, b, obs, k) in feeders.items():
        d = b.build(obs, k)
        assert d.validate()
        u = e.unwrapped
        with torch.no_grad():
            out = net(d, net.initial_state(1))
        assert out.logits.shape == (1, u.layout.n_actions)
        assert out.mask[0].numpy().tolist() == obs["action_mask"].astype(bool).tolist()
        a, _, v, h = net.act(d, net.initial_state(1), greedy=True)
        assert obs["action_mask"][int(a)] == 1 and v.shape == (1,) and h.shape == (1, net.gru_hidden)


def test_batch_of_three_feeders_matches_single(net, feeders):
    graphs = [feeders["ieee13"][1].build(feeders["ieee13"][2], feeders["ieee13"][3]),
              feeders["ieee123"][1].build(feeders["ieee123"][2], feeders["ieee123"][3]),
              GraphBuilder(tiny_edges(), K).build(tiny_obs(), 1)]
    batch = collate(graphs)
    assert batch.validate()
    h = torch.randn(3, net.gru_hidden)
    with torch.no_grad():
        out = net(batch, h)
        singles = [net(g, h[i:i + 1]) for i, g in enumerate(graphs)]
    n = [g.action_mask.shape[0] for g in graphs]
    assert out.lengths.tolist() == n and out.logits.shape == (3, max(n)) and out.value.shape == (3,)
    for i, s in enumerate(singles):
        torch.testing.assert_close(out.logits[i, :n[i]], s.logits[0], rtol=1e-4, atol=1e-5)
        assert torch.equal(out.mask[i, :n[i]], s.mask[0]) and not out.mask[i, n[i]:].any()
        torch.testing.assert_close(out.value[i], s.value[0], rtol=1e-4, atol=1e-5)
        torch.testing.assert_close(out.h[i], s.h[0], rtol=1e-4, atol=1e-5)
    a, logp, v, h2 = net.act(batch, h)
    assert out.mask[torch.arange(3), a].all()
    lp, ent, v2, _ = net.evaluate(batch, h, a)
    torch.testing.assert_close(lp, logp, rtol=1e-4, atol=1e-5)
    assert torch.isfinite(ent).all()


def test_config_roundtrip(net):
    m = RestorationPolicyNet.from_config(net.config())
    m.load_state_dict(net.state_dict())
    d = GraphBuilder(tiny_edges(), K).build(tiny_obs(), 0)
    h = net.initial_state(1)
    with torch.no_grad():
        torch.testing.assert_close(m(d, h).logits, net(d, h).logits)
    assert "conv='sage'" in repr(net)


def test_graph_policy_plays_an_episode_prefix(net):
    e = env("ieee13", 3)
    e.reset(seed=1)  # a scenario with damage (some seeds terminate at once)
    pol = LearnedPolicy(net=net, greedy=False, seed=0)
    pol.reset(env_info(e))
    acted = set()
    for _ in range(15):
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            break
        obs = e.observe(a)
        k = pol.index[a]
        before = pol.h.clone()
        with torch.no_grad():
            expected = net(pol.builder.build(obs, k), before[k:k + 1]).h[0]
        act = pol.act(obs, a)
        assert obs["action_mask"][act] == 1
        # only the acting crew's memory moves, by one GRU step from its own previous state
        torch.testing.assert_close(pol.h[k], expected)
        others = [j for j in range(len(pol.index)) if j != k]
        assert torch.equal(pol.h[others], before[others])
        acted.add(k)
        e.step(act)
    assert acted and all((torch.count_nonzero(pol.h[j]) > 0) == (j in acted) for j in range(len(pol.index)))
