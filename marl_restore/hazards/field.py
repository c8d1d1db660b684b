"""Standard Gaussian fields with exponential correlation ``exp(-d / ell)`` at a set of sites.

Both the flood perturbation (paper eq. flooddepth) and the damage copula (eq. copula) need
``Z ~ N(0, Sigma)``, ``Sigma_ij = exp(-d_ij / ell)``, at every component (and road segment).

* Up to :data:`EXACT_MAX_SITES` sites: the exact draw ``Z = xi L^T`` with ``L`` the Cholesky
  factor of ``Sigma`` (cubic in the number of sites; this is the path of IEEE 13 and 123, and it
  draws exactly as before, so their scenarios are unchanged).
* Above it (a utility feeder: IEEE 8500 has about 5,700 sites): the field is drawn exactly on a
  regular grid of spacing ``h = min(ell / GRID_PER_ELL, ...)`` covering the sites, by circulant
  embedding (Dietrich & Newsam 1997: the grid covariance embedded in a periodic one twice the
  size, diagonalised by the 2-D FFT), and each site takes the value of its nearest grid node.
  Marginals stay exactly ``N(0, 1)``; the correlation of two sites is ``exp(-d' / ell)`` with
  ``d'`` the distance of their grid nodes, ``|d' - d| <= sqrt(2) h`` (``h = ell / 8``: within
  0.18 ell). Cost ``O(G log G)`` in the grid size ``G`` and linear in the sites; a few negative
  embedding eigenvalues (rounding, or a domain much smaller than ``ell``) are set to zero and
  their share is reported by :func:`embedding_error`.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sample_exponential_field", "EXACT_MAX_SITES", "GRID_PER_ELL", "grid_spacing_km", "embedding_error"]

#: the exact (Cholesky) draw is used up to this many sites
EXACT_MAX_SITES = 2000
#: grid nodes per correlation length for the circulant-embedding draw
GRID_PER_ELL = 8.0
#: the embedding grid is capped at this many nodes per side (the spacing grows beyond it)
MAX_GRID_SIDE = 1024


def grid_spacing_km(xy_km: np.ndarray, ell_km: float) -> float:
    """Grid spacing of the embedding draw: ``ell / GRID_PER_ELL``, coarser if the side would exceed the cap."""
    span = float(np.max(np.ptp(np.atleast_2d(xy_km), axis=0))) if len(xy_km) else 0.0
    return max(ell_km / GRID_PER_ELL, span / (MAX_GRID_SIDE - 1), 1e-9)


def _embedding(nx: int, ny: int, h: float, ell: float) -> np.ndarray:
    """Eigenvalues of the periodic (2 nx) x (2 ny) embedding of the grid correlation."""
    mx, my = 2 * nx, 2 * ny
    ix = np.minimum(np.arange(mx), mx - np.arange(mx)) * h
    iy = np.minimum(np.arange(my), my - np.arange(my)) * h
    first = np.exp(-np.hypot(ix[:, None], iy[None, :]) / ell)
    return np.fft.fft2(first).real


def embedding_error(xy_km, ell_km: float) -> float:
    """Share of the embedding spectrum that is negative (and set to zero) for these sites."""
    xy = np.atleast_2d(np.asarray(xy_km, float))
    h = grid_spacing_km(xy, ell_km)
    n = np.floor(np.ptp(xy, axis=0) / h).astype(int) + 1
    lam = _embedding(int(n[0]), int(n[1]), h, ell_km)
    return float(-lam[lam < 0].sum() / np.abs(lam).sum())


def sample_exponential_field(rng: np.random.Generator, xy_km, ell_km: float, size: int | None = None) -> np.ndarray:
    """Grid (circulant-embedding) draws of the standard field at ``xy_km`` (n, 2); module docstring.

    The callers (:func:`~marl_restore.hazards.flood.sample_gp_m`,
    :func:`~marl_restore.hazards.copula.sample_correlated_bernoulli`) use it above
    :data:`EXACT_MAX_SITES` sites and their exact Cholesky draw below.

    Args:
        rng: random generator.
        xy_km: site coordinates (km).
        ell_km: correlation length (km, > 0).
        size: ``None`` for shape (n,), an int k for shape (k, n).
    """
    if not ell_km > 0:
        raise ValueError(f"ell_km must be > 0, got {ell_km}")
    xy = np.atleast_2d(np.asarray(xy_km, float))
    n = len(xy)
    k = 1 if size is None else int(size)
    if k < 0:
        raise ValueError(f"size must be >= 0 or None, got {size}")
    out = np.empty((k, n))
    if n == 0 or k == 0:
        return out[0] if size is None else out
    h = grid_spacing_km(xy, ell_km)
    lo = xy.min(axis=0)
    idx = np.rint((xy - lo) / h).astype(np.int64)
    nx, ny = int(idx[:, 0].max()) + 1, int(idx[:, 1].max()) + 1
    lam = np.maximum(_embedding(nx, ny, h, ell_km), 0.0)
    mx, my = lam.shape
    amp = np.sqrt(lam / (mx * my))
    j = 0
    while j < k:  # each complex draw gives two independent fields (real and imaginary parts)
        xi = rng.standard_normal((2, mx, my))
        f = np.fft.fft2(amp * (xi[0] + 1j * xi[1]))
        for part in (f.real, f.imag):
            if j < k:
                out[j] = part[idx[:, 0], idx[:, 1]]
                j += 1
    return out[0] if size is None else out
