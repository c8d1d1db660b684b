"""The ``milp`` policy in the simulator: it never proposes a masked action, it records every solve
(and the recorder keeps the records), it reads only the observation and ``env_info``, the model it
builds matches the simulator's own reckoning, and bad options fail with one line."""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.envs import EnvConfig, env as make_env
from marl_restore.sim import SimConfig
from marl_restore.envs.observation import COLUMNS
from marl_restore.policies import env_info, make_policy, run_episode
from marl_restore.replay import record_episode
from marl_restore.replay.format import read_episode

_C = COLUMNS["component"]


class MaskChecked:
    """Wraps a policy and fails on the first action outside the mask."""

    name = "mask-checked"

    def __init__(self, inner):
        self.inner = inner
        self.n = 0

    def reset(self, info, seed=None):
        self.inner.reset(info, seed)

    def act(self, obs, agent):
        a = self.inner.act(obs, agent)
        assert obs["action_mask"][a] == 1, f"{agent} got masked action {a}"
        self.n += 1
        return a

    def episode_stats(self):
        return self.inner.episode_stats()


@pytest.fixture(scope="module")
def ieee123_episode():
    """One combined storm on ieee123 with 6 crews: switching, fuses, trees and joins all occur."""
    e = make_env("ieee123", 6, "combined")
    p = make_policy("milp")
    wrapped = MaskChecked(p)
    m = run_episode(e, wrapped, options={"scenario_seed": 2, "family": "combined"}, seed=2)
    return e, p, wrapped, m


def test_never_a_masked_action_and_every_solve_recorded(ieee123_episode):
    _, p, wrapped, m = ieee123_episode
    assert wrapped.n > 50
    assert m["milp_solves"] == len(p.solves) > 10
    for rec in p.solves:
        assert rec["status"] in ("Optimal", "Time limit reached", "Empty", "Infeasible")
        assert rec["seconds"] >= 0 and rec["n_binaries"] >= 0
        assert set(rec["actions"]) <= set(rec["crews"])
        if rec["status"] == "Optimal":
            assert 0 <= rec["gap"] <= 1e-2 + 1e-9 and rec["has_solution"]
            assert rec["bound"] <= rec["objective"] + 1e-6 * max(1.0, abs(rec["objective"]))
    # the 1 s cap: build and solve together stay within it plus 0.25 s
    assert max(r["seconds"] for r in p.solves) <= 1.0 + 0.25
    assert m["milp_solve_ms_mean"] > 0 and m["milp_no_solution"] == 0


def test_the_model_reads_the_simulators_reckoning():
    """At t=0 of a storm the epoch model's jobs are the known damage, its candidates are the acting
    crew's feasible repairs within the look-ahead, and a group's load is dark load."""
    e = make_env(config=EnvConfig(feeder="ieee123", split="test", sim=SimConfig(n_crews=12)))
    e.reset(seed=5, options={"scenario_seed": 5})
    p = make_policy("milp")
    p.reset(env_info(e), 5)
    obs, *_ = e.last()
    o = obs["observation"]
    me = int(np.argmax(o["crew"][:, COLUMNS["crew"].self]))
    prob = p.problem(obs, 0.0, me)
    known = np.flatnonzero(o["component"][:, _C.known_damaged] > 0)
    assert prob.n_jobs >= len(known) > 0
    rep = p.L.block("repair")
    own = prob.cand_crew == 0
    acts = prob.cand_action[own & (prob.cand_job >= 0) & (prob.cand_action < rep.stop)] - rep.start
    assert set(acts.tolist()) <= set(np.flatnonzero(obs["action_mask"][rep]).tolist())
    assert np.all(prob.cand_start_h[own] <= p.lookahead_h + 1e-9)
    sim = e.unwrapped.sim
    dark_mw = float(sim.feeder.topology.load_kw[~sim.net.state()[1]].sum()) / 1000.0
    # critical loads count 3x: the groups' weight lies between the dark MW and three times it
    assert 0 < prob.group_mw.sum() <= 3.0 * dark_mw + 1e-9


def test_the_recorder_keeps_the_solve_records(tmp_path):
    e = make_env("ieee13", 3, "hurricane")
    _, path = record_episode(e, make_policy("milp"), tmp_path / "milp.jsonl", "milp",
                             options={"scenario_seed": 4, "family": "hurricane"})
    _, decisions, _ = read_episode(path)
    solved = [d["solve"] for d in decisions if "solve" in d]
    assert solved and all({"status", "seconds", "gap", "objective", "bound", "crews"} <= set(s) for s in solved)


@pytest.fixture(scope="module")
def tiny_env(tmp_path_factory):
    from sim.tiny import write_tiny_feeder  # tests/ is on sys.path (pytest rootdir insertion)

    folder = write_tiny_feeder(tmp_path_factory.mktemp("tiny_milp"))
    cfg = EnvConfig(feeder=str(folder), sim=SimConfig(n_crews=1, fleet=(("line", 1),), shift_starts_h=(),
                                                       break_h=0.0, horizon_h=48.0))
    return make_env(config=cfg)


def test_an_empty_epoch_is_logged_and_the_crew_acts_on_the_fallback(tiny_env):
    """With a look-ahead shorter than any drive no task can start within it: the epoch model is
    empty; it is logged, and the crew acts as greedy-value would."""
    from sim.tiny import POLE_L3

    from marl_restore.hazards import handbuilt_scenario

    feeder = tiny_env.unwrapped.feeder
    sc = handbuilt_scenario(feeder, {POLE_L3: 3.0}, estimate_h=3.0, horizon_h=48.0)
    tiny_env.reset(seed=0, options={"scenario": sc})
    p = make_policy("milp", lookahead_h=1e-4)
    p.reset(env_info(tiny_env), 0)
    greedy = make_policy("greedy-value")
    greedy.reset(env_info(tiny_env), 0)
    obs, *_ = tiny_env.last()
    a = p.act(obs, tiny_env.agent_selection)
    assert p.solves and p.solves[-1]["status"] == "Empty" and p.solves[-1]["actions"] == {}
    assert p.solves[-1]["n_binaries"] == 0
    assert a == greedy.act(obs, tiny_env.agent_selection)
    m = run_episode(tiny_env, p, options={"scenario": sc}, seed=0)
    assert m["terminated"] and m["ens_mwh"] > 0


def test_an_epoch_without_a_solution_makes_the_crew_hold(tiny_env, monkeypatch):
    """HiGHS reports the epoch infeasible (or the cap passes before an incumbent): the crew holds."""
    import marl_restore.policies.milp as milp_mod
    from marl_restore.opt.rolling import EpochPlan

    from sim.tiny import POLE_L1

    from marl_restore.hazards import handbuilt_scenario

    feeder = tiny_env.unwrapped.feeder
    sc = handbuilt_scenario(feeder, {POLE_L1: 3.0}, estimate_h=3.0, horizon_h=48.0)
    tiny_env.reset(seed=0, options={"scenario": sc})
    p = make_policy("milp")
    p.reset(env_info(tiny_env), 0)
    obs, *_ = tiny_env.last()
    monkeypatch.setattr(milp_mod, "solve_epoch",
                        lambda prob, **kw: EpochPlan(status="Infeasible", n_binaries=prob.n_cand))
    assert p.act(obs, tiny_env.agent_selection) == p.L.hold
    assert p.solves[-1]["status"] == "Infeasible" and not p.solves[-1]["has_solution"]
    monkeypatch.undo()
    p2 = make_policy("milp")
    p2.reset(env_info(tiny_env), 0)
    assert p2.act(obs, tiny_env.agent_selection) == p.L.action("repair", POLE_L1)  # solved: the breaker zone


@pytest.mark.parametrize("kw, msg", [
    ({"time_limit_s": 0}, "milp time_limit_s = 0: must be > 0"),
    ({"lookahead_h": -1}, "milp lookahead_h = -1: must be > 0"),
    ({"mip_rel_gap": 1.5}, "milp mip_rel_gap = 1.5: must be in"),
    ({"fallback": "oracle"}, "milp fallback = 'oracle'"),
    ({"preset": "fast"}, "milp preset = 'fast': choose one of default, paper"),
    ({"max_candidates": 0}, "milp max_candidates = 0: must be >= 1"),
])
def test_bad_options_fail_with_one_line(kw, msg):
    with pytest.raises(ValueError, match=msg.replace("(", r"\(").replace("[", r"\[")) as ei:
        make_policy("milp", **kw)
    assert "\n" not in str(ei.value)
