"""Progressive outage discovery: the NHPP intensity ``lambda(t)``, thinning and conditional
arrival sampling, paper eq. (nhpp); defaults from ``parameters.md`` section 6.

``lambda(t) = n_expected * c * gamma_pdf(t - t_clear; k, theta) * daylight(t)``, where the
daylight factor is 1 between ``day_start_h`` and ``day_end_h`` of the local clock and
``night_factor`` otherwise, and ``c`` makes the integral over ``[0, inf)`` equal ``n_expected``.
Integrals are exact: the daylight factor is piecewise constant and the Gamma CDF is closed form.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.stats import gamma

__all__ = ["DiscoveryRate", "sample_nhpp_thinning", "sample_arrival_times", "clear_time_h"]


@dataclass(frozen=True)
class DiscoveryRate:
    """Ticket-discovery intensity (tickets per hour), times in hours since scenario start."""

    n_expected: float
    t_clear_h: float
    k: float = 2.0
    theta_h: float = 12.0
    day_start_h: float = 7.0
    day_end_h: float = 19.0
    night_factor: float = 0.3
    t0_clock_h: float = 6.0
    c: float = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        for name in ("n_expected", "t_clear_h"):
            if not getattr(self, name) >= 0:
                raise ValueError(f"{name} must be >= 0, got {getattr(self, name)}")
        for name in ("k", "theta_h"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, got {getattr(self, name)}")
        if not 0 <= self.day_start_h < self.day_end_h <= 24:
            raise ValueError("need 0 <= day_start_h < day_end_h <= 24, got "
                             f"{self.day_start_h}, {self.day_end_h}")
        if not 0 <= self.night_factor <= 1:
            raise ValueError(f"night_factor must lie in [0, 1], got {self.night_factor}")
        weight = self._weighted_mass(self.t_clear_h, np.inf)
        if not weight > 0:
            raise ValueError("the daylight-weighted Gamma density has zero mass")
        object.__setattr__(self, "c", 1.0 / weight)

    def daylight(self, t_h):
        """Daylight factor (1 by day, ``night_factor`` by night) at times ``t_h``."""
        clock = np.mod(self.t0_clock_h + np.asarray(t_h, dtype=float), 24.0)
        day = (clock >= self.day_start_h) & (clock < self.day_end_h)
        return np.where(day, 1.0, self.night_factor)

    def __call__(self, t_h):
        """Intensity ``lambda(t)`` (tickets/h), vectorised over ``t_h``."""
        t = np.asarray(t_h, dtype=float)
        pdf = gamma.pdf(t - self.t_clear_h, self.k, scale=self.theta_h)
        return self.n_expected * self.c * pdf * self.daylight(t)

    def _weighted_mass(self, t0_h: float, t1_h: float) -> float:
        """``int_{t0}^{t1} gamma_pdf(t - t_clear) daylight(t) dt`` exactly (piecewise)."""
        a = max(t0_h, self.t_clear_h)
        b = min(t1_h, self.t_clear_h + gamma.isf(1e-15, self.k, scale=self.theta_h))
        if not b > a:
            return 0.0
        n0 = int(np.floor((a + self.t0_clock_h) / 24.0)) - 1
        n1 = int(np.ceil((b + self.t0_clock_h) / 24.0)) + 1
        days = 24.0 * np.arange(n0, n1 + 1) - self.t0_clock_h
        cuts = np.concatenate([days + self.day_start_h, days + self.day_end_h])
        edges = np.unique(np.concatenate([[a, b], cuts[(cuts > a) & (cuts < b)]]))
        cdf = gamma.cdf(edges - self.t_clear_h, self.k, scale=self.theta_h)
        mids = 0.5 * (edges[1:] + edges[:-1])
        return float(np.sum(np.diff(cdf) * self.daylight(mids)))

    def integral(self, t0_h, t1_h) -> float:
        """Expected number of tickets in ``[t0_h, t1_h]`` (exact)."""
        if not t1_h >= t0_h:
            raise ValueError(f"need t1_h >= t0_h, got {t0_h}, {t1_h}")
        return self.n_expected * self.c * self._weighted_mass(t0_h, t1_h)

    def upper_bound(self) -> float:
        """A valid ``lambda_max`` for thinning (the Gamma density at its mode; needs k >= 1)."""
        if self.k < 1:
            raise ValueError(f"the Gamma density is unbounded for k < 1, got k={self.k}")
        mode = (self.k - 1.0) * self.theta_h
        return float(self.n_expected * self.c * gamma.pdf(mode, self.k, scale=self.theta_h))


def _lam_max(rate, lam_max) -> float:
    lam = rate.upper_bound() if lam_max is None else float(lam_max)
    if not lam >= 0 or not np.isfinite(lam):
        raise ValueError(f"lam_max must be finite and >= 0, got {lam}")
    return lam


def _accept(rng, rate, t, lam):
    lam_t = np.asarray(rate(t), dtype=float)
    if np.any(lam_t > lam * (1 + 1e-9)):
        raise ValueError(f"lam_max={lam} is below the rate (max seen {lam_t.max()})")
    return rng.random(t.shape) * lam < lam_t


def sample_nhpp_thinning(rng: np.random.Generator, rate, t_end_h, lam_max=None) -> np.ndarray:
    """Lewis-Shedler thinning of a homogeneous Poisson process at ``lam_max`` on [0, t_end].

    Args:
        rng: Random generator.
        rate: Vectorised intensity callable (tickets/h), e.g. :class:`DiscoveryRate`.
        t_end_h: Horizon (h, >= 0).
        lam_max: Upper bound of ``rate`` on the horizon; default ``rate.upper_bound()``.

    Returns:
        Sorted event times (h).
    """
    if not t_end_h >= 0:
        raise ValueError(f"t_end_h must be >= 0, got {t_end_h}")
    lam = _lam_max(rate, lam_max)
    n = rng.poisson(lam * t_end_h)
    t = np.sort(rng.uniform(0.0, t_end_h, size=n))
    return t[_accept(rng, rate, t, lam)] if n else t


def sample_arrival_times(rng: np.random.Generator, n, rate, t_end_h, lam_max=None,
                         max_rounds=10_000) -> np.ndarray:
    """Exactly ``n`` i.i.d. times from the density ``rate(t) / int rate`` on [0, t_end].

    This is the NHPP conditioned on ``n`` events, sampled by rejection. Returned sorted.
    """
    n = int(n)
    if n < 0:
        raise ValueError(f"n must be >= 0, got {n}")
    if not t_end_h > 0:
        raise ValueError(f"t_end_h must be > 0, got {t_end_h}")
    lam = _lam_max(rate, lam_max)
    if n == 0:
        return np.empty(0)
    if lam == 0:
        raise ValueError("rate is identically zero; cannot place arrivals")
    out: list[np.ndarray] = []
    got, batch = 0, max(64, 2 * n)
    for _ in range(max_rounds):
        t = rng.uniform(0.0, t_end_h, size=batch)
        acc = t[_accept(rng, rate, t, lam)]
        out.append(acc)
        got += acc.size
        if got >= n:
            return np.sort(np.concatenate(out)[:n])
        rate_acc = max(got, 1) / (batch * len(out))
        batch = int(min(1e7, max(64, 1.2 * (n - got) / rate_acc)))
    raise ValueError("rejection sampling did not finish; is the rate zero on [0, t_end]?")


def clear_time_h(t_h, gust_series_mps, threshold_mps=16.0) -> float:
    """Time the storm clears: the first time after the last exceedance of the threshold.

    Args:
        t_h: Increasing times (h), shape (n_t,).
        gust_series_mps: Gusts (m/s), shape (n_t,) or (n_sites, n_t).
        threshold_mps: Crew stand-down gust (m/s).

    Returns:
        ``t_h[j + 1]`` with ``j`` the last index where any site exceeds the threshold;
        0.0 if it is never exceeded.

    Raises:
        ValueError: If the gust still exceeds the threshold at the last time (extend ``t_h``).
    """
    t = np.asarray(t_h, dtype=float)
    g = np.atleast_2d(np.asarray(gust_series_mps, dtype=float))
    if g.shape[-1] != t.shape[0]:
        raise ValueError(f"gust_series_mps has {g.shape[-1]} times, t_h has {t.shape[0]}")
    above = np.nonzero(np.any(g > threshold_mps, axis=0))[0]
    if above.size == 0:
        return 0.0
    j = int(above[-1])
    if j == t.shape[0] - 1:
        raise ValueError("gust exceeds threshold_mps at the last time; extend t_h")
    return float(t[j + 1])
