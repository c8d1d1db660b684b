"""Hand-built scenarios: a given damage set, confirmation times, repair durations and road closures.

For worked examples, tests with hand-computed outcomes, and small cases with a known optimal
dispatch; the storm itself (wind, flood) is absent.
"""

from __future__ import annotations

import numpy as np

from ..grid.components import CLASS_TABLE
from .access import RhoSchedule
from .scenario import DEFAULT_HORIZON_H, DEFAULT_SHIFT_H, HazardParams, Scenario

__all__ = ["handbuilt_scenario"]


def handbuilt_scenario(feeder, damage: dict | None = None, *, confirm: dict | None = None, estimate_h: float = 1.0,
                       horizon_h: float = DEFAULT_HORIZON_H, closures: dict | None = None, load_multiplier=None,
                       rho0: float = 1.0, shift_h: float = DEFAULT_SHIFT_H, family: str = "hurricane",
                       seed: int = 0) -> Scenario:
    """A scenario with exactly the given damage.

    Args:
        feeder: the :class:`~marl_restore.grid.Feeder`.
        damage: ``{component index or name: true repair hours}``.
        confirm: ``{component: confirmation time (h)}``; damage not listed is known at t=0.
        estimate_h: the class repair estimate crews see (the same for every class).
        horizon_h: length of the load profile.
        closures: ``{road segment: (close_h, reopen_h)}``.
        load_multiplier: hourly load profile (default all ones).
        rho0: travel-time inflation (constant: it eases to 1 only after ``RhoSchedule``'s end).
        shift_h: recorded with the scenario (repair durations are taken as given).
        family, seed: labels recorded with the scenario.
    """
    comps = feeder.components
    idx = {nm: i for i, nm in enumerate(comps.names)}
    n = comps.n

    def index(c) -> int:
        if isinstance(c, str):
            if c not in idx:
                raise KeyError(f"unknown component {c!r} of feeder {feeder.name!r}")
            return idx[c]
        return int(c)

    damaged = np.zeros(n, bool)
    rep = np.full(n, np.nan)
    conf = np.full(n, np.inf)
    for c, r in (damage or {}).items():
        c = index(c)
        damaged[c], rep[c], conf[c] = True, float(r), 0.0
    for c, t in (confirm or {}).items():
        conf[index(c)] = float(t)
    ne = feeder.roads.n_edges
    closed = np.zeros(ne, bool)
    close_h = np.zeros(ne)
    reopen_h = np.zeros(ne)
    for e, (t0, t1) in (closures or {}).items():
        closed[e], close_h[e], reopen_h[e] = True, t0, t1
    if load_multiplier is None:
        load_multiplier = np.ones(int(np.ceil(horizon_h)) + 1)
    est = np.full(len(CLASS_TABLE), float(estimate_h))
    return Scenario(feeder.name, family, seed, HazardParams(), np.zeros(n), np.zeros(n), damaged.astype(float),
                    damaged, conf, rep, est, closed, close_h, reopen_h, RhoSchedule(rho0=rho0),
                    np.asarray(load_multiplier, float), 0.0, shift_h, horizon_h)
