import numpy as np
import pytest

from marl_restore.hazards.discovery import (
    DiscoveryRate,
    clear_time_h,
    sample_arrival_times,
    sample_nhpp_thinning,
)


def test_normalisation_and_shape():
    rate = DiscoveryRate(n_expected=100.0, t_clear_h=10.0)
    assert rate.integral(0.0, np.inf) == pytest.approx(100.0, rel=1e-9)
    t = np.linspace(0.0, 1500.0, 1_500_001)
    lam = rate(t)
    assert lam.shape == t.shape
    assert np.trapezoid(lam, t) == pytest.approx(100.0, rel=1e-4)  # independent check
    assert np.all(lam[t < 10.0] == 0.0)
    # piecewise-exact partial integral vs trapezoid
    m = t <= 48.0
    assert rate.integral(0.0, 48.0) == pytest.approx(np.trapezoid(lam[m], t[m]), rel=1e-4)
    assert rate.upper_bound() >= lam.max()


def test_daylight_factor():
    rate = DiscoveryRate(10.0, 0.0, t0_clock_h=6.0)
    # clock 06:00 night, 07:00 day, 18:59 day, 19:00 night, next day 07:00 day
    np.testing.assert_allclose(rate.daylight([0.0, 1.0, 12.98, 13.0, 25.0]),
                               [0.3, 1.0, 1.0, 0.3, 1.0])


def test_validation():
    with pytest.raises(ValueError, match="k"):
        DiscoveryRate(10.0, 0.0, k=0.0)
    with pytest.raises(ValueError, match="night_factor"):
        DiscoveryRate(10.0, 0.0, night_factor=1.5)
    with pytest.raises(ValueError, match="day_start_h"):
        DiscoveryRate(10.0, 0.0, day_start_h=20.0)
    with pytest.raises(ValueError, match="t1_h"):
        DiscoveryRate(10.0, 0.0).integral(5.0, 1.0)
    with pytest.raises(ValueError, match="lam_max"):
        sample_nhpp_thinning(np.random.default_rng(0), DiscoveryRate(50.0, 0.0), 72.0, lam_max=0.1)


def test_thinning_mean_count_and_daylight():
    rate = DiscoveryRate(n_expected=50.0, t_clear_h=4.0)
    t_end, reps = 72.0, 600
    rng = np.random.default_rng(30)
    runs = [sample_nhpp_thinning(rng, rate, t_end) for _ in range(reps)]
    counts = np.array([r.size for r in runs])
    m = rate.integral(0.0, t_end)
    assert abs(counts.mean() - m) <= 4 * np.sqrt(m / reps)
    assert all(np.all(np.diff(r) >= 0) and (r.size == 0 or (r[0] >= 4.0 and r[-1] <= t_end))
               for r in runs)
    times = np.concatenate(runs)
    day = rate.daylight(times) == 1.0
    # expected daytime share from exact integrals over the day windows
    edges = np.arange(0.0, t_end + 1e-9, 0.5)
    piece = np.array([rate.integral(a, b) for a, b in zip(edges[:-1], edges[1:])])
    share = piece[rate.daylight(0.5 * (edges[:-1] + edges[1:])) == 1.0].sum() / piece.sum()
    assert abs(day.mean() - share) <= 4 * np.sqrt(share * (1 - share) / times.size)
    # more tickets per hour by day than by night
    hours = np.mod(6.0 + np.floor(times), 24.0)
    per_hour_day = np.sum((hours >= 7) & (hours < 19)) / 12.0
    per_hour_night = np.sum((hours < 7) | (hours >= 19)) / 12.0
    assert per_hour_day > 1.5 * per_hour_night


def test_arrival_times_ks():
    rate = DiscoveryRate(n_expected=80.0, t_clear_h=3.0)
    n, t_end = 2000, 96.0
    t = sample_arrival_times(np.random.default_rng(31), n, rate, t_end)
    assert t.size == n and np.all(np.diff(t) >= 0) and t[0] >= 0 and t[-1] <= t_end
    grid = np.linspace(0.0, t_end, 193)
    total = rate.integral(0.0, t_end)
    cdf = np.array([rate.integral(0.0, g) for g in grid]) / total
    ecdf = np.searchsorted(t, grid, side="right") / n
    assert np.max(np.abs(ecdf - cdf)) < 1.63 / np.sqrt(n)  # KS 99 % critical value
    assert sample_arrival_times(np.random.default_rng(0), 0, rate, t_end).size == 0


def test_clear_time():
    t = np.array([0.0, 1.0, 2.0, 3.0, 4.0])
    g = np.array([[20.0, 17.0, 10.0, 5.0, 5.0],
                  [5.0, 10.0, 18.0, 12.0, 3.0]])
    assert clear_time_h(t, g) == 3.0
    assert clear_time_h(t, g[0]) == 2.0
    assert clear_time_h(t, np.full(5, 10.0)) == 0.0
    assert clear_time_h(t, g, threshold_mps=25.0) == 0.0
    with pytest.raises(ValueError, match="extend"):
        clear_time_h(t, np.full(5, 30.0))
