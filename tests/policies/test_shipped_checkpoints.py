"""The shipped checkpoints predate the operations-v2 observation and action layout: they are refused, clearly.

(The learning issue retrains them; until then ``mappo`` needs a checkpoint trained with this version.)
"""

import pytest

from marl_restore.envs import env as make_env
from marl_restore.models.checkpoint import CheckpointError, load_checkpoint
from marl_restore.policies import env_info, make_policy, pretrained_path


@pytest.mark.parametrize("feeder", ["ieee13", "ieee123"])
def test_shipped_checkpoints_are_refused_until_retrained(feeder):
    path = pretrained_path(feeder)
    assert path is not None and path.is_file()
    with pytest.raises(CheckpointError, match="retrain the policy") as exc:
        load_checkpoint(path)
    assert "observation block" in str(exc.value) and str(path) in str(exc.value)
    pol = make_policy("mappo")
    with pytest.raises(CheckpointError, match="retrain"):
        pol.reset(env_info(make_env(feeder, 3)))
