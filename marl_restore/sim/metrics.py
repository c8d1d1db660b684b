"""Episode accounting: ENS integrated exactly between events, critical-load times, travel, idle.

ENS between two events is ``unserved_kw * integral(load_multiplier)`` with the hourly
piecewise-constant load profile of the scenario, so it is exact for the event-driven model.
Critical t95 is the 95th percentile (linear interpolation, ``numpy.percentile``) over critical
loads that were out at some point of the time from the start of their first outage to their
first restoration; a load still out at the end counts until the end of the episode.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

__all__ = ["Accrual", "EpisodeMetrics", "hourly_integral", "critical_t95_min"]


def hourly_integral(mult: np.ndarray, cum: np.ndarray, t0: float, t1: float) -> float:
    """Exact integral over [t0, t1] of an hourly piecewise-constant profile ``mult``.

    ``cum`` is ``r_[0, cumsum(mult)]``. The last hour's value holds beyond the end of the
    profile (e.g. for a simulator horizon longer than the scenario's).
    """
    def c(t):
        t = max(t, 0.0)
        k = min(int(np.floor(t)), len(mult) - 1)
        return cum[k] + (t - k) * mult[k]

    return c(t1) - c(t0)


def critical_t95_min(durations_h) -> float:
    """95th percentile (linear interpolation) of critical-load outage durations, in minutes; 0 if none."""
    d = np.asarray(durations_h, float)
    return float(np.percentile(d, 95) * 60.0) if len(d) else 0.0


@dataclass
class Accrual:
    """What accrued between two decision points (the ingredients of the team reward)."""

    ens_mwh: float = 0.0
    travel_km: float = 0.0
    idle_h: float = 0.0
    violations: int = 0
    crit_restored: int = 0
    crit_out_h: float = 0.0  # critical load-hours without supply (count of critical loads out x hours)
    dt_h: float = 0.0

    def add(self, other: "Accrual") -> None:
        for k in ("ens_mwh", "travel_km", "idle_h", "violations", "crit_restored", "crit_out_h", "dt_h"):
            setattr(self, k, getattr(self, k) + getattr(other, k))


@dataclass
class EpisodeMetrics:
    feeder: object
    scenario: object
    n_crews: int
    ens_mwh: float = 0.0
    travel_km: float = 0.0
    idle_h: float = 0.0
    crit_out_h: float = 0.0
    decisions: int = 0
    events: int = 0
    violations: int = 0
    reroutes: int = 0
    switch_ops: int = 0
    patrols: int = 0
    refuses: int = 0
    joins: int = 0
    clearings: int = 0
    found: dict = field(default_factory=dict)  # damage found other than by tickets: {"patrol": n, "trip": n}
    decision_times: set = field(default_factory=set)
    repairs: list = field(default_factory=list)

    def __post_init__(self):
        self.crew_travel_km = np.zeros(self.n_crews)
        self.shifts = [[] for _ in range(self.n_crews)]
        self.breaks = [[] for _ in range(self.n_crews)]
        m = np.asarray(self.scenario.load_multiplier, float)
        self._mult = m
        self._cum = np.r_[0.0, np.cumsum(m)]
        topo = self.feeder.topology
        self._crit = np.flatnonzero(topo.load_critical)
        self.crit_out_since = np.full(len(self._crit), np.nan)
        self.crit_restored_at = np.full(len(self._crit), np.nan)
        self._new_restored = 0
        self.t_end_h = 0.0

    def critical_out(self, load_served: np.ndarray) -> int:
        """Number of critical loads without supply under the mask ``load_served`` (one flag per load)."""
        return int(len(self._crit) - np.count_nonzero(np.asarray(load_served, bool)[self._crit]))

    def load_integral(self, t0: float, t1: float) -> float:
        return hourly_integral(self._mult, self._cum, t0, t1)

    def observe_state(self, t_h: float, load_served: np.ndarray) -> None:
        served = np.asarray(load_served, bool)[self._crit]
        first_out = np.isnan(self.crit_out_since) & ~served
        self.crit_out_since[first_out] = t_h
        restored = ~np.isnan(self.crit_out_since) & np.isnan(self.crit_restored_at) & served
        self.crit_restored_at[restored] = t_h
        self._new_restored += int(restored.sum())
        self.t_end_h = t_h

    def pop_new_crit_restored(self) -> int:
        n, self._new_restored = self._new_restored, 0
        return n

    def critical_times_h(self) -> np.ndarray:
        out = ~np.isnan(self.crit_out_since)
        end = np.where(np.isnan(self.crit_restored_at), self.t_end_h, self.crit_restored_at)
        return (end - self.crit_out_since)[out]

    @property
    def crit_t95_min(self) -> float:
        return critical_t95_min(self.critical_times_h())

    @property
    def replans(self) -> int:
        return len(self.decision_times)

    def summary(self) -> dict:
        """The deterministic episode metrics (policy timings are the episode runner's)."""
        return {
            "ens_mwh": float(self.ens_mwh),
            "crit_t95_min": self.crit_t95_min,
            "crit_out_h": float(self.crit_out_h),
            "travel_km": float(self.travel_km),
            "idle_h": float(self.idle_h),
            "decisions": self.decisions,
            "events": self.events,
            "replans": self.replans,
            "violations": self.violations,
            "reroutes": self.reroutes,
            "switch_ops": self.switch_ops,
            "patrols": self.patrols,
            "refuses": self.refuses,
            "joins": self.joins,
            "clearings": self.clearings,
            "repairs": len(self.repairs),
            "hours": self.t_end_h,
        }
