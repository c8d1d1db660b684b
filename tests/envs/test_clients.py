"""Third-party PettingZoo clients run the environment unchanged: TorchRL, Tianshou and SuperSuit."""

import numpy as np
import pytest
import torch

from marl_restore.envs import env, parallel_env

pytestmark = pytest.mark.filterwarnings("ignore")


@pytest.fixture(autouse=True)
def _one_thread():
    torch.set_num_threads(1)


@pytest.mark.parametrize("maker", [env, parallel_env], ids=["aec", "parallel"])
def test_torchrl_pettingzoo_wrapper_rollout(maker):
    pettingzoo = pytest.importorskip("torchrl.envs.libs.pettingzoo")
    e = pettingzoo.PettingZooWrapper(maker("ieee13", 3, "hurricane"), use_mask=True, seed=0)
    td = e.rollout(100)
    assert td.batch_size == torch.Size([100])
    # AEC: one group per agent ("crew_0", ...); parallel: agents grouped by name prefix ("crew")
    group = "crew_0" if "crew_0" in td.keys() else "crew"
    assert set(td[group]["info"].keys()) == {"t_h", "dt_h", "scenario_seed"}
    # TorchRL sampled under the env's masks: every action was legal (the env raises otherwise)
    assert torch.isfinite(td["next", group, "reward"]).all()


def test_tianshou_collector_follows_the_mask():
    ts_env = pytest.importorskip("tianshou.env")
    from tianshou.data import Collector
    from tianshou.policy import MultiAgentPolicyManager, RandomPolicy

    def make():
        return ts_env.PettingZooEnv(env("ieee13", 3, "hurricane"))

    policy = MultiAgentPolicyManager([RandomPolicy() for _ in range(3)], make())
    res = Collector(policy, ts_env.DummyVectorEnv([make])).collect(n_episode=2)
    assert res["n/ep"] == 2 and res["n/st"] > 0


def test_tianshou_on_an_episode_over_at_reset():
    """The mask-following loop that crashed on the first empty scenario (issue: no damage at reset)."""
    ts_env = pytest.importorskip("tianshou.env")
    e = ts_env.PettingZooEnv(env("ieee13", 3))
    obs, _ = e.reset(seed=2)
    hold = e.env.unwrapped.layout.hold
    assert list(obs["mask"]) == [i == hold for i in range(len(obs["mask"]))]  # HOLD only
    _, _, term, trunc, _ = e.step(int(np.flatnonzero(obs["mask"])[0]))
    assert term and not trunc


def test_supersuit_vector_env_with_illegal_actions_as_hold():
    ss = pytest.importorskip("supersuit")
    p = parallel_env("ieee13", 3, "hurricane", illegal_action="hold")
    v = ss.concat_vec_envs_v1(ss.pettingzoo_env_to_vec_env_v1(p), 2, num_cpus=0, base_class="gymnasium")
    obs, _ = v.reset(seed=0)
    assert obs["action_mask"].shape[0] == 6  # 2 envs x 3 crews
    rng = np.random.default_rng(0)
    total = 0.0
    for _ in range(40):
        acts = rng.integers(0, v.action_space.n, size=v.num_envs)  # no mask: illegal ones are HOLD + violation
        obs, rew, term, trunc, _ = v.step(acts)
        assert np.isfinite(rew).all()
        total += rew.sum()
    assert total < 0
