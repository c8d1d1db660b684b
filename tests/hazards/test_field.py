"""The circulant-embedding grid draw of exponential Gaussian fields (utility-size feeders)."""

from __future__ import annotations

import numpy as np
import pytest

from marl_restore.hazards.copula import sample_correlated_bernoulli
from marl_restore.hazards.field import EXACT_MAX_SITES, embedding_error, grid_spacing_km, sample_exponential_field
from marl_restore.hazards.flood import sample_gp_m


def _sites(n, rng, span=10.0):
    return rng.uniform(0.0, span, size=(n, 2))


def test_marginals_and_correlation():
    rng = np.random.default_rng(0)
    xy = _sites(2100, rng, span=6.0)
    ell = 1.0
    z = sample_exponential_field(np.random.default_rng(1), xy, ell, size=300)
    assert z.shape == (300, 2100)
    assert abs(z.mean()) < 0.05 and z.var(axis=0).mean() == pytest.approx(1.0, abs=0.05)
    # pairs at several distances: empirical correlation against exp(-d / ell), grid error sqrt(2) h
    h = grid_spacing_km(xy, ell)
    for d in (0.25, 1.0, 3.0):
        pts = np.array([[1.0, 3.0], [1.0 + d, 3.0]])
        zz = sample_exponential_field(np.random.default_rng(2), np.vstack([xy, pts]), ell, size=1000)[:, -2:]
        r = np.corrcoef(zz.T)[0, 1]
        lo, hi = np.exp(-(d + 1.5 * h) / ell), np.exp(-max(d - 1.5 * h, 0.0) / ell)
        assert lo - 0.09 <= r <= hi + 0.09, (d, r, lo, hi)
    assert embedding_error(xy, ell) < 1e-3


def test_reproducible_and_shapes():
    xy = _sites(2500, np.random.default_rng(3))
    a = sample_exponential_field(np.random.default_rng(4), xy, 0.7)
    b = sample_exponential_field(np.random.default_rng(4), xy, 0.7)
    assert a.shape == (2500,) and np.array_equal(a, b)
    with pytest.raises(ValueError, match="ell_km"):
        sample_exponential_field(np.random.default_rng(0), xy, 0.0)


def test_callers_switch_to_the_grid_above_the_exact_limit():
    rng = np.random.default_rng(5)
    big = _sites(EXACT_MAX_SITES + 500, rng)
    eps = sample_gp_m(np.random.default_rng(6), big, 0.4, 1.5, size=200)
    assert eps.shape == (200, len(big)) and eps.std() == pytest.approx(0.4, rel=0.08)
    p = np.full(len(big), 0.2)
    z = sample_correlated_bernoulli(np.random.default_rng(7), p, big, 1.0, size=300)
    assert z.shape == (300, len(big)) and z.mean() == pytest.approx(0.2, abs=0.03)
    # small site sets keep the exact draw (the IEEE 13/123 scenarios are unchanged)
    small = _sites(50, rng)
    from marl_restore.hazards.flood import cholesky_jitter, exponential_covariance
    g = np.random.default_rng(8)
    expect = g.standard_normal((1, 50)) @ cholesky_jitter(exponential_covariance(small, 0.4, 1.5)).T
    assert np.array_equal(sample_gp_m(np.random.default_rng(8), small, 0.4, 1.5), expect[0])
