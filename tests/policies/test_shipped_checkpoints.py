"""The shipped checkpoints are trained on this version's observation layout and play legal actions;
a checkpoint of an earlier layout (0.3, before the operations-v2 blocks) is refused, clearly."""

import numpy as np
import pytest
import torch

from marl_restore.envs import env as make_env
from marl_restore.models.checkpoint import CheckpointError, feature_layout, load_checkpoint
from marl_restore.policies import env_info, make_policy, pretrained_path, shipped_policy

#: the 0.3 component block (the operations-v2 features were added after it)
OLD_COMPONENT = ["known_damaged", "est_repair_12h", "travel_10h", "reachable", "value_mw", "critical", "claimed_other",
                 "claimed_self", "blocked_mw", "cls_pole", "cls_underground", "cls_transformer_pole",
                 "cls_transformer_pad", "cls_substation_transformer", "cls_regulator", "cls_switch"]


@pytest.mark.parametrize("feeder,k", [("ieee13", 6), ("ieee123", 12)])
def test_shipped_checkpoints_load_and_play_legal_actions(feeder, k):
    path = shipped_policy(feeder)  # each has a file of its own
    assert path == pretrained_path(feeder)
    ck = load_checkpoint(path)
    assert ck["features"] == feature_layout() and ck["optimizer"] is None
    e = make_env(feeder, k, "hurricane")
    e.reset(seed=3, options={"scenario_seed": 2000003, "family": "hurricane"})
    pol = make_policy("mappo")
    pol.reset(env_info(e), seed=3)
    kinds = set()
    for n, agent in enumerate(e.agent_iter()):
        obs, _, term, trunc, _ = e.last()
        if term or trunc:
            e.step(None)
            continue
        a = pol.act(obs, agent)
        assert obs["action_mask"][a] == 1
        kinds.add(e.unwrapped.sim.layout.decode(a)[0])
        e.step(a)
        if n > 150:
            break
    assert "repair" in kinds  # it works the damage, not only HOLD


def test_a_checkpoint_of_the_0_3_layout_is_refused(tmp_path):
    ck = torch.load(pretrained_path("ieee13"), weights_only=True)
    ck["features"] = dict(ck["features"], component=OLD_COMPONENT)
    old = tmp_path / "old.pt"
    torch.save(ck, old)
    with pytest.raises(CheckpointError, match="retrain the policy") as exc:
        load_checkpoint(old)
    assert "observation block 'component'" in str(exc.value) and str(old) in str(exc.value)
    with pytest.raises(CheckpointError, match="retrain"):  # at construction or at the first reset
        make_policy("mappo", checkpoint=str(old)).reset(env_info(make_env("ieee13", 3)))
