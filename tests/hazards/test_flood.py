import numpy as np
import pytest

from marl_restore.hazards.flood import (
    FloodBaseline,
    exponential_covariance,
    flood_depth_m,
    sample_gp_m,
)


def test_covariance_hand_value():
    c = exponential_covariance(np.array([[0.0, 0.0], [0.6, 0.8]]), 0.5, 2.0)
    # d = 1 km: 0.25 * exp(-0.5) = 0.151633
    np.testing.assert_allclose(c, [[0.25, 0.151633], [0.151633, 0.25]], rtol=1e-5)


def test_gp_empirical_covariance():
    sigma, ell, n_draws = 0.4, 2.0, 4000
    xy = np.column_stack([np.linspace(0.0, 3 * ell, 6), np.zeros(6)])
    draws = sample_gp_m(np.random.default_rng(1), xy, sigma, ell, size=n_draws)
    assert draws.shape == (n_draws, 6)
    emp = np.cov(draws, rowvar=False)
    target = exponential_covariance(xy, sigma, ell)
    rho = target / sigma**2
    # standard error of a sample covariance of Gaussians: sigma^2 sqrt((1 + rho^2) / N)
    se = sigma**2 * np.sqrt((1 + rho**2) / n_draws)
    assert np.all(np.abs(emp - target) <= 0.05 * sigma**2 + 4 * se)
    assert np.all(np.abs(draws.mean(axis=0)) <= 4 * sigma / np.sqrt(n_draws))


def test_gp_shapes_and_zero_sigma():
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 0.0]])  # duplicate site: jitter handles it
    rng = np.random.default_rng(2)
    assert sample_gp_m(rng, xy, 0.3, 1.0).shape == (3,)
    g = sample_gp_m(rng, xy, 0.3, 1.0, size=5)
    assert g.shape == (5, 3)
    np.testing.assert_allclose(g[:, 1], g[:, 2], atol=1e-5)
    np.testing.assert_array_equal(sample_gp_m(rng, xy, 0.0, 1.0), 0.0)


def test_validation():
    xy = np.zeros((2, 2))
    with pytest.raises(ValueError, match="ell_km"):
        exponential_covariance(xy, 0.3, 0.0)
    with pytest.raises(ValueError, match="sigma_m"):
        exponential_covariance(xy, -0.3, 1.0)
    with pytest.raises(ValueError, match="xy_km"):
        exponential_covariance(np.zeros(3), 0.3, 1.0)
    with pytest.raises(ValueError, match="width_km"):
        FloodBaseline(0, 0, 0, 1.0, 0.0)


def test_baseline_hand_value():
    base = FloodBaseline(0.0, 0.0, 0.0, 1.5, 2.0)  # channel along the x axis
    # distance 1 km: 1.5 exp(-0.5 * 0.25) = 1.323745
    d = base.depth_m(np.array([[5.0, 1.0], [-3.0, 0.0], [0.0, -2.0]]))
    np.testing.assert_allclose(d, [1.323745, 1.5, 1.5 * np.exp(-0.5)], rtol=1e-6)
    north = FloodBaseline(1.0, 1.0, 90.0, 1.0, 1.0)  # channel along x = 1
    assert north.depth_m(np.array([[2.0, 7.0]]))[0] == pytest.approx(np.exp(-0.5))


def test_flood_depth_clipped_and_centred():
    base = FloodBaseline(0.0, 0.0, 0.0, 3.0, 1.0)
    xy = np.array([[0.0, 0.0], [0.0, 20.0]])
    rng = np.random.default_rng(3)
    d = np.array([flood_depth_m(rng, xy, base, 0.3, 2.0) for _ in range(500)])
    assert np.all(d >= 0)
    assert d[:, 0].mean() == pytest.approx(3.0, abs=4 * 0.3 / np.sqrt(500))
    assert np.mean(d[:, 1] == 0.0) == pytest.approx(0.5, abs=0.1)  # dry half the time
    np.testing.assert_allclose(flood_depth_m(rng, xy, base, 0.0, 2.0), base.depth_m(xy))
