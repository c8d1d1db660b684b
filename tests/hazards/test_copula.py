import numpy as np
import pytest

from marl_restore.hazards.copula import copula_correlation, sample_correlated_bernoulli

Z999 = 3.2905  # two-sided 99.9 % normal quantile


def _line(n, spacing_km=1.0):
    return np.column_stack([spacing_km * np.arange(n), np.zeros(n)])


def test_correlation_matrix():
    c = copula_correlation(np.array([[0.0, 0.0], [3.0, 4.0]]), 10.0)
    np.testing.assert_allclose(c, [[1.0, np.exp(-0.5)], [np.exp(-0.5), 1.0]])
    with pytest.raises(ValueError, match="ell_km"):
        copula_correlation(np.zeros((2, 2)), 0.0)


def test_marginals_preserved():
    p = np.array([0.02, 0.1, 0.25, 0.5, 0.7, 0.9, 0.0, 1.0])
    n_draws = 4000
    z = sample_correlated_bernoulli(np.random.default_rng(10), p, _line(8, 0.5), 3.0,
                                    size=n_draws)
    assert z.shape == (n_draws, 8) and z.dtype == bool
    half_width = Z999 * np.sqrt(p * (1 - p) / n_draws)
    assert np.all(np.abs(z.mean(axis=0) - p) <= half_width + 1e-12)


def test_single_draw_shape():
    z = sample_correlated_bernoulli(np.random.default_rng(0), np.full(4, 0.5), _line(4), 1.0)
    assert z.shape == (4,) and z.dtype == bool


def _neighbour_corr(z):
    a, b = z[:, :-1].astype(float), z[:, 1:].astype(float)
    return np.mean([np.corrcoef(a[:, i], b[:, i])[0, 1] for i in range(a.shape[1])])


def test_clustering_grows_with_ell():
    p, n_draws = np.full(10, 0.3), 4000
    rng = np.random.default_rng(11)
    stats = []
    for ell in (0.05, 1.0, 10.0):
        z = sample_correlated_bernoulli(rng, p, _line(10), ell, size=n_draws)
        stats.append((_neighbour_corr(z), z.sum(axis=1).var()))
    corr, var = zip(*stats)
    assert corr[0] < corr[1] < corr[2]
    assert var[0] < var[1] < var[2]
    # near-independence at tiny ell: count variance ~ sum p (1 - p) = 2.1
    assert var[0] == pytest.approx(np.sum(p * (1 - p)), rel=0.1)
    assert abs(corr[0]) < 0.05


def test_validation():
    with pytest.raises(ValueError, match="p"):
        sample_correlated_bernoulli(np.random.default_rng(0), np.array([0.5, 1.2]), _line(2), 1.0)
    with pytest.raises(ValueError, match="sites"):
        sample_correlated_bernoulli(np.random.default_rng(0), np.full(3, 0.5), _line(2), 1.0)
