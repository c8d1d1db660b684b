"""Spatial helpers shared by the GP flood field and the damage copula: distances and a stable Cholesky."""

from __future__ import annotations

import numpy as np

__all__ = ["points_km", "pairwise_distance_km", "cholesky_jitter", "JITTER"]

#: Relative diagonal jitter added before the Cholesky factorisation.
JITTER = 1e-10


def points_km(xy_km) -> np.ndarray:
    """``xy_km`` as a float array of shape (n, 2) (ValueError otherwise)."""
    xy = np.asarray(xy_km, dtype=float)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy_km must have shape (n, 2), got {xy.shape}")
    return xy


def pairwise_distance_km(xy_km) -> np.ndarray:
    """Euclidean distance matrix (km) between points of shape (n, 2)."""
    xy = points_km(xy_km)
    d = xy[:, None, :] - xy[None, :, :]
    return np.hypot(d[..., 0], d[..., 1])


def cholesky_jitter(cov: np.ndarray) -> np.ndarray:
    """Lower Cholesky factor of ``cov + jitter * mean(diag) * I``."""
    n = cov.shape[0]
    scale = float(np.mean(np.diag(cov))) if n else 0.0
    return np.linalg.cholesky(cov + JITTER * max(scale, 1e-300) * np.eye(n))
