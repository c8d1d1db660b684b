"""Trained policies as experts (policy distillation): ``--expert`` takes a checkpoint, or one expert
per training feeder, and a malformed spec fails with one line naming the entry."""

import pytest
import torch

from marl_restore.envs.restore_env import env as make_env
from marl_restore.models import RestorationPolicyNet
from marl_restore.models.checkpoint import save_checkpoint
from marl_restore.policies import make_policy, run_episode
from marl_restore.policies.heuristics import GreedyValuePolicy
from marl_restore.policies.learned import LearnedPolicy
from marl_restore.train.config import TrainConfig, parse_expert
from marl_restore.train.rollout import EpisodeTask, RolloutPool, _slot

from .toyfeeder import write_toy_feeder


@pytest.fixture(scope="module")
def teacher(tmp_path_factory):
    torch.manual_seed(3)
    net = RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)
    return str(save_checkpoint(tmp_path_factory.mktemp("teacher") / "teacher.pt", net, None, {}, 0, None))


def test_the_expert_spec_parses():
    assert parse_expert("milp") == {None: "milp"}
    assert parse_expert(" ieee13 = a/b.pt , greedy-value") == {"ieee13": "a/b.pt", None: "greedy-value"}
    assert parse_expert("x=mappo,y=imitation") == {"x": "mappo", "y": "imitation"}
    assert parse_expert("ieee13=runs/lr=3e-4/last.pt,milp") == {"ieee13": "runs/lr=3e-4/last.pt", None: "milp"}
    cfg = TrainConfig(feeders=("ieee13", "ieee123"), expert="ieee13=travel-aware,milp").validate()
    assert cfg.expert_for("ieee13") == "travel-aware" and cfg.expert_for("ieee123") == "milp"


@pytest.mark.parametrize("spec, why", [
    ("oracle", "'oracle' is not an expert"),
    ("ieee13=,milp", "entry 'ieee13=' is empty"),
    ("=milp", "entry '=milp' is empty"),
    ("milp,greedy-value", "the default expert is given twice"),
    ("ieee13=milp,ieee13=hindsight", "'ieee13' is given twice"),
    ("ieee8500=milp,milp", "'ieee8500' is not a training feeder"),
    ("ieee13=milp", r"no expert for feeder\(s\) ieee123"),
    ("nowhere/teacher.pt", "checkpoint nowhere/teacher.pt does not exist"),
    ("", "must be an expert name"),
])
def test_a_bad_expert_spec_fails_with_one_line(spec, why):
    with pytest.raises(ValueError, match=f"TrainConfig.expert = {spec!r}: .*{why}") as ei:
        TrainConfig(feeders=("ieee13", "ieee123"), expert=spec).validate()
    assert "\n" not in str(ei.value)


def test_a_checkpoint_expert_plays_as_its_policy_does(toy_feeder, teacher):
    """The teacher acting in the rollouts gets the ENS that its checkpoint gets as ``mappo``, and the
    recorded labels are its actions; where the learner acts it labels every decision."""
    cfg = TrainConfig(feeders=(toy_feeder,), crews=(2,), horizon_h=24.0, expert=teacher).validate()
    torch.manual_seed(0)
    learner = RestorationPolicyNet(hidden=16, layers=1, gru_hidden=16)
    played, dagger = RolloutPool(0).run(learner, [EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5, mode="expert"),
                                                  EpisodeTask(toy_feeder, 2, "hurricane", 1_000_003, 5, mode="sample")],
                                        cfg)
    alone = run_episode(make_env(config=cfg.env_config(toy_feeder, 2)), make_policy("mappo", checkpoint=teacher),
                        options={"scenario_seed": 1_000_003, "family": "hurricane"}, seed=1_000_003)
    assert played["metrics"]["ens_mwh"] == pytest.approx(alone["ens_mwh"], rel=1e-12)
    assert played["metrics"]["decisions"] == alone["decisions"]
    for tr in played["trajectories"]:
        assert (tr["expert"] == tr["action"]).all()
    labels = [tr["expert"] for tr in dagger["trajectories"]]
    assert sum(len(x) for x in labels) > 0 and all((x >= 0).all() for x in labels)
    # a learner that is not the teacher disagrees with it somewhere
    assert any((tr["expert"] != tr["action"]).any() for tr in dagger["trajectories"])


def test_a_checkpoint_path_with_an_equals_sign_is_one_expert(tmp_path, teacher):
    """A checkpoint whose path holds ``=`` (a sweep folder) is a default expert, not FEEDER=EXPERT."""
    odd = tmp_path / "lr=3e-4" / "last.pt"
    odd.parent.mkdir()
    odd.write_bytes(open(teacher, "rb").read())
    assert parse_expert(str(odd)) == {None: str(odd)}
    assert parse_expert(f"ieee13={odd},milp") == {"ieee13": str(odd), None: "milp"}
    cfg = TrainConfig(feeders=("ieee13", "ieee123"), expert=str(odd)).validate()
    assert cfg.expert_for("ieee123") == str(odd)


def test_one_expert_per_training_feeder(toy_feeder, teacher, tmp_path):
    other = str(write_toy_feeder(tmp_path / "toy6b"))
    cfg = TrainConfig(feeders=(toy_feeder, other), crews=(2,), horizon_h=24.0,
                      expert=f"{toy_feeder}={teacher},greedy-value").validate()
    mine, theirs = _slot(cfg, toy_feeder, 2)[2], _slot(cfg, other, 2)[2]
    assert isinstance(mine, LearnedPolicy) and str(mine.loaded_from) == teacher
    assert isinstance(theirs, GreedyValuePolicy)
