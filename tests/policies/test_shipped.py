"""The shipped policies: per feeder, and the many-feeder ``multi.pt`` that ``mappo`` falls back to."""

from marl_restore.envs import env
from marl_restore.grid.generate import generate_feeder
from marl_restore.models.checkpoint import load_checkpoint
from marl_restore.policies import env_info, make_policy, pretrained_path, run_episode, shipped_feeders, shipped_policy


def test_multi_is_shipped_and_is_not_a_feeder():
    multi = pretrained_path("multi")
    assert multi is not None and multi.is_file()
    assert "multi" not in shipped_feeders() and shipped_feeders() == ("ieee123", "ieee13")
    ck = load_checkpoint(multi)
    assert {"ieee13", "ieee123"} <= set(ck["feeders"]) and len(ck["feeders"]) > 2 and ck["optimizer"] is None
    # the 0.8 multi.pt was trained with the 0.7 lookahead features; the per-feeder files were migrated
    assert "migrated_features" not in ck["extra"]
    assert "migrated_features" in load_checkpoint(pretrained_path("ieee123"))["extra"]
    assert shipped_policy("ieee13") == pretrained_path("ieee13")  # a feeder's own policy comes first
    assert shipped_policy("ieee123") == pretrained_path("ieee123") != multi  # the 0.6 multi.pt (0.8)
    assert shipped_policy("my_feeder") == multi
    assert shipped_policy("my_feeder", "imitation") is None  # no many-feeder imitation ships


def test_mappo_runs_on_a_feeder_it_never_saw_with_multi(tmp_path):
    folder = generate_feeder(tmp_path / "g", 55, trunk_km=3.0, n_laterals=4)
    e = env(str(folder), 3, "hurricane")
    pol = make_policy("mappo")
    m = run_episode(e, pol, seed=4)
    assert pol.loaded_from == pretrained_path("multi")
    assert m["violations"] == 0 and m["ens_mwh"] >= 0
    assert env_info(e)["feeder"] == "gen55"  # the name in its settings, no shipped policy of its own
