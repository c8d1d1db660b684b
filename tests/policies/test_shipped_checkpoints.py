"""The shipped checkpoints load from the package (weights_only) and drive the mappo policy."""

import numpy as np
import pytest

from marl_restore.envs import env as make_env
from marl_restore.policies import make_policy, run_episode


@pytest.mark.parametrize("feeder,k", [("ieee13", 3), ("ieee123", 6)])
def test_shipped_checkpoint_plays_a_feasible_episode(feeder, k, monkeypatch):
    import torch

    torch.set_num_threads(1)
    monkeypatch.delenv("MARL_RESTORE_CHECKPOINT", raising=False)
    from marl_restore.policies import pretrained_path
    from marl_restore.models.checkpoint import load_checkpoint

    path = pretrained_path(feeder)
    assert path is not None and path.is_file()
    ck = load_checkpoint(path)
    assert ck["feeders"] == [feeder] and ck["schema_version"] >= 1
    e = make_env(feeder, k, "flood")
    m = run_episode(e, make_policy("mappo"), options={"scenario_seed": 2_000_001, "family": "flood"})
    assert m["violations"] == 0 and np.isfinite(m["ens_mwh"])

