"""Feeders: buses, branches, loads, capacitors, protection, depots, components and roads.

``load_feeder("ieee13")``, ``load_feeder("ieee123")`` or ``load_feeder(path)`` reads a feeder
folder (format in ``docs/feeder_format.md``) into an immutable :class:`Feeder`.

Electrical data are the published OpenDSS values; the balanced positive-sequence equivalent
used by LinDistFlow and pandapower is derived here:

* 3-phase lines: ``z1 = mean(self) - mean(mutual)`` of the phase matrix.
* 1- and 2-phase laterals carry a single-phase load on fewer conductors. In the balanced
  equivalent their load is spread on three phases, so their impedance is scaled by
  ``3 / n_phases`` (``z_self`` for the conductor) to keep the same relative voltage drop.
* regulator banks collapse into one branch with the mean of the published phase taps.
* transformers use their published %r and %x on their own kVA base.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Iterable

import networkx as nx
import numpy as np

from .io import FeederFormatError, Table, read_table
from .opendss.cache import resolve_feeder_path

__all__ = [
    "Bus", "Branch", "Load", "Capacitor", "ProtectiveDevice", "Depot", "FeederSettings",
    "Feeder", "load_feeder", "builtin_feeders", "FeederFormatError",
]

BRANCH_KINDS = ("line", "switch", "transformer", "regulator")
PROTECTION_KINDS = ("breaker", "recloser", "fuse")
_LENGTH_TO_KM = {"ft": 0.0003048, "kft": 0.3048, "mi": 1.609344, "km": 1.0, "m": 0.001, "none": 0.0}
#: Underground cables are recognised by their shunt capacitance (OH lines ~15 nF/mi, cables > 150).
UNDERGROUND_NF_PER_MI = 100.0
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
    name: str
    branch: str
    kind: str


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
            many km along its longer side [6 for ieee13, 10 for ieee123].
        pole_spacing_m: one pole/span component per this much overhead length [75].
        customers_per_kw: customers per kW of load where loads.csv gives none [0.25].
        line_ampacity_a: line rating where lines.csv gives no ``ampacity_a`` [400].
        road_spacing_km: block size of the road grid; 0 means ``territory_across_km / 10`` [0].
        source_v_pu: voltage magnitude held at the source bus, pu (an imported circuit's Vsource
            ``pu``) [1.0]; ``PowerFlowLimits.source_v_pu`` overrides it when set.
        loss_sweeps: add DistFlow's loss terms to LinDistFlow by this many fixed-point sweeps
            (0: plain, lossless LinDistFlow) [0]. For heavily loaded feeders (IEEE 8500 loses 10 %
            of its power in its lines), where the lossless voltages are too high.
    """

    name: str
    territory_across_km: float = 6.0
    pole_spacing_m: float = 75.0
    customers_per_kw: float = 0.25
    line_ampacity_a: float = 400.0
    road_spacing_km: float = 0.0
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

    @functools.cached_property
    def bus_load_kw(self) -> np.ndarray:
        out = np.zeros(self.n_buses)
        for ld in self.loads:
            out[self.bus_index[ld.bus]] += ld.kw
        return out

    @functools.cached_property
    def bus_load_kvar(self) -> np.ndarray:
        out = np.zeros(self.n_buses)
        for ld in self.loads:
            out[self.bus_index[ld.bus]] += ld.kvar
        return out

    @functools.cached_property
    def bus_cap_kvar(self) -> np.ndarray:
        out = np.zeros(self.n_buses)
        for cap in self.capacitors:
            out[self.bus_index[cap.bus]] += cap.kvar
        return out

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
        from .components import build_components

        return build_components(self)

    @functools.cached_property
    def roads(self):
        from .roads import build_road_graph

        return build_road_graph(self)

    @functools.cached_property
    def topology(self):
        from .topology import Topology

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


# ===================================================================== loading

def builtin_feeders() -> tuple[str, ...]:
    """Names of the feeders shipped in ``marl_restore/grid/data`` (CSV folders and OpenDSS feeder folders)."""
    root = resources.files("marl_restore.grid") / "data"
    return tuple(sorted(p.name for p in root.iterdir()
                        if p.is_dir() and ((p / "buses.csv").is_file() or (p / "opendss.csv").is_file())))


@functools.lru_cache(maxsize=16)
def _load_cached(folder: str) -> Feeder:
    return _load_folder(Path(folder))


def load_feeder(name_or_path: str | Path) -> Feeder:
    """Load a built-in feeder by name (``"ieee13"``, ``"ieee123"``, ``"ieee8500"``), a feeder folder
    or an OpenDSS master file (``"path/to/Master.dss"``).

    An OpenDSS circuit (a ``.dss`` file, or a folder with ``opendss.csv`` and no ``buses.csv``)
    is imported once into a cached feeder folder (:mod:`marl_restore.grid.opendss`) and read from it.

    Raises:
        FeederFormatError: the folder is malformed (the message names file, row and problem), or
            the OpenDSS circuit does not compile, has no source or is not radial.
        FileNotFoundError: neither a built-in name nor an existing folder or ``.dss`` file.
    """
    if isinstance(name_or_path, Feeder):
        return name_or_path
    text = str(name_or_path)
    if text.lower() in builtin_feeders() and not Path(text).exists():
        folder = Path(str(resources.files("marl_restore.grid") / "data" / text.lower()))
    else:
        folder = Path(text)
        if not folder.is_dir() and not (folder.is_file() and folder.suffix.lower() == ".dss"):
            raise FileNotFoundError(f"feeder {text!r} is neither a built-in feeder ({', '.join(builtin_feeders())}) "
                                    "nor a folder nor an OpenDSS .dss file")
    return _load_cached(str(resolve_feeder_path(folder.resolve())))


def _nodes_count(tab: Table, row: int, rec: dict, col: str = "n_phases") -> int:
    n = tab.int(row, rec, col)
    if n not in (1, 2, 3):
        raise tab.error(row, f"column '{col}' = {n} must be 1, 2 or 3")
    return n


def _read_settings(folder: Path) -> FeederSettings:
    tab = read_table(folder, "settings.csv", ["key", "value"], optional=True)
    values: dict[str, object] = {"name": folder.name}
    if tab is not None:
        known = {f for f in FeederSettings.__dataclass_fields__}
        tab.unique("key")
        for row, rec in tab:
            key = tab.text(row, rec, "key")
            if key not in known:
                raise tab.error(row, f"unknown setting {key!r}; known: {', '.join(sorted(known))}")
            values[key] = rec["value"].strip() if key == "name" else tab.float(row, rec, "value")
            if key != "name" and (values[key] < 0 or (values[key] == 0 and key != "road_spacing_km")):
                raise tab.error(row, f"setting {key!r} must be positive")
    return FeederSettings(**values)  # type: ignore[arg-type]


def _lower_matrix(tab: Table, row: int, text: str, col: str) -> np.ndarray:
    rows = [r.split() for r in text.split("|")]
    n = len(rows)
    m = np.zeros((n, n))
    try:
        for i, r in enumerate(rows):
            if len(r) != i + 1:
                raise ValueError
            for j, v in enumerate(r):
                m[i, j] = m[j, i] = float(v)
    except ValueError:
        raise tab.error(row, f"column '{col}' is not a lower-triangular matrix ('a|b c|d e f')") from None
    return m


def _seq_impedance(m: np.ndarray) -> float:
    """Positive-sequence value of a phase matrix (self - mutual for 3 phases, self otherwise)."""
    n = m.shape[0]
    if n == 3:
        return float(np.mean(np.diag(m)) - np.mean(m[~np.eye(3, dtype=bool)]))
    return float(np.mean(np.diag(m)))


def _load_folder(folder: Path) -> Feeder:
    settings = _read_settings(folder)

    # ---- buses
    tab = read_table(folder, "buses.csv", ["bus", "x", "y", "base_kv_ll", "n_phases", "is_source"])
    tab.unique("bus")
    raw_buses = []
    for row, rec in tab:
        raw_buses.append((tab.text(row, rec, "bus"), tab.float(row, rec, "x"), tab.float(row, rec, "y"),
                          tab.float(row, rec, "base_kv_ll"), _nodes_count(tab, row, rec),
                          tab.bool(row, rec, "is_source")))
        if raw_buses[-1][3] <= 0:
            raise tab.error(row, "base_kv_ll must be positive")
    sources = [b[0] for b in raw_buses if b[5]]
    if not sources:
        raise tab.error(None, "no source bus: exactly one row needs is_source=true")
    if len(sources) > 1:
        raise tab.error(None, f"{len(sources)} source buses ({', '.join(sources)}); exactly one is allowed")
    xs = np.array([b[1] for b in raw_buses])
    ys = np.array([b[2] for b in raw_buses])
    span = max(xs.max() - xs.min(), ys.max() - ys.min())
    scale = settings.territory_across_km / span if span > 0 else 1.0
    buses = tuple(Bus(n, float((x - xs.min()) * scale), float((y - ys.min()) * scale), kv, nph, src)
                  for (n, x, y, kv, nph, src) in raw_buses)
    kv_of = {b.name.lower(): b for b in buses}

    def bus_ref(t: Table, row: int, rec: dict, col: str) -> Bus:
        name = t.text(row, rec, col)
        b = kv_of.get(name.lower())
        if b is None:
            raise t.error(row, f"unknown bus {name!r} in column '{col}' (not in buses.csv)")
        return b

    # ---- linecodes and lines
    codes: dict[str, tuple[float, float, float, str]] = {}
    ctab = read_table(folder, "linecodes.csv", ["name", "nphases", "length_unit",
                                                "rmatrix_lower_ohm_per_length_unit",
                                                "xmatrix_lower_ohm_per_length_unit"], optional=True)
    if ctab is not None:
        ctab.unique("name")
        for row, rec in ctab:
            unit = ctab.text(row, rec, "length_unit", _LENGTH_TO_KM)
            r = _lower_matrix(ctab, row, rec["rmatrix_lower_ohm_per_length_unit"], "rmatrix_lower_ohm_per_length_unit")
            x = _lower_matrix(ctab, row, rec["xmatrix_lower_ohm_per_length_unit"], "xmatrix_lower_ohm_per_length_unit")
            c_text = (rec.get("cmatrix_lower_nf_per_length_unit") or "").strip()
            c_self = float(np.mean(np.diag(_lower_matrix(ctab, row, c_text, "cmatrix_lower_nf_per_length_unit")))) \
                if c_text else 0.0
            per_km = _LENGTH_TO_KM[unit] or 1.0
            codes[rec["name"].strip().lower()] = (_seq_impedance(r) / per_km, _seq_impedance(x) / per_km,
                                                  c_self / per_km * _LENGTH_TO_KM["mi"], unit)
    ltab = read_table(folder, "lines.csv", ["name", "from_bus", "to_bus", "phases", "length", "length_unit",
                                            "linecode", "is_switch", "normally_open"])
    ltab.unique("name")
    line_info: dict[str, tuple] = {}
    for row, rec in ltab:
        name = ltab.text(row, rec, "name")
        fb, tb = bus_ref(ltab, row, rec, "from_bus"), bus_ref(ltab, row, rec, "to_bus")
        nph = _nodes_count(ltab, row, rec, "phases")
        unit = ltab.text(row, rec, "length_unit", _LENGTH_TO_KM)
        length_km = ltab.float(row, rec, "length") * _LENGTH_TO_KM[unit]
        if length_km < 0:
            raise ltab.error(row, "length must be non-negative")
        is_switch = ltab.bool(row, rec, "is_switch")
        code = (rec.get("linecode") or "").strip()
        if code:
            if code.lower() not in codes:
                raise ltab.error(row, f"unknown linecode {code!r} (not in linecodes.csv)")
            r_km, x_km, c_nf_mi, _ = codes[code.lower()]
        else:
            per_km = _LENGTH_TO_KM[unit] or 1.0
            r_km = ltab.float(row, rec, "r1_ohm_per_length_unit", 0.0) / per_km
            x_km = ltab.float(row, rec, "x1_ohm_per_length_unit", 0.0) / per_km
            c_nf_mi = 0.0
        amps = ltab.float(row, rec, "ampacity_a", settings.line_ampacity_a) if "ampacity_a" in rec \
            else settings.line_ampacity_a
        line_info[name.lower()] = dict(row=row, fb=fb, tb=tb, nph=nph, length_km=length_km, is_switch=is_switch,
                                       open=ltab.bool(row, rec, "normally_open"), r_km=r_km, x_km=x_km,
                                       underground=(not is_switch) and c_nf_mi > UNDERGROUND_NF_PER_MI, amps=amps)

    # ---- transformers and regulators
    xf_info: dict[str, dict] = {}
    ttab = read_table(folder, "transformers.csv", ["name", "is_regulator", "bus1", "bus2", "kv1", "kv2",
                                                   "kva1", "pct_r1", "pct_r2", "xhl_pct"], optional=True)
    if ttab is not None:
        ttab.unique("name")
        for row, rec in ttab:
            kva = ttab.float(row, rec, "kva1")
            if kva <= 0:
                raise ttab.error(row, "kva1 must be positive")
            xf_info[ttab.text(row, rec, "name").lower()] = dict(
                row=row, b1=bus_ref(ttab, row, rec, "bus1"), b2=bus_ref(ttab, row, rec, "bus2"), kva=kva,
                kv1=ttab.float(row, rec, "kv1"), is_reg=ttab.bool(row, rec, "is_regulator"),
                r_pct=ttab.float(row, rec, "pct_r1") + ttab.float(row, rec, "pct_r2"),
                x_pct=ttab.float(row, rec, "xhl_pct"), tap=1.0)
    rtab = read_table(folder, "regulators.csv", ["name", "transformer", "published_tap_pu"], optional=True)
    if rtab is not None:
        rtab.unique("name")
        for row, rec in rtab:
            xf = rtab.text(row, rec, "transformer").lower()
            if xf not in xf_info:
                raise rtab.error(row, f"unknown transformer {rec['transformer']!r} (not in transformers.csv)")
            xf_info[xf]["tap"] = rtab.float(row, rec, "published_tap_pu", 1.0)

    # ---- branches (topology), banks collapsed
    btab = read_table(folder, "branches.csv", ["element", "element_type", "from_bus", "to_bus", "phases",
                                               "normally_open"])
    btab.unique("element")
    groups: dict[str, list] = {}
    order: list[str] = []
    for row, rec in btab:
        element = btab.text(row, rec, "element")
        kind = btab.text(row, rec, "element_type", BRANCH_KINDS)
        fb, tb = bus_ref(btab, row, rec, "from_bus"), bus_ref(btab, row, rec, "to_bus")
        if fb.name == tb.name:
            raise btab.error(row, f"branch {element!r} connects bus {fb.name!r} to itself")
        short = element.split(".", 1)[-1]
        if kind in ("line", "switch"):
            info = line_info.get(short.lower())
            if info is None:
                raise btab.error(row, f"element {element!r} has no row in lines.csv")
            if (kind == "switch") != info["is_switch"]:
                raise btab.error(row, f"element {element!r} is '{kind}' here but is_switch={info['is_switch']} in lines.csv")
        else:
            info = xf_info.get(short.lower())
            if info is None:
                raise btab.error(row, f"element {element!r} has no row in transformers.csv")
            if (kind == "regulator") != info["is_reg"]:
                raise btab.error(row, f"element {element!r} is '{kind}' here but is_regulator={info['is_reg']} in transformers.csv")
        bank = (rec.get("bank") or "").strip()
        key = f"bank:{bank.lower()}" if bank else element
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append((row, element, kind, fb, tb, btab.int(row, rec, "phases"),
                            btab.bool(row, rec, "normally_open"), info, bank))

    branches: list[Branch] = []
    for key in order:
        members = groups[key]
        row, element, kind, fb, tb, nph, nopen, info, bank = members[0]
        for m in members[1:]:
            if (m[3].name, m[4].name, m[2]) != (fb.name, tb.name, kind):
                raise btab.error(m[0], f"bank {bank!r} members must share kind and buses ({element!r} differs)")
        z_base = (fb.kv_ll ** 2) * 1000.0 / S_BASE_KVA  # ohm
        if kind in ("line", "switch"):
            scale_ph = 3.0 / nph
            r_pu = info["r_km"] * info["length_km"] * scale_ph / z_base
            x_pu = info["x_km"] * info["length_km"] * scale_ph / z_base
            rating = nph * (fb.kv_ll / math.sqrt(3.0)) * info["amps"]
            branches.append(Branch(element.split(".", 1)[-1], kind, fb.name, tb.name, nph, nopen,
                                   info["length_km"], info["underground"], r_pu, x_pu, rating, 1.0, (element,)))
        else:
            kva = sum(m[7]["kva"] for m in members)
            n_units = sum(m[5] for m in members)
            # The equivalent carries the bank's whole flow, shared by its units: on the base of
            # the summed unit kVA, %z gives the same relative drop as each unit carrying its phase.
            kva_eq = kva
            r_pu = info["r_pct"] / 100.0 * S_BASE_KVA / kva_eq
            x_pu = info["x_pct"] / 100.0 * S_BASE_KVA / kva_eq
            tap = float(np.mean([m[7]["tap"] for m in members]))
            name = bank if bank else element.split(".", 1)[-1]
            branches.append(Branch(name, kind, fb.name, tb.name, max(nph, n_units if bank else nph), nopen,
                                   0.0, False, r_pu, x_pu, kva_eq, tap, tuple(m[1] for m in members)))

    # ---- radiality and connectivity in the normal state
    # (a union-find forest: linear in the feeder size, where a path search per branch was quadratic)
    root = {b.name: b.name for b in buses}

    def find(x: str) -> str:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    for br in branches:
        if br.normally_open:
            continue
        a, b = find(br.from_bus), find(br.to_bus)
        if a == b:
            rowno = groups[br.elements[0] if br.elements[0] in groups else f"bank:{br.name.lower()}"][0][0]
            raise btab.error(rowno, f"branch {br.name!r} closes a loop: the feeder is not radial in its normal "
                                    "state (mark a tie switch normally_open=true)")
        root[a] = b
    src_root = find(sources[0])
    unreached = [b.name for b in buses if find(b.name) != src_root]
    if unreached:
        raise btab.error(None, f"{len(unreached)} bus(es) are not connected to source {sources[0]!r} in the normal "
                               f"state: {', '.join(unreached[:8])}")

    # ---- loads, critical tags, capacitors
    dtab = read_table(folder, "loads.csv", ["name", "bus", "kw", "kvar"])
    dtab.unique("name")
    crit: dict[str, str] = {}
    ktab = read_table(folder, "critical_loads.csv", ["load", "facility"], optional=True)
    load_names = {(r.get("name") or "").strip().lower() for r in dtab.rows}
    if ktab is not None:
        ktab.unique("load")
        for row, rec in ktab:
            nm = ktab.text(row, rec, "load")
            if nm.lower() not in load_names:
                raise ktab.error(row, f"unknown load {nm!r} (not in loads.csv)")
            crit[nm.lower()] = ktab.text(row, rec, "facility")
    loads = []
    for row, rec in dtab:
        name = dtab.text(row, rec, "name")
        kw = dtab.float(row, rec, "kw")
        if kw < 0:
            raise dtab.error(row, "kw must be non-negative")
        cust = dtab.int(row, rec, "customers", max(1, round(kw * settings.customers_per_kw))) \
            if "customers" in rec else max(1, int(round(kw * settings.customers_per_kw)))
        loads.append(Load(name, bus_ref(dtab, row, rec, "bus").name, kw, dtab.float(row, rec, "kvar"), cust,
                          name.lower() in crit, crit.get(name.lower(), "")))
    caps = []
    ptab = read_table(folder, "capacitors.csv", ["name", "bus", "kvar"], optional=True)
    if ptab is not None:
        ptab.unique("name")
        for row, rec in ptab:
            caps.append(Capacitor(ptab.text(row, rec, "name"), bus_ref(ptab, row, rec, "bus").name,
                                  ptab.float(row, rec, "kvar")))

    # ---- protection
    by_name = {b.name.lower(): b for b in branches}
    for b in branches:
        for el in b.elements:
            by_name.setdefault(el.lower(), b)
            by_name.setdefault(el.split(".", 1)[-1].lower(), b)
    prot = read_table(folder, "protection.csv", ["device", "branch", "kind"], optional=True)
    if prot is None:
        devices = derive_protection(branches, {b.name: b for b in buses}, sources[0])
    else:
        prot.unique("device")
        devices, used = [], set()
        for row, rec in prot:
            br = by_name.get(prot.text(row, rec, "branch").lower())
            if br is None:
                raise prot.error(row, f"unknown branch {rec['branch']!r} (not in branches.csv)")
            if br.kind == "switch":
                raise prot.error(row, f"branch {br.name!r} is a switch; protective devices sit on lines or transformers")
            if br.name in used:
                raise prot.error(row, f"branch {br.name!r} already has a protective device")
            used.add(br.name)
            devices.append(ProtectiveDevice(prot.text(row, rec, "device"), br.name,
                                            prot.text(row, rec, "kind", PROTECTION_KINDS)))
        if not any(d.kind == "breaker" for d in devices):
            raise prot.error(None, "no feeder breaker: one row needs kind=breaker")

    # ---- depots
    dep = read_table(folder, "depots.csv", ["name", "x_km", "y_km"], optional=True)
    if dep is None:
        depots = _default_depots(buses)
    else:
        dep.unique("name")
        depots = tuple(Depot(dep.text(r, rec, "name"), dep.float(r, rec, "x_km"), dep.float(r, rec, "y_km"))
                       for r, rec in dep)
        if not depots:
            raise dep.error(None, "no depots: at least one row is required")

    return Feeder(settings.name, buses, tuple(branches), tuple(loads), tuple(caps), tuple(devices), tuple(depots),
                  settings, sources[0], str(folder))


def derive_protection(branches: Iterable[Branch], buses: dict[str, Bus], source: str) -> list[ProtectiveDevice]:
    """The default protection scheme when a folder has no ``protection.csv``.

    A feeder breaker on the first branch out of the source, a fuse on every lateral tap (a line
    with fewer phases than its from-bus) and on every distribution transformer.
    """
    devices = []
    first = True
    for br in branches:
        if br.kind == "switch":
            continue
        if first and br.from_bus == source:
            devices.append(ProtectiveDevice("CB1", br.name, "breaker"))
            first = False
        elif br.kind == "line" and br.n_phases < buses[br.from_bus].n_phases:
            devices.append(ProtectiveDevice(f"F_{br.name}", br.name, "fuse"))
        elif br.kind == "transformer" and br.from_bus != source:
            devices.append(ProtectiveDevice(f"F_{br.name}", br.name, "fuse"))
    if first:
        raise FeederFormatError("branches.csv", None, f"no branch leaves source bus {source!r}")
    return devices


def _default_depots(buses: tuple[Bus, ...]) -> tuple[Depot, ...]:
    xy = np.array([[b.x_km, b.y_km] for b in buses])
    lo, hi = xy.min(0), xy.max(0)
    mid = (lo + hi) / 2
    return (Depot("D1", lo[0] - 0.8, mid[1]), Depot("D2", hi[0] + 0.8, mid[1]), Depot("D3", mid[0], lo[1] - 0.8))
