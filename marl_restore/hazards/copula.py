"""Gaussian-copula sampling of spatially correlated damage indicators, paper eq. (copula).

``Z ~ N(0, Sigma)``, ``Sigma_ij = exp(-d_ij / ell)``, ``U = Phi(Z)``, ``z_i = 1{U_i < p_i}``:
each marginal stays Bernoulli(p_i) while nearby sites fail together.
"""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr

from ._spatial import cholesky_jitter, pairwise_distance_km
from .field import EXACT_MAX_SITES, sample_exponential_field

__all__ = ["copula_correlation", "sample_correlated_bernoulli"]


def copula_correlation(xy_km, ell_km) -> np.ndarray:
    """Correlation matrix ``exp(-d_ij / ell)`` (ones on the diagonal), shape (n, n).

    Args:
        xy_km: Site coordinates (km), shape (n, 2).
        ell_km: Correlation range (km, > 0).
    """
    if not ell_km > 0:
        raise ValueError(f"ell_km must be > 0, got {ell_km}")
    return np.exp(-pairwise_distance_km(xy_km) / ell_km)


def sample_correlated_bernoulli(rng: np.random.Generator, p, xy_km, ell_km,
                                size=None) -> np.ndarray:
    """Correlated Bernoulli indicators with marginals ``p`` via a Gaussian copula.

    The latent field is drawn exactly (Cholesky) up to ``EXACT_MAX_SITES`` sites and by the
    circulant-embedding grid draw of :mod:`marl_restore.hazards.field` above.

    Args:
        rng: Random generator.
        p: Marginal probabilities, shape (n,), in [0, 1].
        xy_km: Site coordinates (km), shape (n, 2).
        ell_km: Correlation range (km, > 0).
        size: ``None`` for shape (n,), or an int k for shape (k, n).

    Returns:
        Boolean indicators.
    """
    p = np.asarray(p, dtype=float)
    if p.ndim != 1 or not np.all((p >= 0) & (p <= 1)):
        raise ValueError(f"p must be a 1-D array in [0, 1], got {p}")
    n_sites = len(np.atleast_2d(np.asarray(xy_km, dtype=float)))
    if n_sites != p.shape[0]:
        raise ValueError(f"p has {p.shape[0]} sites but xy_km has {n_sites}")
    k = 1 if size is None else int(size)
    if k < 0:
        raise ValueError(f"size must be >= 0 or None, got {size}")
    if n_sites > EXACT_MAX_SITES:  # a utility feeder: the grid draw (hazards/field.py)
        z = np.atleast_2d(sample_exponential_field(rng, xy_km, ell_km, k))
    else:
        corr = copula_correlation(xy_km, ell_km)
        z = rng.standard_normal((k, p.shape[0])) @ cholesky_jitter(corr).T
    out = ndtr(z) < p
    return out[0] if size is None else out
