"""Flood depth field: Gaussian-valley baseline plus a Gaussian-process perturbation.

Paper eq. (flooddepth): ``D(x) = Dbar(x) + eps(x)``, ``eps ~ GP(0, sigma^2 exp(-h/ell))``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ._spatial import cholesky_jitter, pairwise_distance_km, points_km
from .field import EXACT_MAX_SITES, sample_exponential_field

__all__ = [
    "pairwise_distance_km",
    "exponential_covariance",
    "sample_gp_m",
    "FloodBaseline",
    "flood_depth_m",
]

def exponential_covariance(xy_km, sigma_m, ell_km) -> np.ndarray:
    """Exponential covariance ``sigma^2 exp(-h / ell)`` between sites.

    Args:
        xy_km: Site coordinates (km), shape (n, 2).
        sigma_m: Standard deviation of the perturbation (m, >= 0).
        ell_km: Correlation range (km, > 0).

    Returns:
        Covariance matrix (m^2), shape (n, n).
    """
    if not sigma_m >= 0:
        raise ValueError(f"sigma_m must be >= 0, got {sigma_m}")
    if not ell_km > 0:
        raise ValueError(f"ell_km must be > 0, got {ell_km}")
    return sigma_m**2 * np.exp(-pairwise_distance_km(xy_km) / ell_km)


def sample_gp_m(rng: np.random.Generator, xy_km, sigma_m, ell_km, size=None) -> np.ndarray:
    """Zero-mean GP draws with exponential covariance at the sites.

    Exact (Cholesky) up to ``EXACT_MAX_SITES`` sites, the circulant-embedding grid draw of
    :mod:`marl_restore.hazards.field` above.

    Args:
        rng: Random generator.
        xy_km: Site coordinates (km), shape (n, 2).
        sigma_m: Standard deviation (m, >= 0).
        ell_km: Correlation range (km, > 0).
        size: ``None`` for one draw of shape (n,), or an int k for shape (k, n).

    Returns:
        Perturbation (m).
    """
    if len(points_km(xy_km)) > EXACT_MAX_SITES:  # a utility feeder: the grid draw (hazards/field.py)
        if not sigma_m >= 0:
            raise ValueError(f"sigma_m must be >= 0, got {sigma_m}")
        return sigma_m * sample_exponential_field(rng, xy_km, ell_km, size)
    cov = exponential_covariance(xy_km, sigma_m, ell_km)
    n = cov.shape[0]
    k = 1 if size is None else int(size)
    if k < 0:
        raise ValueError(f"size must be >= 0 or None, got {size}")
    z = rng.standard_normal((k, n))
    draws = np.zeros((k, n)) if sigma_m == 0 else z @ cholesky_jitter(cov).T
    return draws[0] if size is None else draws


@dataclass(frozen=True)
class FloodBaseline:
    """Straight river/low-lying channel with a Gaussian depth valley across it.

    Attributes:
        x0_km, y0_km: A point on the channel centre line (km).
        heading_deg: Direction of the channel line (degrees, 0 = +x, 90 = +y).
        peak_depth_m: Depth on the centre line (m, >= 0).
        width_km: Gaussian half-width across the channel (km, > 0).
    """

    x0_km: float
    y0_km: float
    heading_deg: float
    peak_depth_m: float
    width_km: float

    def __post_init__(self) -> None:
        if not self.peak_depth_m >= 0:
            raise ValueError(f"peak_depth_m must be >= 0, got {self.peak_depth_m}")
        if not self.width_km > 0:
            raise ValueError(f"width_km must be > 0, got {self.width_km}")

    def distance_km(self, xy_km) -> np.ndarray:
        """Perpendicular distance (km) from each site to the channel line."""
        xy = points_km(xy_km)
        h = np.deg2rad(self.heading_deg)
        dx, dy = xy[:, 0] - self.x0_km, xy[:, 1] - self.y0_km
        return np.abs(dx * np.sin(h) - dy * np.cos(h))

    def depth_m(self, xy_km) -> np.ndarray:
        """Baseline depth ``peak * exp(-0.5 (dist / width)^2)`` (m), shape (n,)."""
        return self.peak_depth_m * np.exp(-0.5 * (self.distance_km(xy_km) / self.width_km) ** 2)


def flood_depth_m(rng: np.random.Generator, xy_km, baseline: FloodBaseline,
                  sigma_m, ell_km) -> np.ndarray:
    """Flood depth ``max(0, Dbar(x) + eps(x))`` at the sites (m), shape (n,).

    Negative depth means dry ground, so the sum is clipped at 0.
    """
    eps = sample_gp_m(rng, xy_km, sigma_m, ell_km)
    return np.maximum(0.0, baseline.depth_m(xy_km) + eps)
