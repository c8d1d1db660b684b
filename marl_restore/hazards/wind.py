"""Holland (1980) gradient-wind surrogate, Holland 2008 / Vickery-Wadhera 2008 parameter
relations, and a straight storm track giving site wind time series.

Paper eq. (holland); parameters from ``parameters.md`` section 4.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "GUST_FACTOR",
    "holland_wind_mps",
    "holland_b_h08",
    "vmax_h08_mps",
    "vw08_rm_median_km",
    "vw08_sigma_ln_rm",
    "StormTrack",
    "site_wind_timeseries_mps",
    "peak_site_wind_mps",
]

#: 3-s gust / 1-min sustained wind ratio in hurricanes (NOAA HRD FAQ D4).
GUST_FACTOR = 1.3


def _check_pos(name: str, value) -> None:
    if not np.all(np.asarray(value, dtype=float) > 0):
        raise ValueError(f"{name} must be > 0, got {value}")


def _check_nonneg(name: str, value) -> None:
    if not np.all(np.asarray(value, dtype=float) >= 0):
        raise ValueError(f"{name} must be >= 0, got {value}")


def holland_wind_mps(r_km, dp_hpa, rm_km, b, rho_a=1.15, v_bg_mps=0.0) -> np.ndarray:
    """Holland gradient-wind profile, paper eq. (holland).

    ``V(r) = sqrt((B dp / rho_a) (Rm/r)^B exp(-(Rm/r)^B)) + V_bg`` with ``dp`` in Pa.

    Args:
        r_km: Distance from the storm centre (km, >= 0); ``r = 0`` gives ``V_bg`` (the limit).
        dp_hpa: Central pressure deficit (hPa, >= 0).
        rm_km: Radius of maximum winds (km, > 0).
        b: Holland shape parameter (> 0).
        rho_a: Air density (kg/m^3, > 0).
        v_bg_mps: Background (translation/asymmetry) term added to the profile (m/s).

    Returns:
        Wind speed (m/s), broadcast shape of the inputs.
    """
    r = np.asarray(r_km, dtype=float)
    _check_nonneg("r_km", r)
    _check_nonneg("dp_hpa", dp_hpa)
    _check_pos("rm_km", rm_km)
    _check_pos("b", b)
    _check_pos("rho_a", rho_a)
    dp_pa = 100.0 * np.asarray(dp_hpa, dtype=float)
    with np.errstate(divide="ignore", over="ignore", invalid="ignore"):
        x = (np.asarray(rm_km, dtype=float) / r) ** b
        term = np.where(np.isfinite(x), x * np.exp(-x), 0.0)
    v = np.sqrt(b * dp_pa / rho_a * term)
    return v + np.asarray(v_bg_mps, dtype=float)


def holland_b_h08(dp_hpa, lat_deg, vt_mps, dpc_dt_hpa_per_h=0.0):
    """Holland (2008) surface shape parameter ``B_s``.

    ``B_s = -4.4e-5 dp^2 + 0.01 dp + 0.03 dpc/dt - 0.014 |lat| + 0.15 vt^x + 1``,
    ``x = 0.6 (1 - dp / 215)``.

    Args:
        dp_hpa: Pressure deficit (hPa, >= 0).
        lat_deg: Latitude (degrees).
        vt_mps: Translation speed (m/s, >= 0).
        dpc_dt_hpa_per_h: Rate of change of central pressure (hPa/h).
    """
    _check_nonneg("dp_hpa", dp_hpa)
    _check_nonneg("vt_mps", vt_mps)
    dp = np.asarray(dp_hpa, dtype=float)
    x = 0.6 * (1.0 - dp / 215.0)
    return (-4.4e-5 * dp**2 + 0.01 * dp + 0.03 * np.asarray(dpc_dt_hpa_per_h, dtype=float)
            - 0.014 * np.abs(np.asarray(lat_deg, dtype=float))
            + 0.15 * np.asarray(vt_mps, dtype=float) ** x + 1.0)


def vmax_h08_mps(dp_hpa, b_s, rho_a=1.15):
    """Holland (2008) maximum surface wind ``sqrt(100 B_s dp / (rho_a e))`` (dp in hPa)."""
    _check_nonneg("dp_hpa", dp_hpa)
    _check_pos("b_s", b_s)
    _check_pos("rho_a", rho_a)
    return np.sqrt(100.0 * np.asarray(b_s, dtype=float) * np.asarray(dp_hpa, dtype=float)
                   / (rho_a * np.e))


def vw08_rm_median_km(dp_hpa, lat_deg):
    """Vickery & Wadhera (2008) eq. 11 median ``R_m`` (km): ``exp(3.015 - 6.291e-5 dp^2 + 0.0337 lat)``."""
    _check_nonneg("dp_hpa", dp_hpa)
    dp = np.asarray(dp_hpa, dtype=float)
    return np.exp(3.015 - 6.291e-5 * dp**2 + 0.0337 * np.asarray(lat_deg, dtype=float))


def vw08_sigma_ln_rm(dp_hpa):
    """Vickery & Wadhera (2008) log-standard deviation of ``R_m`` as a function of dp (hPa)."""
    _check_nonneg("dp_hpa", dp_hpa)
    dp = np.asarray(dp_hpa, dtype=float)
    return np.where(dp <= 87.0, 0.448, np.where(dp <= 120.0, 1.137 - 0.00792 * dp, 0.186))


@dataclass(frozen=True)
class StormTrack:
    """Straight storm track at constant speed.

    Attributes:
        x0_km, y0_km: Storm-centre position at ``t = 0`` (km).
        heading_deg: Direction of motion, mathematical convention (0 = +x east, 90 = +y north).
        speed_mps: Translation speed (m/s, >= 0).
    """

    x0_km: float
    y0_km: float
    heading_deg: float
    speed_mps: float

    def __post_init__(self) -> None:
        _check_nonneg("speed_mps", self.speed_mps)

    def unit_heading(self) -> np.ndarray:
        """Unit vector of the direction of motion, shape (2,)."""
        h = np.deg2rad(self.heading_deg)
        return np.array([np.cos(h), np.sin(h)])

    def position_km(self, t_h) -> np.ndarray:
        """Storm-centre position (km) at times ``t_h`` (h); shape ``t_h.shape + (2,)``."""
        t = np.asarray(t_h, dtype=float)
        dist_km = self.speed_mps * 3.6 * t
        return np.array([self.x0_km, self.y0_km]) + dist_km[..., None] * self.unit_heading()


def site_wind_timeseries_mps(xy_km, track: StormTrack, dp_hpa, rm_km, b, t_h,
                             rho_a=1.15, asymmetry=0.5) -> np.ndarray:
    """Sustained wind at each site for each time along the track.

    Holland profile at the site's distance from the centre plus
    ``V_bg = asymmetry * v_t * cos(angle between (centre -> site) and the direction 90 deg
    to the right of motion)``: +asymmetry*v_t right of the track, -asymmetry*v_t left.

    Args:
        xy_km: Site coordinates (km), shape (n_sites, 2).
        track: Storm track.
        dp_hpa, rm_km, b, rho_a: Holland parameters (see :func:`holland_wind_mps`).
        t_h: Times (h), shape (n_t,).
        asymmetry: Fraction of the translation speed added on the right of the track.

    Returns:
        Wind (m/s), shape (n_sites, n_t), clipped at >= 0.
    """
    xy = np.asarray(xy_km, dtype=float).reshape(-1, 2)
    t = np.atleast_1d(np.asarray(t_h, dtype=float))
    _check_nonneg("asymmetry", asymmetry)
    rel = xy[:, None, :] - track.position_km(t)[None, :, :]  # (n_sites, n_t, 2)
    r = np.hypot(rel[..., 0], rel[..., 1])
    hx, hy = track.unit_heading()
    right = np.array([hy, -hx])  # heading rotated by -90 deg
    with np.errstate(invalid="ignore", divide="ignore"):
        cosang = np.where(r > 0, (rel @ right) / r, 0.0)
    v_bg = asymmetry * track.speed_mps * cosang
    return np.maximum(holland_wind_mps(r, dp_hpa, rm_km, b, rho_a, v_bg), 0.0)


def peak_site_wind_mps(xy_km, track: StormTrack, dp_hpa, rm_km, b, t_h,
                       rho_a=1.15, asymmetry=0.5) -> np.ndarray:
    """Peak sustained wind (m/s) over ``t_h`` at each site, shape (n_sites,)."""
    return site_wind_timeseries_mps(xy_km, track, dp_hpa, rm_km, b, t_h,
                                    rho_a=rho_a, asymmetry=asymmetry).max(axis=1)
