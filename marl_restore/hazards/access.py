"""Road impairment (closure probability, closure sampling, reopening), the debris travel
inflation schedule ``rho_t`` and travel time, paper eq. (travel); ``parameters.md`` section 5.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .fragility import lognormal_fragility, union_probability

__all__ = [
    "ROAD_WIND_V50_MPS",
    "ROAD_WIND_BETA",
    "ROAD_CLASSES",
    "CLOSURE_DEPTH_M",
    "CLOSURE_DEPTH_BETA",
    "TREE_CLEAR_MEDIAN_H",
    "TREE_CLEAR_SIGMA_LN",
    "road_closure_probability",
    "sample_road_closures",
    "RhoSchedule",
    "sample_rho_schedule",
    "travel_time_h",
]

#: Gust median (m/s) closing a road by tree fall: open/urban arterial vs forested local (A).
ROAD_WIND_V50_MPS = {"arterial": 55.0, "local": 40.0}
#: Road-class integer codes used by ``road_class`` arrays.
ROAD_CLASSES = ("arterial", "local")
ROAD_WIND_BETA = 0.3
#: Crew closure depth (m) and the dispersion of the flood closure curve around it.
CLOSURE_DEPTH_M = 0.3
CLOSURE_DEPTH_BETA = 0.25
#: Tree-blocked clearance time: lognormal median (h) and log-sd.
TREE_CLEAR_MEDIAN_H = 12.0
TREE_CLEAR_SIGMA_LN = 0.8


def road_closure_probability(gust_mps, depth_m, road_class, wind_scale: float = 1.0) -> np.ndarray:
    """Closure probability ``q_e`` per road segment: union of wind and flood fragility.

    Args:
        gust_mps: Peak 3-s gust at each segment (m/s), shape (n,).
        depth_m: Peak flood depth at each segment (m), shape (n,).
        road_class: Integer class per segment (0 = arterial, 1 = local), shape (n,).
        wind_scale: multiplier on the wind (tree-fall) term only, in [0, 1] (a family's
            ``road_q_scale``); the flood term is physical (closed from 0.3 m, parameters.md section 5).

    Returns:
        ``q_e`` in [0, 1], shape (n,).
    """
    cls = np.asarray(road_class)
    if not np.issubdtype(cls.dtype, np.integer) or np.any((cls < 0) | (cls > 1)):
        raise ValueError(f"road_class must be integers in {{0, 1}}, got {road_class}")
    v50 = np.array([ROAD_WIND_V50_MPS[c] for c in ROAD_CLASSES])[cls]
    if not 0.0 <= wind_scale <= 1.0:
        raise ValueError(f"wind_scale must be in [0, 1], got {wind_scale}")
    p_wind = wind_scale * lognormal_fragility(gust_mps, v50, ROAD_WIND_BETA)
    p_flood = lognormal_fragility(depth_m, CLOSURE_DEPTH_M, CLOSURE_DEPTH_BETA)
    return union_probability(p_wind, p_flood)


def sample_road_closures(rng: np.random.Generator, q_e, depth_m, recession_h=24.0,
                         closure_depth_m=CLOSURE_DEPTH_M, clear_median_h=TREE_CLEAR_MEDIAN_H,
                         clear_sigma_ln=TREE_CLEAR_SIGMA_LN):
    """Sample closed segments and their reopening times.

    A closed segment with ``depth >= closure_depth_m`` is flood-closed: the depth recedes as
    ``depth exp(-t / recession_h)``, so it reopens at ``recession_h ln(depth / closure_depth)``.
    Other closed segments are tree-blocked with lognormal clearance time.

    Args:
        rng: Random generator.
        q_e: Closure probabilities, shape (n,).
        depth_m: Flood depth per segment (m), shape (n,).
        recession_h: e-folding time of flood recession (h, > 0).
        closure_depth_m: Depth below which a road is passable (m, > 0).
        clear_median_h: Median tree-clearance time (h, > 0).
        clear_sigma_ln: Log-sd of tree-clearance time (>= 0).

    Returns:
        ``(closed, reopen_h)``: bool (n,) and float (n,) (0 for open segments).
    """
    q = np.asarray(q_e, dtype=float)
    depth = np.broadcast_to(np.asarray(depth_m, dtype=float), q.shape)
    if not np.all((q >= 0) & (q <= 1)):
        raise ValueError(f"q_e must lie in [0, 1], got {q_e}")
    for name, val in (("recession_h", recession_h), ("closure_depth_m", closure_depth_m),
                      ("clear_median_h", clear_median_h)):
        if not val > 0:
            raise ValueError(f"{name} must be > 0, got {val}")
    if not clear_sigma_ln >= 0:
        raise ValueError(f"clear_sigma_ln must be >= 0, got {clear_sigma_ln}")
    # Draw every stream for every segment so the result is stable under changes of q.
    closed = rng.random(q.shape) < q
    z = rng.standard_normal(q.shape)
    flooded = depth >= closure_depth_m
    with np.errstate(divide="ignore"):
        t_flood = recession_h * np.log(np.maximum(depth, closure_depth_m) / closure_depth_m)
    t_tree = clear_median_h * np.exp(clear_sigma_ln * z)
    reopen = np.where(closed, np.where(flooded, t_flood, t_tree), 0.0)
    return closed, reopen


@dataclass(frozen=True)
class RhoSchedule:
    """Travel-time inflation ``rho_t``: linear from ``rho0`` at t=0 to ``rho_end`` at
    ``t_end_h``, constant afterwards, clipped to ``[rho_lo, rho_hi]``."""

    rho0: float
    rho_end: float = 1.0
    t_end_h: float = 96.0
    rho_lo: float = 1.0
    rho_hi: float = 2.0

    def __post_init__(self) -> None:
        for name in ("rho0", "rho_end", "t_end_h", "rho_lo", "rho_hi"):
            val = getattr(self, name)
            if not val > 0:
                raise ValueError(f"{name} must be > 0, got {val}")
        if not self.rho_lo <= self.rho_hi:
            raise ValueError(f"rho_lo must be <= rho_hi, got {self.rho_lo} > {self.rho_hi}")

    def __call__(self, t_h):
        """``rho_t`` at times ``t_h`` (h); times before 0 use ``rho0``."""
        frac = np.clip(np.asarray(t_h, dtype=float) / self.t_end_h, 0.0, 1.0)
        rho = self.rho0 + (self.rho_end - self.rho0) * frac
        return np.clip(rho, self.rho_lo, self.rho_hi)


def sample_rho_schedule(rng: np.random.Generator, rho0_range=(1.2, 2.0), rho_end=1.0,
                        t_end_h=96.0, rho_lo=1.0, rho_hi=2.0) -> RhoSchedule:
    """Draw ``rho0 ~ U(rho0_range)`` and return the corresponding :class:`RhoSchedule`."""
    lo, hi = rho0_range
    if not 0 < lo <= hi:
        raise ValueError(f"rho0_range must satisfy 0 < lo <= hi, got {rho0_range}")
    return RhoSchedule(float(rng.uniform(lo, hi)), rho_end, t_end_h, rho_lo, rho_hi)


def travel_time_h(distance_km, rho, speed_kmph):
    """Travel time ``rho d / v`` (h), paper eq. (travel); ``inf`` distance gives ``inf``.

    Args:
        distance_km: Open-road shortest-path distance (km, >= 0).
        rho: Inflation factor (> 0).
        speed_kmph: Crew speed on open roads (km/h, > 0).
    """
    d = np.asarray(distance_km, dtype=float)
    if not np.all(d >= 0):
        raise ValueError(f"distance_km must be >= 0, got {distance_km}")
    if not np.all(np.asarray(rho, dtype=float) > 0):
        raise ValueError(f"rho must be > 0, got {rho}")
    if not np.all(np.asarray(speed_kmph, dtype=float) > 0):
        raise ValueError(f"speed_kmph must be > 0, got {speed_kmph}")
    return np.asarray(rho, dtype=float) * d / np.asarray(speed_kmph, dtype=float)
