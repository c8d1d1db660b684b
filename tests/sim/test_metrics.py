"""sim.metrics: the ENS integral of an hourly profile, critical t95 and the accruals, by hand."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from marl_restore.hazards import handbuilt_scenario
from marl_restore.sim.metrics import Accrual, EpisodeMetrics, critical_t95_min, hourly_integral

MULT = np.array([0.5, 1.0, 2.0, 1.5])
CUM = np.r_[0.0, np.cumsum(MULT)]


@pytest.mark.parametrize("t0,t1,value", [
    (0.0, 4.0, 5.0),                         # the whole profile
    (0.25, 2.5, 0.75 * 0.5 + 1.0 + 0.5 * 2.0),  # partial first and last hours
    (1.0, 3.0, 3.0),                         # on hour boundaries
    (2.2, 2.7, 0.5 * 2.0),                   # inside one hour
    (3.5, 6.0, 2.5 * 1.5),                   # beyond the profile the last hour's value holds
    (-1.0, 1.0, 0.5),                        # before t = 0 nothing accrues
    (1.7, 1.7, 0.0),
])
def test_hourly_integral_by_hand(t0, t1, value):
    assert hourly_integral(MULT, CUM, t0, t1) == pytest.approx(value, abs=1e-12)


def test_hourly_integral_is_additive_and_matches_a_fine_sum():
    rng = np.random.default_rng(3)
    mult = rng.uniform(0.3, 1.7, 24)
    cum = np.r_[0.0, np.cumsum(mult)]
    t = np.sort(rng.uniform(0.0, 30.0, 12))
    for a, b, c in zip(t[:-2], t[1:-1], t[2:]):
        assert hourly_integral(mult, cum, a, b) + hourly_integral(mult, cum, b, c) == pytest.approx(
            hourly_integral(mult, cum, a, c), abs=1e-12)
    # midpoint sum on a 1e-4 h grid
    a, b = 2.37, 27.81
    grid = np.arange(a, b, 1e-4) + 0.5e-4
    fine = mult[np.minimum(np.floor(grid).astype(int), 23)].sum() * 1e-4
    assert hourly_integral(mult, cum, a, b) == pytest.approx(fine, abs=2e-4)


@pytest.mark.parametrize("durations,minutes", [
    ([], 0.0),
    ([2.0], 120.0),
    ([1.0, 2.0, 3.0, 4.0], (3.0 + 0.85 * 1.0) * 60.0),   # rank 0.95 * 3 = 2.85: 3 + 0.85 (4 - 3)
    ([5.0, 1.0], (1.0 + 0.95 * 4.0) * 60.0),
    ([0.5] * 20 + [10.0], 30.0),                         # rank 0.95 * 20 = 19 of 0..20: still 0.5 h
    ([0.5] * 19 + [10.0], (0.5 + 0.05 * 9.5) * 60.0),    # rank 18.05: 5 % of the way to the outlier
])
def test_critical_t95_by_hand(durations, minutes):
    assert critical_t95_min(durations) == pytest.approx(minutes, abs=1e-9)


def test_episode_critical_times_with_a_load_out_at_the_end(tiny):
    # tiny: LD1 (100 kW, not critical), LD2 and LD3 critical
    m = EpisodeMetrics(tiny, handbuilt_scenario(tiny, {}), n_crews=1)
    m.observe_state(0.0, np.array([True, True, True]))
    m.observe_state(0.5, np.array([False, True, True]))    # a non-critical outage does not count
    m.observe_state(1.0, np.array([True, False, True]))    # LD2 out from t = 1
    m.observe_state(2.0, np.array([True, False, False]))   # LD3 out from t = 2
    assert m.pop_new_crit_restored() == 0
    m.observe_state(4.0, np.array([True, True, False]))    # LD2 back at t = 4: 3 h
    assert m.pop_new_crit_restored() == 1 and m.pop_new_crit_restored() == 0
    m.observe_state(5.0, np.array([True, False, False]))   # a second outage of LD2: only the first counts
    m.observe_state(10.0, np.array([True, False, False]))  # the episode ends with LD3 still out: 8 h
    assert m.t_end_h == 10.0
    assert sorted(m.critical_times_h().tolist()) == [3.0, 8.0]

    assert m.crit_t95_min == pytest.approx((3.0 + 0.95 * 5.0) * 60.0)   # 465 min
    assert m.summary()["crit_t95_min"] == m.crit_t95_min and m.summary()["hours"] == 10.0


def test_critical_out_counts_critical_loads_only(tiny):
    m = EpisodeMetrics(tiny, handbuilt_scenario(tiny, {}), n_crews=1)
    assert m.critical_out(np.array([True, True, True])) == 0
    assert m.critical_out(np.array([False, True, True])) == 0  # LD1 is not critical
    assert m.critical_out(np.array([False, False, True])) == 1
    assert m.critical_out(np.array([True, False, False])) == 2


def test_never_out_critical_loads_do_not_count(tiny):
    m = EpisodeMetrics(tiny, handbuilt_scenario(tiny, {}), n_crews=2)
    m.observe_state(0.0, np.array([True, True, False]))
    m.observe_state(6.0, np.array([True, True, True]))
    assert m.critical_times_h().tolist() == [6.0] and m.crit_t95_min == pytest.approx(360.0)
    assert m.crew_travel_km.shape == (2,) and len(m.shifts) == 2 and len(m.breaks) == 2


def test_load_integral_uses_the_scenario_profile(tiny):
    sc = handbuilt_scenario(tiny, {}, horizon_h=3.0, load_multiplier=MULT)
    m = EpisodeMetrics(tiny, sc, n_crews=1)
    assert m.load_integral(0.25, 2.5) == pytest.approx(2.375)
    assert m.load_integral(3.0, 5.0) == pytest.approx(3.0)  # 1.5 holds past the profile


def test_summary_and_replans(tiny):
    m = EpisodeMetrics(tiny, handbuilt_scenario(tiny, {}), n_crews=1)
    m.ens_mwh, m.travel_km, m.idle_h, m.decisions, m.events, m.crit_out_h = 1.5, 12.0, 3.0, 5, 9, 4.25
    m.decision_times.update({0.0, 1.0, 1.0, 2.5})
    m.repairs.extend([(0, 1, 2.0), (0, 2, 3.0)])
    s = m.summary()
    assert s == {"ens_mwh": 1.5, "crit_t95_min": 0.0, "crit_out_h": 4.25, "travel_km": 12.0, "idle_h": 3.0, "decisions": 5, "events": 9,
                 "replans": 3, "violations": 0, "reroutes": 0, "switch_ops": 0, "patrols": 0, "refuses": 0,
                 "joins": 0, "clearings": 0, "repairs": 2, "hours": 0.0}


def test_accrual_add_sums_every_field():
    names = [f.name for f in dataclasses.fields(Accrual)]
    a = Accrual(**{n: i + 1 for i, n in enumerate(names)})
    b = Accrual(**{n: 10 * (i + 1) for i, n in enumerate(names)})
    a.add(b)
    assert [getattr(a, n) for n in names] == [11 * (i + 1) for i in range(len(names))]
    assert [getattr(b, n) for n in names] == [10 * (i + 1) for i in range(len(names))]  # the other is unchanged
    c = Accrual()
    c.add(Accrual(ens_mwh=0.25, travel_km=1.5, idle_h=2.0, violations=1, crit_restored=2, dt_h=0.5))
    c.add(Accrual(ens_mwh=0.5, dt_h=1.0))
    assert (c.ens_mwh, c.travel_km, c.idle_h, c.violations, c.crit_restored, c.dt_h) == (0.75, 1.5, 2.0, 1, 2, 1.5)
