"""Damageable components and their class table (fragility and repair-time priors).

Each component sits on one branch (or at one load bus, for service transformers) and has a
class. The class table is data: wind and flood lognormal fragility parameters and the
lognormal on-site repair-time prior, each with its source (see
``../shared/reference/parameters.md``; S = in the cited source, S2 = derived from it,
A = assumed).

Components of a feeder, in a fixed order that is the action layout of the simulator:

* ``pole``: one pole/span per ``pole_spacing_m`` of published overhead line length, placed
  evenly along the line;
* ``underground``: one section per underground line (cables are recognised by their shunt
  capacitance);
* ``substation_transformer`` / ``transformer_pad`` / ``transformer_pole``: the feeder's
  transformers and one service transformer per load bus (pole-mounted on overhead laterals,
  pad-mounted on underground ones);
* ``regulator``: one per regulator bank;
* ``switch``: every switch (sectionalizing and tie).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["ComponentClass", "CLASS_TABLE", "CLASS_NAMES", "Components", "build_components"]


@dataclass(frozen=True)
class ComponentClass:
    """Fragility and repair prior of one component class.

    Fragility: ``P(damage | x) = Phi(ln(x / x50) / beta)``; ``wind_v50_mps = inf`` means immune.
    Repair prior: ``ln(tau_h) ~ N(repair_mu, repair_sigma**2)`` with ``repair_mu = ln(median_h)``.
    """

    name: str
    wind_v50_mps: float
    wind_beta: float
    flood_d50_m: float
    flood_beta: float
    repair_median_h: float
    repair_sigma: float

    @property
    def repair_mu(self) -> float:
        return math.log(self.repair_median_h)

    @property
    def repair_mean_h(self) -> float:
        return math.exp(self.repair_mu + 0.5 * self.repair_sigma ** 2)


INF = math.inf
CLASS_TABLE: tuple[ComponentClass, ...] = (
    # Wood pole with its span. Wind 60/0.20 gust: the "pole default" of parameters.md (A),
    # between Salman et al. 2015 (40-60 y curves, S2) and the HAZUS-style TCRA curve 58.2/0.121 (S).
    # Flood 3.0/0.5: practically flood-robust, fails only by scour (A).
    # Repair 8.5 h median, sigma 0.35: pyincore Amini pole recovery, moment-matched (S2).
    ComponentClass("pole", 60.0, 0.20, 3.0, 0.50, 8.5, 0.35),
    # Underground cable section: wind immune (buried, A); vault/riser gear 0.3/0.5 (A);
    # repair 10 h, sigma 0.6: fault locating plus splice (A).
    ComponentClass("underground", INF, 1.0, 0.3, 0.50, 10.0, 0.60),
    # Pole-mounted service transformer: independent 65/0.20 on top of its pole (A);
    # flood 3.0/0.5 like its pole (A); repair 4 h, sigma 0.4: one bucket-truck swap (A).
    ComponentClass("transformer_pole", 65.0, 0.20, 3.0, 0.50, 4.0, 0.40),
    # Pad-mounted transformer: wind 76.4/0.132 (HAZUS substation k3 proxy, S); flood 0.5/0.40 (A,
    # bushings within ~0.5 m of the pad; ERAD 0.6/0.35); repair 6 h, sigma 0.5 (A).
    ComponentClass("transformer_pad", 76.4, 0.132, 0.5, 0.40, 6.0, 0.50),
    # Substation transformer: HAZUS "severe" k3 76.4/0.132 (S, Watson 2018 via temoatools);
    # flood D50 1.22 m (HAZUS flood Table 7.9, S), beta 0.30 (A);
    # repair 48 h, sigma 0.6: mobile substation hook-up (A); truncated to the shift as all repairs.
    ComponentClass("substation_transformer", 76.4, 0.132, 1.22, 0.30, 48.0, 0.60),
    # Voltage regulator (pole- or pad-mounted bank): wind like a pad transformer 76.4/0.132 (A);
    # flood 0.5/0.40 (A); repair 8 h, sigma 0.5: heavier unit plus bypass switching (A).
    ComponentClass("regulator", 76.4, 0.132, 0.5, 0.40, 8.0, 0.50),
    # Pole-top switch / recloser: wind like its pole 60/0.20 (A); pole-top gear is flood immune,
    # pad-mounted switchgear 0.5/0.35 (ERAD, A), here 3.0/0.5 for pole-top;
    # repair 3 h, sigma 0.4: device swap (A).
    ComponentClass("switch", 60.0, 0.20, 3.0, 0.50, 3.0, 0.40),
)
CLASS_NAMES: tuple[str, ...] = tuple(c.name for c in CLASS_TABLE)
CLASS_INDEX = {c.name: i for i, c in enumerate(CLASS_TABLE)}


@dataclass(frozen=True, eq=False)
class Components:
    """Struct-of-arrays view of a feeder's damageable components.

    Attributes:
        names: component names (``pole:L1:2``, ``xfmr:S47``, ``switch:Sw1`` ...).
        cls: class index into :data:`CLASS_TABLE`, shape (n,).
        xy_km: location, shape (n, 2).
        branch: index of the branch the component sits on, or -1 for service transformers.
        bus: for service transformers the load bus index, else the branch's to-bus index.
        road_node: nearest road node index (filled by the road graph).
    """

    names: tuple[str, ...]
    cls: np.ndarray
    xy_km: np.ndarray
    branch: np.ndarray
    bus: np.ndarray

    @property
    def n(self) -> int:
        return len(self.names)

    def class_of(self, i: int) -> ComponentClass:
        return CLASS_TABLE[int(self.cls[i])]

    def params(self) -> dict[str, np.ndarray]:
        """Per-component class parameters as arrays (wind_v50_mps, wind_beta, ...)."""
        keys = ("wind_v50_mps", "wind_beta", "flood_d50_m", "flood_beta", "repair_mu", "repair_sigma",
                "repair_mean_h")
        return {k: np.array([getattr(CLASS_TABLE[c], k) for c in self.cls], dtype=float) for k in keys}

    def count_by_class(self, mask: np.ndarray | None = None) -> dict[str, int]:
        sel = self.cls if mask is None else self.cls[np.asarray(mask, dtype=bool)]
        return {name: int(np.sum(sel == i)) for i, name in enumerate(CLASS_NAMES)}


def build_components(feeder) -> Components:
    """Derive the components of ``feeder`` deterministically (see the module docstring)."""
    names, cls, xy, branch, bus = [], [], [], [], []
    bxy = feeder.bus_xy_km
    spacing_km = feeder.settings.pole_spacing_m / 1000.0

    def add(name, c, p, br, b):
        names.append(name)
        cls.append(CLASS_INDEX[c])
        xy.append(p)
        branch.append(br)
        bus.append(b)

    for k, br in enumerate(feeder.branches):
        i, j = feeder.bus_index[br.from_bus], feeder.bus_index[br.to_bus]
        a, b = bxy[i], bxy[j]
        if br.kind == "line" and not br.underground:
            n = max(1, int(round(br.length_km / spacing_km)))
            for m in range(n):
                f = (m + 0.5) / n
                add(f"pole:{br.name}:{m + 1}", "pole", a + f * (b - a), k, j)
    for k, br in enumerate(feeder.branches):
        i, j = feeder.bus_index[br.from_bus], feeder.bus_index[br.to_bus]
        mid = 0.5 * (bxy[i] + bxy[j])
        if br.kind == "line" and br.underground:
            add(f"ug:{br.name}", "underground", mid, k, j)
        elif br.kind == "transformer":
            kv1 = feeder.buses[i].kv_ll
            add(f"xfmr:{br.name}", "substation_transformer" if kv1 > 30.0 else "transformer_pad", mid, k, j)
    # one service transformer per load bus, except buses already fed by a feeder transformer
    fed_by_xfmr = {br.to_bus for br in feeder.branches if br.kind == "transformer"}
    incoming_ug = {br.to_bus for br in feeder.branches if br.kind == "line" and br.underground}
    seen = set()
    for ld in feeder.loads:
        if ld.bus in seen or ld.bus in fed_by_xfmr or ld.kw <= 0:
            continue
        seen.add(ld.bus)
        j = feeder.bus_index[ld.bus]
        offset = np.array([0.03, 0.03])  # service drop beside the bus
        add(f"xfmr:{ld.bus}", "transformer_pad" if ld.bus in incoming_ug else "transformer_pole",
            bxy[j] + offset, -1, j)
    for k, br in enumerate(feeder.branches):
        i, j = feeder.bus_index[br.from_bus], feeder.bus_index[br.to_bus]
        mid = 0.5 * (bxy[i] + bxy[j])
        if br.kind == "regulator":
            add(f"reg:{br.name}", "regulator", mid, k, j)
    for k, br in enumerate(feeder.branches):
        i, j = feeder.bus_index[br.from_bus], feeder.bus_index[br.to_bus]
        if br.kind == "switch":
            add(f"switch:{br.name}", "switch", 0.5 * (bxy[i] + bxy[j]), k, j)
    return Components(tuple(names), np.array(cls, dtype=np.int64), np.array(xy, dtype=float).reshape(-1, 2),
                      np.array(branch, dtype=np.int64), np.array(bus, dtype=np.int64))
