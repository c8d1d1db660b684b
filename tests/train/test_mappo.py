import json

import numpy as np
import pytest
import torch
from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

from marl_restore.envs.config import EnvConfig
from marl_restore.envs.restore_env import env
from marl_restore.policies import make_policy, run_episode
from marl_restore.policies import env_info
from marl_restore.hazards.families import split_seeds
from marl_restore.sim.config import SimConfig
from marl_restore.models.checkpoint import load_checkpoint
from marl_restore.train.config import TrainConfig
from marl_restore.train.mappo import RunningMeanStd, _episode_means, train


def _tiny(toy_feeder, **kw):
    base = dict(feeders=(toy_feeder,), crews=(2,), family="hurricane", updates=1, episodes_per_update=2, workers=0,
                epochs=1, minibatch_size=32, hidden=16, layers=1, gru_hidden=16, eval_every=1, eval_scenarios=1,
                horizon_h=24.0)
    base.update(kw)
    return TrainConfig(**base)


def _scalars(run):
    out: dict = {}
    for f in sorted((run / "tb").glob("events.out.tfevents.*")):  # a resumed run adds an event file
        ea = EventAccumulator(str(f))
        ea.Reload()
        for t in ea.Tags()["scalars"]:
            out.setdefault(t, []).extend((e.step, e.value) for e in ea.Scalars(t))
    return out


def test_running_mean_std_matches_numpy():
    rms, x = RunningMeanStd(eps=0.0), np.random.default_rng(0).normal(3.0, 2.0, 1000)
    rms.update(x[:300]), rms.update(x[300:])
    assert rms.mean == pytest.approx(x.mean()) and rms.var == pytest.approx(x.var())


def test_episode_means_skip_non_finite_values():
    """The logged episode means: a storm with no critical load out (t95 NaN) drops out of that mean only."""
    rows = [dict(ens_mwh=1.0, crit_t95_min=30.0, crit_out_h=2.0, travel_km=4.0, reward=-1.0),
            dict(ens_mwh=3.0, crit_t95_min=float("nan"), crit_out_h=0.0, travel_km=6.0, reward=-3.0)]
    assert _episode_means([{"metrics": r} for r in rows]) == {"ens_mwh": 2.0, "crit_t95_min": 30.0, "crit_out_h": 1.0,
                                                              "travel_km": 5.0, "reward": -2.0}


def test_run_directory_and_resume(toy_feeder, tmp_path):
    run = tmp_path / "run"
    best = train(_tiny(toy_feeder), run, progress=False, command="marl-restore train --updates 1")
    assert best == run / "best.pt" and best.is_file() and (run / "last.pt").is_file()
    assert json.loads((run / "config.json").read_text())["train_config"]["crews"] == [2]
    assert (run / "command.txt").read_text() == "marl-restore train --updates 1\n"
    tags = _scalars(run)
    for t in ("losses/policy", "losses/value", "losses/entropy", "losses/approx_kl", "losses/clip_frac",
              "losses/explained_variance", "charts/episode_ens_mwh", "charts/crit_t95_min", "charts/crit_out_h", "charts/travel_km",
              "charts/decisions_per_s", "charts/rss_mb", "charts/peak_rss_mb", "eval/reward", "eval/ens_mwh",
              "eval/crit_t95_min", "eval/crit_out_h"):
        assert t in tags, t
    assert load_checkpoint(run / "last.pt")["update"] == 1
    # every validation's weights are kept as a candidate (no optimizer state), the best one among them
    cand = load_checkpoint(run / "candidates" / "update_0001.pt")
    assert cand["update"] == 1 and cand["optimizer"] is None
    assert cand["best_metric"] == load_checkpoint(best)["best_metric"] == pytest.approx(_scalars(run)["eval/reward"][0][1])
    assert all(torch.equal(cand["state_dict"][k], v) for k, v in load_checkpoint(best)["state_dict"].items())

    with pytest.raises(FileExistsError, match="resume"):
        train(_tiny(toy_feeder), run, progress=False)
    with pytest.raises(ValueError, match="hidden"):
        train(_tiny(toy_feeder, updates=2, hidden=32), run, resume=True, progress=False)

    train(_tiny(toy_feeder, updates=2), run, resume=True, progress=False, command="again")
    assert load_checkpoint(run / "last.pt")["update"] == 2
    assert (run / "command.txt").read_text().splitlines() == ["marl-restore train --updates 1", "again"]
    assert [s for s, _ in _scalars(run)["losses/policy"]] == [1, 2]
    assert sorted(p.name for p in (run / "candidates").iterdir()) == ["update_0001.pt", "update_0002.pt"]


def test_resumed_run_is_bit_identical_to_an_uninterrupted_one(toy_feeder, tmp_path):
    """3 updates straight vs 1 update, then --resume to 3: every tensor, the optimizer and the best metric equal."""
    kw = dict(updates=3, epochs=2, minibatch_size=8, eval_every=2)
    train(_tiny(toy_feeder, **kw), tmp_path / "straight", progress=False)
    train(_tiny(toy_feeder, **{**kw, "updates": 1}), tmp_path / "cut", progress=False)
    train(_tiny(toy_feeder, **kw), tmp_path / "cut", resume=True, progress=False)
    a, b = load_checkpoint(tmp_path / "straight" / "last.pt"), load_checkpoint(tmp_path / "cut" / "last.pt")
    assert a["update"] == b["update"] == 3
    for k in a["state_dict"]:
        assert torch.equal(a["state_dict"][k], b["state_dict"][k]), k
    assert a["best_metric"] == b["best_metric"]
    assert a["extra"]["value_norm"] == b["extra"]["value_norm"] and a["extra"]["rng"] == b["extra"]["rng"]
    sa, sb = a["optimizer"]["state"], b["optimizer"]["state"]
    assert all(torch.equal(sa[i]["exp_avg"], sb[i]["exp_avg"]) for i in sa)


def test_a_run_that_failed_before_its_first_checkpoint_can_be_rerun(toy_feeder, tmp_path):
    run = tmp_path / "r"
    run.mkdir()
    (run / "config.json").write_text("{}")
    (run / "command.txt").write_text("marl-restore train\n")
    (run / "tb").mkdir()
    (run / ".last.pt.abc123.tmp").write_bytes(b"half a checkpoint")  # a killed save
    train(_tiny(toy_feeder), run, progress=False)
    assert (run / "last.pt").is_file() and not list(run.glob(".*.tmp"))
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "notes.txt").write_text("mine")
    with pytest.raises(FileExistsError):
        train(_tiny(toy_feeder), tmp_path / "other", progress=False)


def test_resume_without_last_refused(toy_feeder, tmp_path):
    with pytest.raises(FileNotFoundError, match="nothing to resume"):
        train(_tiny(toy_feeder), tmp_path / "fresh", resume=True, progress=False)


def _mean_ens(toy_feeder, method, seeds, **kw):
    e = env(config=EnvConfig(feeder=toy_feeder, family="hurricane", sim=SimConfig(n_crews=2, horizon_h=96.0)))
    out = []
    for s in seeds:
        p = make_policy(method, **({"seed": int(s)} if method == "random" else {}), **kw)
        out.append(run_episode(e, p, options={"scenario_seed": int(s), "family": "hurricane"}, seed=int(s))["ens_mwh"])
    return float(np.mean(out))


def test_smoke_mappo_beats_random(toy_feeder, tmp_path):
    """BC warm start from switch-greedy + two PPO updates beat random on six validation scenarios."""
    # v2 rules: a blown fuse stays open until a crew re-fuses it, a rare label (about 1 in 30), so the
    # clone needs a few more passes than under the 0.2 rules (random: 90.1 MWh, the expert 72.0)
    cfg = TrainConfig(feeders=(toy_feeder,), crews=(2,), family="hurricane", updates=2, episodes_per_update=4,
                      workers=0, epochs=8, minibatch_size=64, hidden=32, layers=2, gru_hidden=32, lr=3e-3,
                      eval_every=2, eval_scenarios=6, horizon_h=96.0, bc_warmstart_updates=4, seed=0)
    best = train(cfg, tmp_path / "smoke", progress=False)
    seeds = split_seeds("validation", 6)
    mappo = _mean_ens(toy_feeder, "mappo", seeds, checkpoint=str(best))
    rand = _mean_ens(toy_feeder, "random", seeds)
    assert mappo < rand, (mappo, rand)


def test_mappo_policy_explain_and_act(toy_feeder, tmp_path, monkeypatch):
    best = train(_tiny(toy_feeder), tmp_path / "r", progress=False)
    pol = make_policy("mappo", checkpoint=str(best), seed=3)
    e = env(config=EnvConfig(feeder=toy_feeder, family="hurricane", sim=SimConfig(n_crews=2, horizon_h=24.0)))
    e.reset(options={"scenario_seed": 5, "family": "hurricane"})
    pol.reset(env_info(e))
    obs = e.observe(e.agent_selection)
    calls = []
    orig = pol.net.encode
    monkeypatch.setattr(pol.net, "encode", lambda *a, **k: calls.append(1) or orig(*a, **k))
    ex = pol.explain(obs, e.agent_selection)
    assert ex["probs"].shape == (len(obs["action_mask"]),) and ex["probs"].sum() == pytest.approx(1.0, abs=1e-5)
    assert (ex["probs"][obs["action_mask"] == 0] == 0).all() and np.isfinite(ex["value"])
    a = pol.act(obs, e.agent_selection)
    assert len(calls) == 1  # act reused the explained forward pass (one encoder pass in all)
    assert a == int(np.argmax(ex["probs"])) and obs["action_mask"][a]
    k = int(e.agent_selection.rsplit("_", 1)[1])
    # the acting crew's GRU state is the net's new state from zeros; the other crew's stays zero
    with torch.no_grad():
        h_new = pol.net(pol.builder.build(obs, k), pol.net.initial_state(1)).h[0]
    torch.testing.assert_close(pol.h[k], h_new)
    assert torch.count_nonzero(pol.h[k]) > 0 and torch.count_nonzero(pol.h[1 - k]) == 0
    pol.reset(env_info(e))
    assert torch.count_nonzero(pol.h) == 0


def test_mappo_without_checkpoint_is_clear(toy_feeder, monkeypatch):
    import marl_restore.policies.learned as learned
    from marl_restore.policies.pretrained import pretrained_path

    e = env(config=EnvConfig(feeder=toy_feeder, family="hurricane", sim=SimConfig(n_crews=2)))
    pol = make_policy("mappo")
    if pretrained_path("multi") is not None:  # a feeder without its own policy gets the many-feeder one
        pol.reset(env_info(e))
        assert pol.loaded_from == pretrained_path("multi")
    # and without that either, the error says what to do
    monkeypatch.setattr(learned, "shipped_policy", lambda feeder, kind="mappo": None)
    pol = make_policy("mappo")
    with pytest.raises(FileNotFoundError, match="no checkpoint for feeder 'toy6'"):
        pol.reset(env_info(e))


def test_init_from_starts_a_new_run_from_weights(toy_feeder, tmp_path):
    """Fine-tuning: a new run initialised from another checkpoint starts from its weights."""
    from marl_restore.models.checkpoint import load_model

    src_best = train(_tiny(toy_feeder, updates=1), tmp_path / "src", progress=False)
    src = tmp_path / "src" / "last.pt"
    # zero learning rate: the fine-tuned weights must equal the source weights exactly
    train(_tiny(toy_feeder, updates=1, lr=1e-12), tmp_path / "ft", progress=False, init_from=src)
    a, b = load_model(src).state_dict(), load_model(tmp_path / "ft" / "last.pt").state_dict()
    assert all(torch.allclose(a[k], b[k], atol=1e-6) for k in a)
    with pytest.raises(ValueError, match="model config"):
        train(_tiny(toy_feeder, updates=1, hidden=32), tmp_path / "bad", progress=False, init_from=src)
    assert src_best.is_file()


def test_dagger_warm_start_labels_learner_states_and_keeps_the_clone(toy_feeder, tmp_path, monkeypatch):
    """With dagger, BC iterations after the first collect episodes where the learner acts; the cloned
    policy is evaluated and saved as update 0 before PPO."""
    from marl_restore.train import mappo as mappo_mod

    modes = []
    orig = mappo_mod.sample_tasks
    monkeypatch.setattr(mappo_mod, "sample_tasks", lambda cfg, i, mode="sample", **kw: modes.append(mode) or orig(cfg, i, mode, **kw))
    best = train(_tiny(toy_feeder, bc_warmstart_updates=3, dagger=True, updates=1), tmp_path / "d", progress=False)
    assert modes == ["expert", "sample", "sample", "sample"]  # 3 BC iterations, then the PPO update
    assert "eval/ens_mwh" in _scalars(tmp_path / "d") and 0 in [s for s, _ in _scalars(tmp_path / "d")["eval/ens_mwh"]]
    assert best.is_file()
    with pytest.raises(ValueError, match="TrainConfig.dagger"):
        _tiny(toy_feeder, dagger="yes").validate()


def test_cuda_device_is_refused_without_a_gpu_and_trains_with_one(toy_feeder, tmp_path):
    if not torch.cuda.is_available():
        with pytest.raises(ValueError, match="no CUDA device"):
            train(_tiny(toy_feeder, device="cuda"), tmp_path / "gpu", progress=False)
        return
    best = train(_tiny(toy_feeder, device="cuda"), tmp_path / "gpu", progress=False)
    assert load_checkpoint(best)["state_dict"]["memory.cell.weight_ih"].device.type == "cpu"
