"""Feeders: buses, branches, loads, capacitors, protection, depots, and the derived views.

A :class:`Feeder` is an immutable record built by :func:`~marl_restore.grid.loader.load_feeder`
(which also documents the balanced positive-sequence equivalent). Components, the road graph and
the protection topology are derived from it deterministically, on first use.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from typing import Iterable

import networkx as nx
import numpy as np

from .components import build_components
from .roads import build_road_graph
from .topology import Topology

__all__ = ["Bus", "Branch", "Load", "Capacitor", "ProtectiveDevice", "Depot", "FeederSettings", "Feeder",
           "S_BASE_KVA", "BRANCH_KINDS", "PROTECTION_KINDS", "PROTECTION_SCHEMES"]

BRANCH_KINDS = ("line", "switch", "transformer", "regulator")
PROTECTION_KINDS = ("breaker", "recloser", "fuse", "switch")
#: which devices of protection.csv a feeder keeps: the published ones, or those plus the added sectionalizing
PROTECTION_SCHEMES = ("published", "sectionalizing")
S_BASE_KVA = 1000.0


@dataclass(frozen=True)
class Bus:
    name: str
    x_km: float
    y_km: float
    kv_ll: float
    n_phases: int
    is_source: bool = False


@dataclass(frozen=True)
class Branch:
    """One edge of the feeder graph (a line, switch, transformer or regulator bank)."""

    name: str
    kind: str
    from_bus: str
    to_bus: str
    n_phases: int
    normally_open: bool = False
    length_km: float = 0.0
    underground: bool = False
    r_pu: float = 0.0
    x_pu: float = 0.0
    rating_kva: float = math.inf
    tap_pu: float = 1.0
    elements: tuple[str, ...] = ()


@dataclass(frozen=True)
class Load:
    name: str
    bus: str
    kw: float
    kvar: float
    customers: int
    critical: bool = False
    facility: str = ""


@dataclass(frozen=True)
class Capacitor:
    name: str
    bus: str
    kvar: float


@dataclass(frozen=True)
class ProtectiveDevice:
    """A device on a branch: a protective device (``breaker``, ``recloser``, ``fuse``) or a
    load-break ``switch`` (a disconnect a crew operates; ``remote`` ones by SCADA).

    ``scheme`` is ``published`` (in the published feeder) or ``sectionalizing`` (added, an
    assumption recorded in the feeder's ``SOURCE.md``); ``load_feeder(..., protection="published")``
    keeps only the former.
    """

    name: str
    branch: str
    kind: str
    remote: bool = False
    scheme: str = "published"
    normally_open: bool = False


@dataclass(frozen=True)
class Depot:
    name: str
    x_km: float
    y_km: float


@dataclass(frozen=True)
class FeederSettings:
    """Per-feeder assumptions read from ``settings.csv`` (defaults in brackets).

    Attributes:
        territory_across_km: the schematic coordinates are scaled so the feeder spans this
            many km along its longer side [6 for ieee13, 10 for ieee123; 0 (the default) derives
            it from the total line length, see :func:`~marl_restore.grid.loader.default_territory_km`].
        pole_spacing_m: one pole/span component per this much overhead length [75].
        customers_per_kw: customers per kW of load where loads.csv gives none [0.25].
        line_ampacity_a: line rating where lines.csv gives no ``ampacity_a`` [400].
        road_spacing_km: block size of the road grid; 0 means ``territory_across_km / 10`` [0].
        protection: which devices of ``protection.csv`` to keep: ``sectionalizing`` (all: the
            published ones plus the added reclosers and load-break switches) or ``published``.
        source_v_pu: voltage magnitude held at the source bus, pu (an imported circuit's Vsource
            ``pu``) [1.0]; ``PowerFlowLimits.source_v_pu`` overrides it when set.
        loss_sweeps: add DistFlow's loss terms to LinDistFlow by this many fixed-point sweeps
            (0: plain, lossless LinDistFlow) [0]. For heavily loaded feeders (IEEE 8500 loses 10 %
            of its power in its lines), where the lossless voltages are too high.
    """

    name: str
    territory_across_km: float = 0.0
    pole_spacing_m: float = 75.0
    customers_per_kw: float = 0.25
    line_ampacity_a: float = 400.0
    road_spacing_km: float = 0.0
    protection: str = "sectionalizing"
    source_v_pu: float = 1.0
    loss_sweeps: float = 0.0


@dataclass(frozen=True, eq=False)
class Feeder:
    """An immutable feeder with its geography.

    Use :func:`load_feeder` to build one. Components and the road graph are derived
    deterministically from the electrical data and the settings.
    """

    name: str
    buses: tuple[Bus, ...]
    branches: tuple[Branch, ...]
    loads: tuple[Load, ...]
    capacitors: tuple[Capacitor, ...]
    protection: tuple[ProtectiveDevice, ...]
    depots: tuple[Depot, ...]
    settings: FeederSettings
    source_bus: str
    folder: str = ""
    bus_index: dict[str, int] = field(init=False, repr=False)
    branch_index: dict[str, int] = field(init=False, repr=False)

    def __post_init__(self):
        object.__setattr__(self, "bus_index", {b.name: i for i, b in enumerate(self.buses)})
        object.__setattr__(self, "branch_index", {b.name: i for i, b in enumerate(self.branches)})

    # ----------------------------------------------------------------- sizes and totals
    @property
    def n_buses(self) -> int:
        return len(self.buses)

    @property
    def n_branches(self) -> int:
        return len(self.branches)

    @property
    def total_load_kw(self) -> float:
        return float(sum(ld.kw for ld in self.loads))

    @property
    def total_customers(self) -> int:
        return int(sum(ld.customers for ld in self.loads))

    @functools.cached_property
    def bus_xy_km(self) -> np.ndarray:
        return np.array([[b.x_km, b.y_km] for b in self.buses], dtype=float)

    def _per_bus(self, items, field: str) -> np.ndarray:
        """Sum of ``item.field`` per bus over loads or capacitors."""
        out = np.zeros(self.n_buses)
        for it in items:
            out[self.bus_index[it.bus]] += getattr(it, field)
        return out

    @functools.cached_property
    def bus_load_kw(self) -> np.ndarray:
        return self._per_bus(self.loads, "kw")

    @functools.cached_property
    def bus_load_kvar(self) -> np.ndarray:
        return self._per_bus(self.loads, "kvar")

    @functools.cached_property
    def bus_cap_kvar(self) -> np.ndarray:
        return self._per_bus(self.capacitors, "kvar")

    @functools.cached_property
    def bus_critical(self) -> np.ndarray:
        out = np.zeros(self.n_buses, dtype=bool)
        for ld in self.loads:
            if ld.critical:
                out[self.bus_index[ld.bus]] = True
        return out

    @property
    def critical_loads(self) -> tuple[Load, ...]:
        return tuple(ld for ld in self.loads if ld.critical)

    @functools.cached_property
    def branch_ends(self) -> np.ndarray:
        """(n_branches, 2) int array of from/to bus indices."""
        return np.array([[self.bus_index[b.from_bus], self.bus_index[b.to_bus]] for b in self.branches],
                        dtype=np.int64).reshape(-1, 2)

    @property
    def switch_names(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.branches if b.kind == "switch")

    @property
    def tie_switches(self) -> tuple[str, ...]:
        return tuple(b.name for b in self.branches if b.kind == "switch" and b.normally_open)

    def normal_switch_states(self) -> dict[str, bool]:
        """Switch name -> closed, in the normal configuration."""
        return {b.name: not b.normally_open for b in self.branches if b.kind == "switch"}

    # ----------------------------------------------------------------- views
    def graph(self, switch_states: dict[str, bool] | None = None, include_open: bool = False) -> nx.Graph:
        """A networkx view: bus nodes (with kV, coordinates, load) and branch edges.

        Args:
            switch_states: switch name -> closed; defaults to the normal state.
            include_open: keep open switches as edges (with ``closed=False``).
        """
        states = self.normal_switch_states() if switch_states is None else switch_states
        g = nx.Graph(name=self.name)
        for i, b in enumerate(self.buses):
            g.add_node(b.name, kv_ll=b.kv_ll, x_km=b.x_km, y_km=b.y_km, n_phases=b.n_phases,
                       is_source=b.is_source, load_kw=float(self.bus_load_kw[i]))
        for br in self.branches:
            closed = states.get(br.name, True) if br.kind == "switch" else True
            if closed or include_open:
                g.add_edge(br.from_bus, br.to_bus, name=br.name, kind=br.kind, closed=closed,
                           length_km=br.length_km, r_pu=br.r_pu, x_pu=br.x_pu)
        return g

    @functools.cached_property
    def components(self):
        """Damageable components (:class:`~.components.Components`)."""
        return build_components(self)

    @functools.cached_property
    def roads(self):
        """The road graph (:class:`~.roads.RoadGraph`)."""
        return build_road_graph(self)

    @functools.cached_property
    def topology(self):
        """Sections, devices and energization (:class:`~.topology.Topology`)."""
        return Topology(self)

    def with_depots(self, depots: Iterable[tuple[float, float]] | Iterable[Depot]) -> "Feeder":
        """A copy of this feeder with other depot locations (km in the territory frame)."""
        new = []
        for i, d in enumerate(depots):
            new.append(d if isinstance(d, Depot) else Depot(f"D{i + 1}", float(d[0]), float(d[1])))
        if not new:
            raise ValueError("with_depots: at least one depot is required")
        return replace(self, depots=tuple(new))

    def summary(self) -> dict[str, float | int | str]:
        comps = self.components
        return {
            "name": self.name, "buses": self.n_buses, "branches": self.n_branches,
            "loads": len(self.loads), "total_load_kw": round(self.total_load_kw, 1),
            "customers": self.total_customers, "critical_loads": len(self.critical_loads),
            "components": comps.n, "switches": len(self.switch_names), "depots": len(self.depots),
            "road_nodes": self.roads.n_nodes, "road_segments": self.roads.n_edges,
        }

    def __repr__(self) -> str:
        return (f"Feeder({self.name!r}, buses={self.n_buses}, branches={self.n_branches}, "
                f"loads={len(self.loads)}, total_load_kw={self.total_load_kw:.0f})")
