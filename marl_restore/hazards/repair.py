"""Lognormal repair times truncated at a shift length, paper eq. (repair)."""

from __future__ import annotations

import numpy as np
from scipy.special import ndtr, ndtri

__all__ = ["sample_repair_times_h", "truncated_lognormal_mean_h"]


def _check(mu, sigma, max_h):
    mu = np.asarray(mu, dtype=float)
    sigma = np.asarray(sigma, dtype=float)
    max_h = np.asarray(max_h, dtype=float)
    if not np.all(np.isfinite(mu)):
        raise ValueError(f"mu must be finite, got {mu}")
    if not np.all(sigma > 0):
        raise ValueError(f"sigma must be > 0, got {sigma}")
    if not np.all(max_h > 0):
        raise ValueError(f"max_h must be > 0, got {max_h}")
    return mu, sigma, max_h


def sample_repair_times_h(rng: np.random.Generator, mu, sigma, max_h, size=None) -> np.ndarray:
    """Lognormal ``ln tau ~ N(mu, sigma^2)`` truncated exactly to ``(0, max_h]``.

    Inverse CDF: ``u ~ U(0, F(max_h)]``, ``tau = exp(mu + sigma Phi^-1(u))``.

    Args:
        rng: Random generator.
        mu: Log-median (ln h), broadcastable.
        sigma: Log-sd (> 0), broadcastable.
        max_h: Truncation (h, > 0; ``inf`` for none), broadcastable.
        size: Output shape; default the broadcast shape of the parameters.

    Returns:
        Repair times (h).
    """
    mu, sigma, max_h = _check(mu, sigma, max_h)
    with np.errstate(divide="ignore"):
        f_max = ndtr((np.log(max_h) - mu) / sigma)
    if not np.all(f_max > 0):
        raise ValueError("max_h is so far below exp(mu) that the truncated mass underflows")
    shape = np.broadcast_shapes(mu.shape, sigma.shape, max_h.shape) if size is None else size
    u = (1.0 - rng.random(shape)) * f_max  # in (0, F(max_h)]
    tau = np.exp(mu + sigma * ndtri(u))
    return np.minimum(tau, max_h)


def truncated_lognormal_mean_h(mu, sigma, max_h):
    """``E[tau | tau <= max_h]`` for ``ln tau ~ N(mu, sigma^2)`` (h), closed form.

    ``exp(mu + sigma^2/2) Phi((ln max - mu - sigma^2)/sigma) / Phi((ln max - mu)/sigma)``.
    """
    mu, sigma, max_h = _check(mu, sigma, max_h)
    with np.errstate(divide="ignore"):
        lm = np.log(max_h)
    return (np.exp(mu + 0.5 * sigma**2) * ndtr((lm - mu - sigma**2) / sigma)
            / ndtr((lm - mu) / sigma))
