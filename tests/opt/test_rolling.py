"""The epoch model of the rolling MILP on hand-built instances with a known optimal choice, its
time cap, empty instances and the warm start."""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.opt.rolling import EpochProblem, epoch_edges_h, solve_epoch


def problem(jobs, groups, cands, n_crews=1, nodes=None, n_options=0, pool_hours=None, la=2.0, horizon=24.0,
            **kw) -> EpochProblem:
    """``jobs``: list of work hours; ``groups``: list of (mw, node, own_jobs, options, cuts);
    ``cands``: list of dicts (crew, job, opts, start, rate, travel, shift, action); ``nodes``:
    list of (parent, jobs)."""
    edges = epoch_edges_h(la, horizon)
    nodes = nodes or []
    n = len(jobs)
    c = {k: [d.get(k, v) for d in cands] for k, v in (("crew", 0), ("job", -1), ("opts", []), ("start", 0.0),
                                                        ("rate", 1.0), ("travel", 0.0), ("shift", 99.0),
                                                        ("action", 0))}
    return EpochProblem(
        edges_h=edges, lookahead_h=la, work_h=np.asarray(jobs, float), base_rate=np.zeros(n),
        base_until_h=np.full(n, np.inf), pool_release_h=np.full(n, la), pool_rate=np.full(n, 1.0) / np.maximum(jobs, 1e-9),
        cap=np.ones(n), pool_hours_h=np.zeros(len(edges) - 1) if pool_hours is None else pool_hours(edges[1:]),
        group_mw=np.array([g[0] for g in groups], float), node_parent=np.array([p for p, _ in nodes], np.int64),
        node_jobs=[list(j) for _, j in nodes], group_node=np.array([g[1] for g in groups], np.int64),
        group_jobs=[list(g[2]) for g in groups], group_options=[list(g[3]) for g in groups],
        group_cuts=[list(g[4]) for g in groups], n_options=n_options, crews=[f"crew_{k}" for k in range(n_crews)],
        cand_crew=np.array(c["crew"], np.int64), cand_job=np.array(c["job"], np.int64), cand_options=c["opts"],
        cand_start_h=np.array(c["start"], float), cand_rate=np.array(c["rate"], float),
        cand_travel_h=np.array(c["travel"], float), cand_shift_end_h=np.array(c["shift"], float),
        cand_action=np.array(c["action"], np.int64), **kw)


def test_edges_cover_the_window_finely_then_coarsely():
    e = epoch_edges_h(2.0, 48.0)
    assert e[:3].tolist() == [0.0, 1.0, 2.0]
    assert np.all(np.diff(e) > 0) and e[-1] == 48.0
    assert set(np.diff(e[e >= 24 - 1e-9])) == {8.0}
    with pytest.raises(ValueError, match="lookahead_h=0"):
        epoch_edges_h(0.0, 48.0)


def test_one_crew_takes_the_short_job_first_smiths_rule():
    """Two 1 MW loads behind one job each: 1 h and 4 h of work, both at the crew's feet. Taking the
    short one first serves 1 MW from 1 h (the long one waits for the pool, after the window); taking
    the long one serves 1 MW from 4 h only. Smith's rule (weight / time): short first."""
    p = problem([1.0, 4.0], [(1.0, -1, [0], [], []), (1.0, -1, [1], [], [])],
                [dict(job=0, action=10), dict(job=1, action=11)],
                pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    plan = solve_epoch(p, 5.0)
    assert plan.actions == {"crew_0": 10}
    assert plan.status == "Optimal" and plan.has_solution


def test_weight_beats_length_when_the_ratio_says_so():
    """1 MW behind 1 h against 10 MW behind 4 h: ratios 1 and 2.5 MW/h, the long job first."""
    p = problem([1.0, 4.0], [(1.0, -1, [0], [], []), (10.0, -1, [1], [], [])],
                [dict(job=0, action=10), dict(job=1, action=11)],
                pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    assert solve_epoch(p, 5.0).actions == {"crew_0": 11}


def test_precedence_upstream_first():
    """A trunk fault (node 0, 2 h) darkens both groups; a lateral fault (node 1 below node 0, 1 h)
    only the 5 MW lateral. Repairing the lateral first lights nothing until the trunk is done:
    the crew goes to the trunk although the lateral's job is shorter and heavier."""
    nodes = [(-1, [0]), (0, [1])]
    p = problem([2.0, 1.0], [(1.0, 0, [], [], []), (5.0, 1, [], [], [])],
                [dict(job=0, action=20), dict(job=1, action=21)], nodes=nodes,
                pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    assert solve_epoch(p, 5.0).actions == {"crew_0": 20}


def test_a_switching_plan_beats_every_repair_order():
    """4 MW lie behind a 10 h repair; a tie closure 0.5 h away back-feeds them. Any repair order
    serves them from 10 h at best; the switching plan from 0.5 h (and the repair is the pool's)."""
    p = problem([10.0], [(4.0, -1, [0], [0], [])],
                [dict(job=0, action=30), dict(opts=[(0, 0.5)], start=0.3, travel=0.3, action=31)],
                n_options=1, pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    plan = solve_epoch(p, 5.0)
    assert plan.actions == {"crew_0": 31}
    # the same instance without the option: the repair
    p2 = problem([10.0], [(4.0, -1, [0], [], [])], [dict(job=0, action=30)],
                 pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    assert solve_epoch(p2, 5.0).actions == {"crew_0": 30}


def test_an_isolation_that_cuts_off_load_repairs_would_restore_is_not_worth_its_gain():
    """Opening a switch lights 0.2 MW upstream now but cuts off 3 MW below it that the 1 h repair
    in reach would restore: the crew repairs. With nothing restoring the 3 MW (no candidate repair
    and no pool), the isolation pays."""
    groups = [(0.2, -1, [0], [0], []), (3.0, -1, [0], [], [0])]
    cands = [dict(job=0, action=40), dict(opts=[(0, 0.3), (1, 0.3)], start=0.1, action=41)]
    p = problem([1.0], groups, cands, n_options=2, pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    assert solve_epoch(p, 5.0).actions == {"crew_0": 40}
    p2 = problem([1.0], groups, cands[1:], n_options=2)
    assert solve_epoch(p2, 5.0).actions == {"crew_0": 41}


def test_two_crews_share_out_the_jobs_and_respect_the_cap():
    """Two crews, two equal jobs, each at most one new crew: one crew each."""
    p = problem([2.0, 2.0], [(1.0, -1, [0], [], []), (1.0, -1, [1], [], [])],
                [dict(crew=0, job=0, action=1), dict(crew=0, job=1, action=2),
                 dict(crew=1, job=0, action=1, travel=0.1), dict(crew=1, job=1, action=2)], n_crews=2)
    plan = solve_epoch(p, 5.0)
    assert sorted(plan.actions.values()) == [1, 2]
    assert plan.actions["crew_1"] == 2  # the shorter drive


def test_an_empty_epoch_is_handled_and_recorded():
    p = problem([], [], [])
    plan = solve_epoch(p, 1.0)
    assert plan.actions == {} and plan.status == "Empty" and not plan.has_solution
    rec = plan.record()
    assert rec["status"] == "Empty" and rec["n_binaries"] == 0


def test_the_cap_is_a_hard_limit_on_build_and_solve():
    """A large random instance under a 0.05 s cap: the whole replan (build included) stays within
    the cap plus 0.25 s (HiGHS checks its clock between nodes; the build is a few ms)."""
    rng = np.random.default_rng(0)
    nj, K = 60, 8
    jobs = rng.uniform(1, 10, nj)
    groups = [(float(rng.uniform(0.05, 1.0)), -1, [int(j)], [], []) for j in range(nj)]
    cands = [dict(crew=k, job=j, start=float(rng.uniform(0, 2)), travel=float(rng.uniform(0, 2)),
                  action=100 + j) for k in range(K) for j in range(nj)]
    p = problem(list(jobs), groups, cands, n_crews=K, pool_hours=lambda t: K * np.clip(t - 2.0, 0, None))
    plan = solve_epoch(p, 0.05, mip_rel_gap=0.0)
    assert plan.seconds <= 0.05 + 0.25
    assert plan.n_binaries == nj * K
    with pytest.raises(ValueError, match="time_limit_s = 0"):
        solve_epoch(p, 0.0)


def test_a_warm_start_from_the_previous_plan_is_used():
    p = problem([1.0, 4.0], [(1.0, -1, [0], [], []), (1.0, -1, [1], [], [])],
                [dict(job=0, action=10), dict(job=1, action=11)],
                pool_hours=lambda t: np.clip(t - 2.0, 0, None))
    plan = solve_epoch(p, 5.0, warm={"crew_0": 11})
    assert plan.warm_started and plan.actions == {"crew_0": 10}  # the start is only a start
    assert not solve_epoch(p, 5.0, warm={"crew_0": 99}).warm_started
