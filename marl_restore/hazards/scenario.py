"""Seeded storm scenarios: everything exogenous that a restoration episode faces.

``sample_scenario(feeder, family, seed)`` follows the five steps of the paper's section II-E:

1. site winds from the Holland profile along a straight track (peak over the track) and/or
   flood depths (baseline channel + GP perturbation);
2. class fragilities map them to damage probabilities, combined across hazards by the union rule;
3. a Gaussian copula draws correlated damage (``D`` = all damaged components);
4. a share of the damage is known at t=0 (SCADA, AMI, lockouts); the rest is confirmed at
   times of a non-homogeneous Poisson process with a daylight factor and a post-eye surge;
5. road segments close with probability ``q_e`` and reopen later; travel is inflated by
   ``rho_t``; true repair durations are drawn per component (truncated to the shift length),
   while agents see only the class estimate.

Time ``t_h = 0`` is when the storm has passed (gusts below 16 m/s everywhere): restoration
starts then. All randomness comes from one :class:`numpy.random.SeedSequence` built from
``(seed, family, feeder name)`` and spawned into one child generator per step, so the same
triple always gives the same scenario, and every policy faces the same storm.
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field, fields

import numpy as np

from ..grid.components import CLASS_TABLE
from ..grid.loader import load_feeder
from .access import RhoSchedule, road_closure_probability, sample_road_closures
from .copula import sample_correlated_bernoulli
from .discovery import DiscoveryRate, clear_time_h, sample_arrival_times
from .families import CATEGORY_DP_HPA, FAMILIES, family_spec
from .flood import FloodBaseline, sample_gp_m
from .fragility import lognormal_fragility, union_probability
from .repair import sample_repair_times_h, truncated_lognormal_mean_h
from .wind import GUST_FACTOR, StormTrack, holland_b_h08, site_wind_timeseries_mps, vw08_rm_median_km, vw08_sigma_ln_rm

__all__ = ["HazardParams", "Scenario", "sample_scenario", "P_ENV_HPA", "WIND_TIMES_H", "DEFAULT_HORIZON_H",
           "DEFAULT_SHIFT_H"]

P_ENV_HPA = 1013.0
#: storm times (h, relative to the closest approach) at which site winds are evaluated
WIND_TIMES_H = np.arange(-24.0, 48.0 + 1e-9, 0.5)


@dataclass(frozen=True)
class HazardParams:
    """The drawn hazard parameters of a scenario (enough to redraw its fields on a map)."""

    category: int = 0
    dp_hpa: float = 0.0
    rm_km: float = 0.0
    b: float = 0.0
    lat_deg: float = 0.0
    track: StormTrack | None = None
    land_factor: float = 1.0
    t_clear_storm_h: float = 0.0
    flood: FloodBaseline | None = None
    flood_sigma_m: float = 0.0
    flood_ell_km: float = 0.0
    copula_ell_km: float = 0.0

    def peak_gust_mps(self, xy_km: np.ndarray) -> np.ndarray:
        """Peak 3-s gust at ``xy_km`` over the track (0 for a family without wind)."""
        xy_km = np.atleast_2d(xy_km)
        if self.track is None:
            return np.zeros(len(xy_km))
        v = site_wind_timeseries_mps(xy_km, self.track, self.dp_hpa, self.rm_km, self.b, WIND_TIMES_H)
        return GUST_FACTOR * self.land_factor * v.max(axis=1)

    freeboard_m: float = 0.0

    def baseline_depth_m(self, xy_km: np.ndarray) -> np.ndarray:
        """Baseline water depth above grade (the mean field, clipped at 0 where dry)."""
        xy_km = np.atleast_2d(xy_km)
        if self.flood is None:
            return np.zeros(len(xy_km))
        return np.maximum(0.0, self.flood.depth_m(xy_km) - self.freeboard_m)


#: the default episode horizon (7 days) and shift length (the paper's 12 h): the one source of both
DEFAULT_HORIZON_H = 168.0
DEFAULT_SHIFT_H = 12.0


def _frozen(a) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a


@dataclass(frozen=True, eq=False)
class Scenario:
    """An immutable storm scenario for one feeder (arrays are read-only).

    Per component (feeder component order): ``gust_mps``, ``depth_m``, ``p_damage``,
    ``damaged``, ``confirm_h`` (0 for the initial set ``D_0``, inf for intact ones), ``repair_h``
    (true on-site duration, hidden from agents; nan for intact ones). Per class:
    ``repair_estimate_h`` (what agents see). Per road segment: ``road_closed``, ``road_close_h``,
    ``road_reopen_h`` (inf = stays closed within the horizon; 0/0 for open segments).
    ``rho`` is the travel inflation schedule and ``load_multiplier`` the hourly load profile
    (unserved kW at hour ``k`` counts as ``kw * load_multiplier[k]``).
    """

    feeder_name: str
    family: str
    seed: int
    hazard: HazardParams
    gust_mps: np.ndarray
    depth_m: np.ndarray
    p_damage: np.ndarray
    damaged: np.ndarray
    confirm_h: np.ndarray
    repair_h: np.ndarray
    repair_estimate_h: np.ndarray
    road_closed: np.ndarray
    road_close_h: np.ndarray
    road_reopen_h: np.ndarray
    rho: RhoSchedule
    load_multiplier: np.ndarray
    clock_h0: float
    shift_h: float
    horizon_h: float
    _arrays: tuple[str, ...] = field(default=(), repr=False)

    def __post_init__(self):
        names = []
        for f in fields(self):
            v = getattr(self, f.name)
            if isinstance(v, np.ndarray):
                object.__setattr__(self, f.name, _frozen(v))
                names.append(f.name)
        object.__setattr__(self, "_arrays", tuple(names))

    # ------------------------------------------------------------------ derived views
    @property
    def n_damaged(self) -> int:
        return int(self.damaged.sum())

    @property
    def damaged_indices(self) -> np.ndarray:
        return np.flatnonzero(self.damaged)

    @property
    def initial_known(self) -> np.ndarray:
        """Indices of ``D_0``: damage known at t=0."""
        return np.flatnonzero(self.damaged & (self.confirm_h <= 0.0))

    def tickets(self) -> list[tuple[float, int]]:
        """Later confirmations ``(t_h, component)`` sorted by time (excludes ``D_0``)."""
        idx = np.flatnonzero(self.damaged & (self.confirm_h > 0.0))
        order = np.lexsort((idx, self.confirm_h[idx]))
        return [(float(self.confirm_h[idx[k]]), int(idx[k])) for k in order]

    def load_multiplier_at(self, t_h: float) -> float:
        k = min(int(np.floor(max(t_h, 0.0))), len(self.load_multiplier) - 1)
        return float(self.load_multiplier[k])

    def __eq__(self, other) -> bool:
        if not isinstance(other, Scenario):
            return NotImplemented
        for f in fields(self):
            a, b = getattr(self, f.name), getattr(other, f.name)
            if isinstance(a, np.ndarray):
                if not np.array_equal(a, b, equal_nan=a.dtype.kind == "f"):
                    return False
            elif a != b:
                return False
        return True

    def __hash__(self):
        return hash((self.feeder_name, self.family, self.seed))

    def fingerprint(self) -> str:
        """A short digest of every field, for checking that two runs saw the same storm."""
        h = hashlib.sha256()
        for f in fields(self):
            v = getattr(self, f.name)
            h.update(v.tobytes() if isinstance(v, np.ndarray) else repr(v).encode())
        return h.hexdigest()[:16]


def _seed_sequence(feeder_name: str, family: str, seed: int) -> np.random.SeedSequence:
    fam = list(FAMILIES).index(family)
    name_code = int.from_bytes(hashlib.sha256(feeder_name.encode()).digest()[:4], "little")
    return np.random.SeedSequence([int(seed), fam, name_code])


def _load_profile(rng: np.random.Generator, clock_h0: float, horizon_h: float) -> np.ndarray:
    """Hourly residential-commercial shape: evening peak 1.0, night trough ~0.65, scaled 0.85-1.0."""
    hours = np.arange(int(np.ceil(horizon_h)) + 1, dtype=float)
    clock = (clock_h0 + hours + 0.5) % 24.0
    shape = 0.825 + 0.175 * np.cos(2 * np.pi * (clock - 18.0) / 24.0)
    return rng.uniform(0.85, 1.0) * shape


def sample_scenario(feeder, family: str, seed: int, *, horizon_h: float = DEFAULT_HORIZON_H,
                    shift_h: float = DEFAULT_SHIFT_H, known_share: float = 0.3) -> Scenario:
    """Sample the scenario ``(feeder, family, seed)``; see the module docstring.

    Args:
        feeder: a :class:`~marl_restore.grid.Feeder` (or a built-in name).
        family: ``hurricane``, ``flood``, ``combined`` or ``shifted``.
        seed: a non-negative integer (see :func:`~marl_restore.hazards.split_seeds`).
        horizon_h: confirmations and the load profile cover ``[0, horizon_h]``.
        shift_h: repair durations are truncated to this length.
        known_share: share of the damage known at t=0 (parameters.md section 6).
    """
    feeder = load_feeder(feeder)
    spec = family_spec(family)
    if int(seed) != seed or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    for name, val in (("horizon_h", horizon_h), ("shift_h", shift_h)):
        if not val > 0:
            raise ValueError(f"{name} must be positive, got {val!r}")
    if not 0.0 <= known_share <= 1.0:
        raise ValueError(f"known_share must be in [0, 1], got {known_share!r}")

    rng_storm, rng_flood, rng_copula, rng_roads, rng_disc, rng_repair, rng_rho, rng_load = (
        np.random.default_rng(s) for s in _seed_sequence(feeder.name, family, int(seed)).spawn(8))
    comps, roads = feeder.components, feeder.roads
    n_c = comps.n
    sites = np.vstack([comps.xy_km, roads.midpoints_km])
    pts = np.vstack([feeder.bus_xy_km, comps.xy_km])
    lo, hi = pts.min(0), pts.max(0)
    centre = 0.5 * (lo + hi)

    # 1. hazard fields --------------------------------------------------------------
    hz: dict = {}
    gust = np.zeros(len(sites))
    if spec.wind:
        cat = int(rng_storm.choice(spec.categories))
        dp = float(rng_storm.uniform(*CATEGORY_DP_HPA[cat]))
        lat = float(rng_storm.uniform(25.0, 32.0))
        vt = float(rng_storm.uniform(*spec.speed_mps))
        b = float(holland_b_h08(dp, lat, vt))
        rm = float(vw08_rm_median_km(dp, lat) * np.exp(np.clip(rng_storm.normal(), -1.645, 1.645)
                                                          * vw08_sigma_ln_rm(dp)))
        heading = float(rng_storm.uniform(45.0, 135.0))
        offset = float(rng_storm.uniform(*spec.offset_rm)) * rm * (1.0 if rng_storm.random() < 0.5 else -1.0)
        h = np.deg2rad(heading)
        perp = np.array([np.sin(h), -np.cos(h)])  # to the right of motion
        p0 = centre + offset * perp
        track = StormTrack(float(p0[0]), float(p0[1]), heading, vt)
        v = site_wind_timeseries_mps(sites, track, dp, rm, b, WIND_TIMES_H)
        g_series = GUST_FACTOR * spec.land_factor * v
        gust = g_series.max(axis=1)
        try:
            t_clear = float(clear_time_h(WIND_TIMES_H, g_series))
        except ValueError:  # slow storms: gusts still above 16 m/s at the end of the window
            t_clear = float(WIND_TIMES_H[-1])
        hz.update(category=cat, dp_hpa=dp, rm_km=rm, b=b, lat_deg=lat, track=track, land_factor=spec.land_factor,
                  t_clear_storm_h=t_clear)
    depth = np.zeros(len(sites))
    if spec.flood:
        c = lo + rng_flood.uniform(0.25, 0.75, size=2) * (hi - lo)
        base = FloodBaseline(float(c[0]), float(c[1]), float(rng_flood.uniform(0.0, 180.0)),
                             float(rng_flood.uniform(*spec.flood_peak_m)), float(rng_flood.uniform(*spec.flood_width_km)))
        sigma, ell = float(rng_flood.uniform(*spec.flood_sigma_m)), float(rng_flood.uniform(*spec.flood_ell_km))
        # eq. (flooddepth): D = D_bar + eps. D_bar is the water level above grade, negative (dry freeboard)
        # away from the channel, so the GP perturbation floods low spots near it rather than everywhere.
        d_bar = base.depth_m(sites) - spec.freeboard_m
        depth = np.maximum(0.0, d_bar + sample_gp_m(rng_flood, sites, sigma, ell))
        hz.update(flood=base, flood_sigma_m=sigma, flood_ell_km=ell, freeboard_m=spec.freeboard_m)

    # 2-3. fragility, union rule, copula ---------------------------------------------
    par = comps.params()
    p_w = lognormal_fragility(gust[:n_c], par["wind_v50_mps"], par["wind_beta"])
    p_f = lognormal_fragility(depth[:n_c], par["flood_d50_m"], par["flood_beta"])
    p = union_probability(p_w, p_f)
    ell_c = float(rng_copula.uniform(*spec.copula_ell_km))
    hz["copula_ell_km"] = ell_c
    damaged = np.asarray(sample_correlated_bernoulli(rng_copula, p, comps.xy_km, ell_c), bool)

    # 4. discovery ---------------------------------------------------------------------
    clock_h0 = float(rng_disc.uniform(0.0, 24.0))
    known0 = damaged & (rng_disc.random(n_c) < known_share)
    rest = np.flatnonzero(damaged & ~known0)
    confirm = np.full(n_c, np.inf)
    confirm[known0] = 0.0
    if len(rest):
        rate = DiscoveryRate(n_expected=float(len(rest)), t_clear_h=0.0, theta_h=spec.discovery_theta_h,
                             t0_clock_h=clock_h0)
        times = np.sort(sample_arrival_times(rng_disc, len(rest), rate, horizon_h))
        confirm[rng_disc.permutation(rest)] = np.maximum(times, 1e-3)

    # 5. repairs, roads, rho, load --------------------------------------------------------
    tau = sample_repair_times_h(rng_repair, par["repair_mu"], par["repair_sigma"], shift_h)
    repair = np.where(damaged, tau, np.nan)
    estimate = np.array([truncated_lognormal_mean_h(c.repair_mu, c.repair_sigma, shift_h) for c in CLASS_TABLE])
    q = road_closure_probability(gust[n_c:], depth[n_c:], roads.road_class, wind_scale=spec.road_q_scale)
    closed, reopen = sample_road_closures(rng_roads, q, depth[n_c:], recession_h=float(rng_roads.uniform(*spec.recession_h)))
    closed = np.asarray(closed, bool)
    rising = closed & (depth[n_c:] >= 0.3) & (rng_roads.random(len(q)) < 0.5)
    close_h = np.where(rising, rng_roads.uniform(0.0, 6.0, len(q)), 0.0)
    reopen = np.where(closed, np.asarray(reopen, float) + close_h, 0.0)
    reopen = np.where(reopen > horizon_h, np.inf, reopen)
    rho = RhoSchedule(rho0=float(rng_rho.uniform(*spec.rho0)), t_end_h=float(rng_rho.uniform(*spec.rho_end_h)))
    load = _load_profile(rng_load, clock_h0, horizon_h)

    return Scenario(feeder.name, family, int(seed), HazardParams(**hz), gust[:n_c], depth[:n_c], p, damaged,
                    confirm, repair, estimate, closed, np.where(closed, close_h, 0.0), reopen, rho, load, clock_h0,
                    float(shift_h), float(horizon_h))

