import math

import numpy as np
import pytest

from marl_restore.hazards.repair import sample_repair_times_h, truncated_lognormal_mean_h

MU, SIGMA = math.log(8.5), 0.35  # pole replacement prior


def test_truncated_mean_hand_value():
    # exp(mu + s^2/2) Phi((ln 12 - mu - s^2)/s) / Phi((ln 12 - mu)/s)
    # = 9.0353 * Phi(0.635226) / Phi(0.985226) = 9.0353 * 0.737362 / 0.837739 = 7.95408
    assert truncated_lognormal_mean_h(MU, SIGMA, 12.0) == pytest.approx(7.95408, rel=1e-5)
    assert truncated_lognormal_mean_h(MU, SIGMA, np.inf) == pytest.approx(
        8.5 * math.exp(SIGMA**2 / 2), rel=1e-12)


def test_bounded_and_vectorised():
    rng = np.random.default_rng(40)
    mu = np.log(np.array([8.5, 4.0, 48.0]))
    sigma = np.array([0.35, 0.5, 0.6])
    tau = sample_repair_times_h(rng, mu, sigma, 12.0, size=(5000, 3))
    assert tau.shape == (5000, 3)
    assert np.all((tau > 0) & (tau <= 12.0))
    assert sample_repair_times_h(rng, mu, sigma, 12.0).shape == (3,)


def test_untruncated_median_and_log_mean():
    n = 20_000
    tau = sample_repair_times_h(np.random.default_rng(41), MU, SIGMA, np.inf, size=n)
    assert np.median(tau) == pytest.approx(8.5, rel=0.02)
    assert abs(np.log(tau).mean() - MU) <= 4 * SIGMA / np.sqrt(n)
    assert np.log(tau).std() == pytest.approx(SIGMA, rel=0.03)


def test_truncated_sample_mean():
    n = 20_000
    tau = sample_repair_times_h(np.random.default_rng(42), MU, SIGMA, 12.0, size=n)
    target = truncated_lognormal_mean_h(MU, SIGMA, 12.0)
    assert abs(tau.mean() - target) <= 4 * tau.std() / np.sqrt(n)


def test_validation():
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="sigma"):
        sample_repair_times_h(rng, 1.0, 0.0, 12.0)
    with pytest.raises(ValueError, match="max_h"):
        sample_repair_times_h(rng, 1.0, 0.5, -1.0)
    with pytest.raises(ValueError, match="mu"):
        truncated_lognormal_mean_h(np.nan, 0.5, 12.0)
