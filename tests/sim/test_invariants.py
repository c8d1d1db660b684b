"""Invariants over many seeded random-feasible-policy episodes on both feeders."""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.hazards import sample_scenario
from marl_restore.sim import SimConfig

from .helpers import CheckedSimulator, greedy_policy, random_policy, replay, run_episode

FAMILIES = ("hurricane", "flood", "combined", "shifted")
CASES = [("ieee13", 3), ("ieee13", 6), ("ieee123", 6), ("ieee123", 12)]


def _check_episode(sim):
    m, cfg = sim.metrics, sim.config
    # ENS equals the integral of unserved load x load multiplier, recomputed independently
    assert m.ens_mwh == pytest.approx(sim.ens_independent(), rel=1e-9, abs=1e-9)
    # the integration covers [0, end] without gaps
    t = 0.0
    for t0, t1, _ in sim.ens_log:
        assert t0 == pytest.approx(t) and t1 > t0
        t = t1
    assert t == pytest.approx(sim.t)
    assert m.violations == 0
    # shift and break rules from the event log
    for k in range(sim.K):
        starts = [e["t_h"] for e in sim.log if e["event"] == "shift_start" and e["crew"] == k]
        ends = [e["t_h"] for e in sim.log if e["event"] == "shift_end" and e["crew"] == k]
        assert len(starts) == len(m.shifts[k])
        for end, nxt in zip(ends, starts[1:]):
            assert nxt - end >= cfg.rest_h - 1e-5, f"crew {k} rested {nxt - end} h < {cfg.rest_h}"
        for s0, s1 in m.breaks[k]:
            assert s1 - s0 == pytest.approx(cfg.break_h)
            assert any(a - 1e-9 <= s0 <= b + 1e-9 for a, b in m.shifts[k]), "break outside a shift"
    for t0, k, _ in sim.repair_starts:  # every repair starts inside a nominal shift window
        assert any(a - 1e-9 <= t0 <= b + 1e-9 for a, b in m.shifts[k])


@pytest.mark.parametrize("name,K", CASES)
def test_invariants_random_policy(name, K):
    feeder = load_feeder(name)
    n_ep = 12 if name == "ieee13" else 8
    sim = CheckedSimulator(feeder, SimConfig(n_crews=K, horizon_h=96.0))
    rng = np.random.default_rng(1234 + K)
    n_breaks = n_repairs = 0
    for i in range(n_ep):
        fam = FAMILIES[i % len(FAMILIES)]
        sc = sample_scenario(feeder, fam, 100 + i, horizon_h=96.0)
        run_episode(sim, sc, random_policy(rng, no_hold=bool(i % 2)))
        assert sim.done and (sim.terminated != sim.truncated)
        _check_episode(sim)
        n_breaks += sum(len(b) for b in sim.metrics.breaks)
        n_repairs += len(sim.metrics.repairs)
    assert n_breaks > 0 and n_repairs > 0


@pytest.mark.parametrize("name,K,families", [("ieee13", 3, FAMILIES), ("ieee123", 6, ("hurricane", "combined"))])
def test_everything_repaired_given_time(name, K, families):
    feeder = load_feeder(name)
    H = 30 * 24.0
    sim = CheckedSimulator(feeder, SimConfig(n_crews=K, horizon_h=H))
    rng = np.random.default_rng(7)
    for i, fam in enumerate(families):
        sc = sample_scenario(feeder, fam, 200 + i, horizon_h=H)
        run_episode(sim, sc, greedy_policy(rng))
        assert sim.terminated and not sim.truncated, (fam, sim.net.damaged.sum(), sim.pending_tickets)
        assert not sim.net.damaged.any()
        assert len(sim.metrics.repairs) == sc.n_damaged
        assert sim.net.served_kw == pytest.approx(sim.net.total_kw)
        _check_episode(sim)


@pytest.mark.parametrize("name,K,fam", [("ieee13", 3, "hurricane"), ("ieee123", 6, "combined")])
def test_same_seed_same_actions_reproduce(name, K, fam):
    feeder = load_feeder(name)
    cfg = SimConfig(n_crews=K, horizon_h=96.0)
    sc = sample_scenario(feeder, fam, 3, horizon_h=96.0)
    a = run_episode(CheckedSimulator(feeder, cfg), sc, random_policy(np.random.default_rng(5)))
    b = replay(CheckedSimulator(feeder, cfg), sample_scenario(feeder, fam, 3, horizon_h=96.0), a.actions)
    assert a.log == b.log
    sa, sb = a.metrics.summary(), b.metrics.summary()
    assert {k: v for k, v in sa.items() if not k.startswith("runtime")} == \
        {k: v for k, v in sb.items() if not k.startswith("runtime")}
    assert a.metrics.repairs == b.metrics.repairs
    assert np.array_equal(a.metrics.crew_travel_km, b.metrics.crew_travel_km)
    assert len(a.log) > 10
