"""The actor-only path (decision latency on large feeders) gives exactly the full network's logits."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from marl_restore.envs import env
from marl_restore.models import GraphBuilder, RestorationPolicyNet


def _decisions(feeder, k, n, seed=0):
    e = env(feeder, k, "hurricane")
    u = e.unwrapped
    rng = np.random.default_rng(seed)
    out = []
    e.reset(seed=seed)
    while len(out) < n:
        a = e.agent_selection
        if e.terminations[a] or e.truncations[a]:
            seed += 1
            e.reset(seed=seed)
            continue
        obs = e.observe(a)
        out.append((obs, u.agent_index[a]))
        e.step(int(rng.choice(np.flatnonzero(obs["action_mask"]))))
    return u.graph_edges(), out


@pytest.mark.parametrize("conv", ["sage", "gatv2"])
def test_policy_equals_forward(conv):
    edges, decisions = _decisions("ieee123", 4, 12)
    b = GraphBuilder(edges, 4)
    torch.manual_seed(0)
    net = RestorationPolicyNet(hidden=32, conv=conv).eval()
    h = net.initial_state(4)
    with torch.no_grad():
        for obs, k in decisions:
            d = b.build(obs, k)
            full, pol = net(d, h[k:k + 1]), net.policy(d, h[k:k + 1])
            assert torch.equal(full.logits, pol.logits) and torch.equal(full.mask, pol.mask)
            assert torch.equal(full.h, pol.h) and pol.value is None
            a1 = net.act(d, h[k:k + 1], greedy=True)[0]
            a2 = net.act(d, h[k:k + 1], greedy=True, value=False)[0]
            assert int(a1) == int(a2)
