import json

import pytest

from marl_restore.envs.config import RewardWeights
from marl_restore.train.cli import parse_crews, parse_feeders, parse_reward
from marl_restore.train.config import TrainConfig


def test_defaults_validate_and_round_trip():
    cfg = TrainConfig(feeders=("ieee13", "ieee123"), crews=(3, 4, 5), reward=RewardWeights(ens_per_mwh=2.0))
    assert cfg.validate() is cfg
    d = json.loads(json.dumps(cfg.to_dict()))  # plain builtins
    assert TrainConfig.from_dict(d) == cfg


@pytest.mark.parametrize("change, field", [
    (dict(feeders=()), "feeders"),
    (dict(feeders=["ieee13"]), "feeders"),
    (dict(crews=(0,)), "crews"),
    (dict(crews=(3, 2.5)), "crews"),
    (dict(family="tornado"), "family"),
    (dict(updates=0), "updates"),
    (dict(workers=-1), "workers"),
    (dict(lr=0.0), "lr"),
    (dict(gamma=1.5), "gamma"),
    (dict(gae_lambda=0.0), "gae_lambda"),
    (dict(clip=0.0), "clip"),
    (dict(value_clip=-0.1), "value_clip"),
    (dict(conv="gcn"), "conv"),
    (dict(chunk_len=8, minibatch_size=4), "minibatch_size"),
    (dict(reward={"ens_per_mwh": 1.0}), "reward"),
])
def test_invalid_fields_are_named(change, field):
    with pytest.raises(ValueError, match=rf"TrainConfig\.{field} ="):
        TrainConfig(**change).validate()


def test_unknown_field_in_dict_refused():
    with pytest.raises(ValueError, match="unknown field.*bogus"):
        TrainConfig.from_dict({"bogus": 1})


def test_entropy_schedule_is_linear():
    cfg = TrainConfig(updates=5, entropy_coef_start=0.1, entropy_coef_end=0.0)
    assert [round(cfg.entropy_coef(u), 6) for u in range(1, 6)] == [0.1, 0.075, 0.05, 0.025, 0.0]


def test_eval_crews_derived_from_range():
    assert TrainConfig(crews=tuple(range(3, 10))).resolved_eval_crews() == (3, 6, 9)
    assert TrainConfig(crews=(2,)).resolved_eval_crews() == (2,)


def test_cli_parsers():
    assert parse_crews("6") == (6,)
    assert parse_crews("3-9") == (3, 4, 5, 6, 7, 8, 9)
    assert parse_crews("3,5, 7") == (3, 5, 7)
    assert parse_feeders("ieee13,ieee123") == ("ieee13", "ieee123")
    for bad in ("", "9-3", "x", "0"):
        with pytest.raises(ValueError, match="--crews"):
            parse_crews(bad)
    with pytest.raises(ValueError, match="--feeder"):
        parse_feeders(" , ")


def test_reward_parser():
    assert parse_reward("") == RewardWeights()
    w = parse_reward("crit_out_per_h=0.5, travel_per_km=0.02")
    assert (w.crit_out_per_h, w.travel_per_km, w.ens_per_mwh) == (0.5, 0.02, 1.0)
    for bad, what in (("crit_out=1", "'crit_out=1' is not NAME=VALUE"), ("ens_per_mwh", "is not NAME=VALUE"),
                      ("ens_per_mwh=x", "ens_per_mwh='x' is not a number"),
                      ("crit_out_per_h=-1", "RewardWeights.crit_out_per_h")):
        with pytest.raises(ValueError, match="--reward") as exc:
            parse_reward(bad)
        assert what in str(exc.value) and "\n" not in str(exc.value)


def test_rollout_envs_and_device_are_checked():
    import pytest

    from marl_restore.train.config import TrainConfig

    with pytest.raises(ValueError, match="rollout_envs"):
        TrainConfig(rollout_envs=0).validate()
    for bad in ("gpu", "cuda:x", "", 3):
        with pytest.raises(ValueError, match="device"):
            TrainConfig(device=bad).validate()
    for ok in ("cpu", "cuda", "cuda:1"):
        assert TrainConfig(device=ok).validate().device == ok
