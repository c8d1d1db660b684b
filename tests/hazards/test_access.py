import numpy as np
import pytest

from marl_restore.hazards.access import (
    ROAD_WIND_V50_MPS,
    RhoSchedule,
    road_closure_probability,
    sample_rho_schedule,
    sample_road_closures,
    travel_time_h,
)


def test_wind_medians_per_road_class():
    """Each class closes with probability 1/2 at its own median gust; tree-lined locals close first."""
    from marl_restore.grid.roads import ROAD_CLASSES

    assert ROAD_WIND_V50_MPS == {"arterial": 55.0, "local": 40.0}
    assert tuple(ROAD_WIND_V50_MPS) == ROAD_CLASSES  # road_class index k is the k-th key
    for k, name in enumerate(ROAD_CLASSES):
        v50 = ROAD_WIND_V50_MPS[name]
        q = road_closure_probability(np.array([0.9 * v50, v50, 1.1 * v50]), np.zeros(3), np.full(3, k))
        assert q[1] == pytest.approx(0.5) and q[0] < 0.5 < q[2]
    q = road_closure_probability(np.full(2, 47.0), np.zeros(2), np.array([0, 1]))
    assert q[1] > 0.5 > q[0]


def test_closure_probability_hand_values():
    q = road_closure_probability(np.array([55.0, 40.0, 0.0, 0.0]), np.array([0.0, 0.3, 0.5, 0.0]),
                                 np.array([0, 1, 0, 1]))
    # arterial at its median: 0.5; local at its wind median and at the closure depth:
    # 1 - 0.5 * 0.5 = 0.75; depth 0.5 m: Phi(ln(0.5/0.3)/0.25) = Phi(2.0433) = 0.979489
    np.testing.assert_allclose(q, [0.5, 0.75, 0.979489, 0.0], rtol=1e-5)


def test_closure_probability_validation():
    with pytest.raises(ValueError, match="road_class"):
        road_closure_probability(np.ones(2), np.zeros(2), np.array([0, 2]))
    with pytest.raises(ValueError, match="road_class"):
        road_closure_probability(np.ones(2), np.zeros(2), np.array([0.0, 1.0]))


def test_sample_closures_rate():
    n = 20_000
    q = np.full(n, 0.3)
    closed, reopen = sample_road_closures(np.random.default_rng(20), q, np.zeros(n))
    assert closed.dtype == bool and reopen.shape == (n,)
    assert abs(closed.mean() - 0.3) <= 3.29 * np.sqrt(0.21 / n)
    assert np.all(reopen[~closed] == 0.0) and np.all(reopen[closed] > 0)


def test_reopen_times():
    n = 20_000
    depth = np.where(np.arange(n) < 10, 1.2, 0.0)
    closed, reopen = sample_road_closures(np.random.default_rng(21), np.ones(n), depth)
    assert closed.all()
    # flood recession: 24 ln(1.2 / 0.3) = 33.271 h
    np.testing.assert_allclose(reopen[:10], 24.0 * np.log(4.0), rtol=1e-12)
    assert np.median(reopen[10:]) == pytest.approx(12.0, rel=0.04)
    assert np.std(np.log(reopen[10:])) == pytest.approx(0.8, rel=0.03)
    _, r2 = sample_road_closures(np.random.default_rng(0), np.ones(1), np.array([0.3]),
                                 recession_h=10.0)
    assert r2[0] == 0.0  # exactly at the closure depth: reopens at once


def test_rho_schedule_hand_values():
    s = RhoSchedule(1.6)
    np.testing.assert_allclose(s(np.array([-5.0, 0.0, 48.0, 96.0, 500.0])),
                               [1.6, 1.6, 1.3, 1.0, 1.0])
    assert RhoSchedule(2.5)(0.0) == 2.0  # clipped to rho_hi


def test_rho_schedule_bounds_over_samples():
    rng = np.random.default_rng(22)
    t = np.linspace(0.0, 300.0, 301)
    for _ in range(200):
        s = sample_rho_schedule(rng)
        assert 1.2 <= s.rho0 <= 2.0
        r = s(t)
        assert np.all((r >= s.rho_lo) & (r <= s.rho_hi))
        assert np.all(np.diff(r) <= 1e-12)  # easing down


def test_rho_schedule_validation():
    with pytest.raises(ValueError, match="rho_lo"):
        RhoSchedule(1.5, rho_lo=2.0, rho_hi=1.5)
    with pytest.raises(ValueError, match="rho0"):
        RhoSchedule(-1.0)
    with pytest.raises(ValueError, match="t_end_h"):
        RhoSchedule(1.5, t_end_h=0.0)
    with pytest.raises(ValueError, match="rho0_range"):
        sample_rho_schedule(np.random.default_rng(0), rho0_range=(2.0, 1.0))


def test_travel_time():
    assert travel_time_h(10.0, 1.5, 40.0) == pytest.approx(0.375)
    np.testing.assert_allclose(travel_time_h(np.array([0.0, 20.0, np.inf]), 1.0, 40.0),
                               [0.0, 0.5, np.inf])
    with pytest.raises(ValueError, match="speed_kmph"):
        travel_time_h(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="distance_km"):
        travel_time_h(-1.0, 1.0, 40.0)


def test_wind_scale_applies_to_the_wind_term_only():
    """A road under 1 m of water is closed (p = Phi(ln(1/0.3)/0.25) = 0.99999) whatever the family's
    road_q_scale; the scale multiplies the tree-fall term: q = 1 - (1 - s p_w)(1 - p_f)."""
    from scipy.stats import norm

    from marl_restore.hazards.access import road_closure_probability

    gust = np.array([0.0, 55.0, 55.0])
    depth = np.array([1.0, 0.0, 0.3])
    cls = np.array([1, 0, 0])
    q = road_closure_probability(gust, depth, cls, wind_scale=0.35)
    p_flood_1m = norm.cdf(np.log(1.0 / 0.3) / 0.25)
    assert q[0] == pytest.approx(p_flood_1m) and q[0] > 0.9999
    assert q[1] == pytest.approx(0.35 * 0.5)  # arterial median gust 55 m/s: p_w = 0.5
    assert q[2] == pytest.approx(1 - (1 - 0.175) * (1 - 0.5))  # 0.3 m: p_f = 0.5
    with pytest.raises(ValueError, match="wind_scale"):
        road_closure_probability(gust, depth, cls, wind_scale=1.5)
