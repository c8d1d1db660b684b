"""The learned policy on the fixed-topology path: batched = alone, and the same greedy actions as the
HeteroData path with the shipped checkpoints."""

import numpy as np
import pytest
import torch

from marl_restore.envs import EnvConfig, env
from marl_restore.models import collate
from marl_restore.models.actor import masked_distribution
from marl_restore.policies import EpisodeJob, LearnedPolicy, make_policy, run_episode, run_episodes
from marl_restore.policies.learned import _Forward
from marl_restore.sim import SimConfig

torch.set_num_threads(1)


class HeteroDataPolicy(LearnedPolicy):
    """The reference: every decision through GraphBuilder.build and the PyG HeteroData forward."""

    def _forward(self, observation, agent):
        k = self.index[agent]
        with torch.no_grad():
            out = self.net(collate([self.builder.build(observation, k)]), self.h[k:k + 1])
            probs = masked_distribution(out.logits, out.mask, self.temperature).probs[0, :int(out.lengths[0])]
        self._last = _Forward(agent, observation, probs, out.value, 0, out.h[0])
        return self._last


class Logged:
    """Wraps a policy and logs its actions."""

    def __init__(self, policy):
        self.policy, self.actions, self.name = policy, [], "logged"

    def reset(self, env_info, seed=None):
        self.policy.reset(env_info, seed)

    def act(self, obs, agent):
        a = self.policy.act(obs, agent)
        self.actions.append((agent, a))
        return a


def _env(feeder, k, horizon_h):
    return env(config=EnvConfig(feeder=feeder, family="mixed", sim=SimConfig(n_crews=k, horizon_h=horizon_h)))


@pytest.mark.parametrize("feeder,k,horizon_h,seeds", [("ieee13", 4, 72.0, (2_000_000, 2_000_001, 2_000_002)),
                                                      ("ieee123", 8, 24.0, (2_000_003,))])
def test_shipped_checkpoints_give_the_heterodata_paths_greedy_actions(feeder, k, horizon_h, seeds):
    e = _env(feeder, k, horizon_h)
    n = 0
    for s in seeds:
        opts = {"scenario_seed": s, "family": "combined"}
        ref, new = Logged(HeteroDataPolicy()), Logged(make_policy("mappo"))
        m_ref = run_episode(e, ref, options=opts, seed=s)
        m_new = run_episode(e, new, options=opts, seed=s)
        assert new.actions == ref.actions and m_new["ens_mwh"] == m_ref["ens_mwh"]
        n += len(new.actions)
    assert n > 40


def test_act_batch_equals_acting_alone():
    """Three episodes in lockstep (one forward per step) give the same bits as each alone."""
    seeds = (2_000_004, 2_000_005, 2_000_006)
    envs = [_env("ieee13", 3, 48.0) for _ in seeds]
    alone = []
    for e, s in zip(envs, seeds):
        p = make_policy("mappo", greedy=False, seed=1)
        alone.append((run_episode(e, p, options={"scenario_seed": s, "family": "hurricane"}, seed=s), p.h.clone()))
    pols = [make_policy("mappo", greedy=False, seed=1) for _ in seeds]
    assert len({p.batch_key() for p in pols}) == 1 or pols[0].net is None  # one net per checkpoint (shared)
    jobs = [EpisodeJob(e, p, options={"scenario_seed": s, "family": "hurricane"}, seed=s)
            for e, p, s in zip(envs, pols, seeds)]
    got = dict(run_episodes(jobs, n_envs=3))
    for i, (m, h) in enumerate(alone):
        assert {k: v for k, v in got[i].items() if "runtime" not in k} == {k: v for k, v in m.items() if "runtime" not in k}
        assert torch.equal(pols[i].h, h)
    assert pols[0].net is pols[1].net  # the policies of one checkpoint share its network


def test_explain_reuses_the_batched_forward(monkeypatch):
    envs = [_env("ieee13", 3, 24.0) for _ in range(2)]
    pols = [make_policy("mappo") for _ in envs]
    obs, agents = [], []
    for e, p, s in zip(envs, pols, (2_000_000, 2_000_002)):
        e.reset(seed=s, options={"scenario_seed": s, "family": "hurricane"})
        p.reset({"agents": tuple(e.unwrapped.possible_agents), "graph_edges": e.unwrapped.graph_edges(),
                 "feeder": "ieee13"})
        obs.append(e.observe(e.agent_selection)), agents.append(e.agent_selection)
    acts = LearnedPolicy.act_batch(pols, obs, agents)
    calls = []
    net = pols[0].net
    orig = net.encode
    monkeypatch.setattr(net, "encode", lambda *a, **k: calls.append(1) or orig(*a, **k))
    for p, o, a, act in zip(pols, obs, agents, acts):
        ex = p.explain(o, a)
        assert int(np.argmax(ex["probs"])) == act and np.isfinite(ex["value"])
    assert calls == []
