"""Short seeded episodes recorded once per test session, for the viewer tests."""

import numpy as np
import pytest

from marl_restore.envs import env as make_env
from marl_restore.policies import make_policy
from marl_restore.replay import record_episode

#: ieee123 with 4 crews, a combined storm: switching, closed roads and tickets in about 170 decisions
SCENARIO = {"feeder": "ieee123", "n_crews": 4, "family": "combined", "seed": 2}


class ExplainedGreedy:
    """greedy-value's actions with deterministic, uneven action probabilities and a value (like a learned policy)."""

    name = "explained-greedy"

    def __init__(self):
        self.greedy = make_policy("greedy-value")

    def reset(self, info, seed=None):
        self.greedy.reset(info, seed=seed)

    def act(self, obs, agent):
        return self.greedy.act(obs, agent)

    def explain(self, obs, agent):
        m = obs["action_mask"].astype(float)
        w = m * (1.0 + np.arange(len(m)) % 7)
        return {"probs": w / w.sum(), "value": -float(m.sum()) / 3.0}


@pytest.fixture(scope="session")
def viewer_scenario() -> dict:
    return dict(SCENARIO)


def _record(tmp_path_factory, policy, label):
    e = make_env(SCENARIO["feeder"], SCENARIO["n_crews"], SCENARIO["family"])
    out = tmp_path_factory.mktemp("viewer") / f"{label}.jsonl"
    _, path = record_episode(e, policy, out, label,
                             options={"scenario_seed": SCENARIO["seed"], "family": SCENARIO["family"]})
    return path


@pytest.fixture(scope="session")
def explained_replay(tmp_path_factory):
    """A recorded episode with top-k probabilities and values."""
    return _record(tmp_path_factory, ExplainedGreedy(), "explained")


@pytest.fixture(scope="session")
def other_replay(tmp_path_factory):
    """The same scenario under switch-greedy (other decisions, no probabilities)."""
    return _record(tmp_path_factory, make_policy("switch-greedy"), "switch-greedy")
