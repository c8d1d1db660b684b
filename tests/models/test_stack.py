"""Fixed-topology stacks: same inputs and outputs as the HeteroData path, row-stable batching, the sparse operators."""

import numpy as np
import pytest
import torch

from marl_restore.envs import env
from marl_restore.models import GraphBuilder, RestorationPolicyNet, collate
from marl_restore.models import rows
from marl_restore.models.graph import CREW_EDGES, GraphStack, builder_for, stack_observations

from .test_models import K, tiny_edges, tiny_obs

torch.set_num_threads(1)


def decisions(feeder, k, n, seed=3):
    """``n`` consecutive decisions of a random-policy episode: (builder, observations, acting crews)."""
    e = env(feeder, k, "hurricane")
    e.reset(seed=seed)
    u = e.unwrapped
    rng = np.random.default_rng(0)
    obs, ks = [], []
    while len(obs) < n:
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            e.reset(seed=seed + len(obs) + 1)
            continue
        o = e.observe(a)
        obs.append(o), ks.append(u.agent_index[a])
        e.step(int(rng.choice(np.flatnonzero(o["action_mask"]))))
    return GraphBuilder(u.graph_edges(), k), obs, ks


@pytest.fixture(scope="module")
def cases():
    tiny = GraphBuilder(tiny_edges(), K), [tiny_obs(s) for s in range(5)], [0, 1, 1, 0, 1]
    return {"tiny": tiny, "ieee13": decisions("ieee13", 3, 12), "ieee123": decisions("ieee123", 7, 12)}


def _net(conv, hidden=32):
    torch.manual_seed(0)
    return RestorationPolicyNet(hidden=hidden, layers=2, conv=conv, gru_hidden=24,
                                heads=2 if conv == "gatv2" else 1).eval()


def test_stack_holds_the_graphs_features(cases):
    b, obs, ks = cases["ieee123"]
    s = b.stack(obs, ks)
    assert isinstance(s, GraphStack) and s.num_graphs == len(obs) and s.n_crews == 7
    for i, (o, k) in enumerate(zip(obs, ks)):
        d = b.build(o, k)
        for t in ("bus", "component", "road", "crew"):
            assert torch.equal(s.x[t][:, i], d[t].x), t
        assert torch.equal(s.switch_x[:, i], d["switch"].x)
        n_seg = s.segment_attr.shape[0]
        assert torch.equal(s.segment_attr[:, i], d["road", "segment", "road"].edge_attr[:n_seg])
        assert torch.equal(torch.stack([torch.arange(7), s.crew_node[:, i]]), d["crew", "at", "road"].edge_index)
        assert int(s.self_index[i]) == k and torch.equal(s.global_x[i], d.global_x[0])
        assert torch.equal(s.action_mask[i], d.action_mask)
    with pytest.raises(ValueError, match="builder expects 6"):
        GraphBuilder(b.edges, 6).stack(obs[:1], ks[:1])


def test_topology_operators_by_hand():
    b = GraphBuilder(tiny_edges(), K)
    topo = b.stack([tiny_obs()], [0]).topology
    # bus -> bus (feeder): bus 1 has neighbours 0, 2, 3; bus 0 only 1
    mean = topo.mean_matrix(("bus", "feeder", "bus")).to_dense()
    assert mean[1].tolist() == pytest.approx([1 / 3, 0, 1 / 3, 1 / 3]) and mean[0].tolist() == [0, 1, 0, 0]
    # component -> bus: bus 3 gets c2 and c4 (the tiny graph's component-on-bus edges)
    assert topo.mean_matrix(("component", "on", "bus")).to_dense()[3].tolist() == [0, 0, 0.5, 0, 0.5]
    # road segments: sum of edge messages into each road node (10 directed edges)
    seg = topo.sum_matrix(("road", "segment", "road")).to_dense()
    assert seg.shape == (5, 10) and seg.sum().item() == 10 and seg[1].sum().item() == 3
    # a repeated edge counts twice in the mean, as in PyG's scatter mean
    from marl_restore.models.graph import Topology

    t = Topology({("a", "r", "b"): torch.tensor([[0, 0, 1], [0, 0, 0]]),
                  ("switch", "is", "component"): torch.zeros(2, 0, dtype=torch.long)}, {"a": 2, "b": 1})
    assert t.mean_matrix(("a", "r", "b")).to_dense().tolist() == [pytest.approx([2 / 3, 1 / 3])]


@pytest.mark.parametrize("conv", ["sage", "gatv2"])
@pytest.mark.parametrize("case", ["tiny", "ieee13", "ieee123"])
def test_stack_forward_and_gradients_match_heterodata(cases, case, conv):
    b, obs, ks = cases[case]
    net = _net(conv)
    h = torch.randn(len(obs), net.gru_hidden, generator=torch.Generator().manual_seed(1))
    with torch.no_grad():
        ref = net(collate([b.build(o, k) for o, k in zip(obs, ks)]), h)
        out = net(b.stack(obs, ks), h)
    torch.testing.assert_close(out.logits, ref.logits, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.value, ref.value, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(out.h, ref.h, rtol=1e-4, atol=1e-5)
    assert torch.equal(out.mask, ref.mask) and torch.equal(out.lengths, ref.lengths)
    net.train()
    grads = []
    for data in (collate([b.build(o, k) for o, k in zip(obs, ks)]), b.stack(obs, ks)):
        net.zero_grad()
        o = net(data, h)
        (o.logits.masked_fill(~o.mask, 0).square().mean() + o.value.square().mean() + o.h.sum()).backward()
        grads.append({n: p.grad.clone() for n, p in net.named_parameters()})
    for n in grads[0]:
        torch.testing.assert_close(grads[1][n], grads[0][n], rtol=1e-3, atol=1e-5, msg=n)


@pytest.mark.parametrize("conv,hidden,case", [("sage", 32, "ieee123"), ("gatv2", 32, "ieee123"), ("sage", 16, "tiny"),
                                             ("sage", 16, "ieee13"), ("sage", 8, "ieee13")])
def test_a_decision_gets_the_same_bits_alone_or_in_any_batch(cases, conv, hidden, case):
    """Row-stable: batching decisions (any subset, any order) changes no bit of any decision's output."""
    b, obs, ks = cases[case]
    net = _net(conv, hidden)
    h = torch.randn(len(obs), net.gru_hidden, generator=torch.Generator().manual_seed(2))
    with torch.no_grad():
        alone = [net(b.stack([o], [k]), h[i:i + 1]) for i, (o, k) in enumerate(zip(obs, ks))]
        for sel in ([0, 1], [4, 2, 3], list(range(len(obs)))[::-1]):
            out = net(b.stack([obs[i] for i in sel], [ks[i] for i in sel]), h[sel])
            for j, i in enumerate(sel):
                assert torch.equal(out.logits[j], alone[i].logits[0])
                assert torch.equal(out.value[j], alone[i].value[0]) and torch.equal(out.h[j], alone[i].h[0])


def test_row_stable_helpers():
    g = torch.Generator().manual_seed(0)
    for k, n in ((75, 384), (459, 128), (64, 1), (3, 1), (21, 64)):
        w, bias = torch.randn(n, k, generator=g), torch.randn(n, generator=g)
        x = torch.randn(40, k, generator=g)
        full = rows.linear(x, w, bias)
        torch.testing.assert_close(full, torch.nn.functional.linear(x, w, bias), rtol=1e-5, atol=1e-5)
        assert all(torch.equal(rows.linear(x[:m], w, bias), full[:m]) for m in range(1, 40))
        x3 = x.reshape(4, 10, k)
        assert torch.equal(rows.linear(x3, w, bias), full.reshape(4, 10, n))
    xs = [torch.randn(40, k, generator=g) for k in (64, 64, 21)]
    ws = [torch.randn(32, k, generator=g) for k in (64, 64, 21)]
    bias = torch.randn(32, generator=g)
    full = rows.linear_sum(xs, ws, bias)
    torch.testing.assert_close(full, sum(torch.nn.functional.linear(x, w) for x, w in zip(xs, ws)) + bias,
                               rtol=1e-5, atol=1e-4)
    assert all(torch.equal(rows.linear_sum([x[:m] for x in xs], ws, bias), full[:m]) for m in range(1, 40))
    cell = torch.nn.GRUCell(11, 24)
    x, h = torch.randn(30, 11, generator=g), torch.randn(30, 24, generator=g)
    full = rows.gru_cell(cell, x, h)
    assert all(torch.equal(rows.gru_cell(cell, x[:m], h[:m]), full[:m]) for m in range(1, 30))
    op = torch.sparse_coo_tensor(torch.tensor([[0, 1, 1, 2], [0, 0, 2, 1]]), torch.rand(4, generator=g),
                                 (3, 3)).to_sparse_csr()
    for h in (8, 16, 64):
        x = torch.randn(3, 20, h, generator=g)
        full = rows.spmm(op, x)
        torch.testing.assert_close(full, (op.to_dense() @ x.reshape(3, -1)).reshape(3, 20, h))
        assert all(torch.equal(rows.spmm(op, x[:, :m].contiguous()), full[:, :m]) for m in range(1, 20))
        mean = rows.mean0(x)
        torch.testing.assert_close(mean, x.mean(0))
        assert all(torch.equal(rows.mean0(x[:, :m].contiguous()), mean[:m]) for m in range(1, 20))
    with pytest.raises(TypeError, match="Linear or ReLU"):
        rows.mlp(torch.nn.Sequential(torch.nn.Tanh()), x)


def test_crew_edges_are_dynamic(cases):
    """Moving a crew to another road node changes its crew-at-road edges (only)."""
    b, obs, ks = cases["tiny"]
    o = obs[0]
    moved = {"observation": dict(o["observation"], crew_node=np.array([4, 3], np.float32)),
             "action_mask": o["action_mask"]}
    s = b.stack([o, moved], [0, 0])
    assert s.crew_node[:, 0].tolist() == [0, 3] and s.crew_node[:, 1].tolist() == [4, 3]
    assert s.crew_road_rows().tolist() == [0 * 2 + 0, 4 * 2 + 1, 3 * 2 + 0, 3 * 2 + 1]
    assert CREW_EDGES[0] not in s.topology.edges


def test_builders_are_shared_by_content():
    a = builder_for(tiny_edges(), K)
    assert builder_for({k: v.copy() for k, v in tiny_edges().items()}, K) is a
    assert builder_for(tiny_edges(), K + 1) is not a
    blocks = stack_observations([tiny_obs(0), tiny_obs(1)])
    assert blocks["component"].shape[0] == 2 and blocks["action_mask"].dtype == np.int8


def test_actor_only_forward_then_its_value(cases):
    """value=False skips the critic's part; value_of finishes it later to the same bits as a full forward."""
    b, obs, ks = cases["ieee123"]
    net = _net("sage")
    s = b.stack(obs, ks)
    h = torch.randn(len(obs), net.gru_hidden, generator=torch.Generator().manual_seed(4))
    with torch.no_grad():
        full = net(s, h)
        part = net(s, h, value=False)
        enc = net.encode(s, value=False)
        assert part.value is None and enc.pooled is None
        assert torch.equal(part.logits, full.logits) and torch.equal(part.h, full.h)
        assert torch.equal(net.value_of(enc, part.h), full.value)
        a, _, v, _ = net.act(s, h, greedy=True, value=False)
        assert v is None and torch.equal(a, net.act(s, h, greedy=True)[0])
