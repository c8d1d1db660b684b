"""PettingZoo conformance: the library's own test suite on both feeders and several crew counts."""

import functools

import numpy as np
import pytest
from pettingzoo.test import api_test, parallel_api_test, parallel_seed_test, render_test, seed_test

from marl_restore.envs import env, parallel_env

CASES = [("ieee13", 3), ("ieee13", 6), ("ieee13", 9), ("ieee123", 6), ("ieee123", 12), ("ieee123", 18)]
pytestmark = pytest.mark.filterwarnings("ignore:Observation")


@pytest.mark.parametrize("feeder,k", CASES)
def test_api(feeder, k):
    api_test(env(feeder, k, "combined"), num_cycles=60)


@pytest.mark.parametrize("feeder,k", CASES)
def test_seed(feeder, k):
    seed_test(functools.partial(env, feeder, k, "mixed"), num_cycles=40)


@pytest.mark.parametrize("feeder,k", CASES)
def test_parallel_api(feeder, k):
    parallel_api_test(parallel_env(feeder, k, "hurricane"), num_cycles=60)


@pytest.mark.parametrize("feeder,k", CASES)
def test_parallel_seed(feeder, k):
    # pettingzoo's parallel seed test samples actions without masks: masked actions become HOLD
    from marl_restore.envs import EnvConfig
    from marl_restore.sim import SimConfig

    cfg = EnvConfig(feeder=feeder, family="mixed", sim=SimConfig(n_crews=k, illegal_action="hold"))
    parallel_seed_test(functools.partial(parallel_env, config=cfg), num_cycles=40)


@pytest.mark.parametrize("feeder,k", [("ieee13", 3), ("ieee123", 6)])
def test_render(feeder, k):
    render_test(functools.partial(env, feeder, k, "hurricane"))


def test_render_outputs():
    e = env("ieee13", 3, "hurricane", render_mode="rgb_array")
    e.reset(seed=1)
    img = e.render()
    assert img.dtype == np.uint8 and img.ndim == 3 and img.shape[2] == 3 and img.std() > 0
    e2 = env("ieee13", 3, "hurricane", render_mode="ansi")
    e2.reset(seed=1)
    text = e2.render()
    assert "served" in text and "crew_0" in text
