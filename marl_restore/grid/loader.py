"""Loading a feeder folder: one small reader per file, each returning typed records.

``load_feeder("ieee13")``, ``load_feeder("ieee123")`` or ``load_feeder(path)`` reads a feeder
folder (format in ``docs/feeder_format.md``) into an immutable :class:`~.feeder.Feeder`. Every
reader checks its own file; errors name the file, the 1-based data row and the problem
(:class:`~.io.FeederFormatError`).

The balanced positive-sequence equivalent used by LinDistFlow and pandapower is derived here:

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
import re
import warnings
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Iterable

import networkx as nx
import numpy as np

from .feeder import (BRANCH_KINDS, PROTECTION_KINDS, PROTECTION_SCHEMES, S_BASE_KVA, Branch, Bus, Capacitor, Depot, Feeder, FeederSettings,
                     Load, ProtectiveDevice)
from .io import FeederFormatError, Table, read_table
from .opendss.cache import resolve_feeder_path
from .opendss.importer import SOURCE_FILE
from .powerflow import DEFAULT_LIMITS, lindistflow

__all__ = ["load_feeder", "builtin_feeders", "load_folder", "derive_protection", "default_territory_km", "LineCode",
           "LineRecord", "TransformerRecord", "FeederWarning"]

_LENGTH_TO_KM = {"ft": 0.0003048, "kft": 0.3048, "mi": 1.609344, "km": 1.0, "m": 0.001, "none": 0.0}
#: Underground cables are recognised by their shunt capacitance (OH lines ~15 nF/mi, cables > 150).
UNDERGROUND_NF_PER_MI = 100.0


# ===================================================================== typed records of single files

@dataclass(frozen=True)
class LineCode:
    """One row of ``linecodes.csv``: positive-sequence impedance per km, self capacitance per mile."""

    r1_ohm_per_km: float
    x1_ohm_per_km: float
    c_nf_per_mi: float


@dataclass(frozen=True)
class LineRecord:
    """One row of ``lines.csv`` (row kept for messages)."""

    row: int
    name: str
    from_bus: Bus
    to_bus: Bus
    n_phases: int
    length_km: float
    is_switch: bool
    normally_open: bool
    r_ohm_per_km: float
    x_ohm_per_km: float
    underground: bool
    ampacity_a: float


@dataclass(frozen=True)
class TransformerRecord:
    """One row of ``transformers.csv`` with the tap of ``regulators.csv`` applied."""

    row: int
    bus1: Bus
    bus2: Bus
    kva: float
    kv1: float
    is_regulator: bool
    r_pct: float
    x_pct: float
    tap_pu: float = 1.0


@dataclass(frozen=True)
class _BranchRow:
    """One row of ``branches.csv`` resolved against lines or transformers."""

    row: int
    element: str
    kind: str
    from_bus: Bus
    to_bus: Bus
    n_phases: int
    normally_open: bool
    info: LineRecord | TransformerRecord
    bank: str


# ===================================================================== readers

def _nodes_count(tab: Table, row: int, rec: dict, col: str = "n_phases") -> int:
    n = tab.int(row, rec, col)
    if n not in (1, 2, 3):
        raise tab.error(row, f"column '{col}' = {n} must be 1, 2 or 3")
    return n


#: a feeder name goes into file names: letters, digits, ``_ . -``, not starting with a dot
_NAME = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]{0,63}")
#: upper bounds of the settings (each keeps the derived components and road graph bounded)
_SETTING_MAX = {"territory_across_km": 500.0, "pole_spacing_m": 10_000.0, "customers_per_kw": 10.0,
                "line_ampacity_a": 1e5, "road_spacing_km": 50.0, "source_v_pu": 1.5, "loss_sweeps": 100.0}
#: settings that are text, not numbers
_TEXT_SETTINGS = ("name", "protection")
#: settings for which 0 means "derive" (or, for loss_sweeps, "none")
_SETTING_ZERO_OK = ("road_spacing_km", "territory_across_km", "loss_sweeps")


def read_settings(folder: Path) -> FeederSettings:
    """``settings.csv`` (optional): the feeder's assumptions; the folder name is the default name."""
    tab = read_table(folder, "settings.csv", ["key", "value"], optional=True)
    values: dict[str, object] = {"name": folder.name}
    if tab is not None:
        known = set(FeederSettings.__dataclass_fields__)
        tab.unique("key")
        for row, rec in tab:
            key = tab.text(row, rec, "key")
            if key not in known:
                raise tab.error(row, f"unknown setting {key!r}; known: {', '.join(sorted(known))}")
            if key in _TEXT_SETTINGS:
                values[key] = rec["value"].strip()
                if key == "protection" and values[key] not in PROTECTION_SCHEMES:
                    raise tab.error(row, f"setting 'protection' = {values[key]!r}: choose one of "
                                         f"{', '.join(PROTECTION_SCHEMES)}")
                continue
            values[key] = tab.float(row, rec, "value")
            if values[key] < 0 or (values[key] == 0 and key not in _SETTING_ZERO_OK):
                raise tab.error(row, f"setting {key!r} must be positive")
            if values[key] > _SETTING_MAX[key]:
                raise tab.error(row, f"setting {key!r} = {values[key]:g} is above its bound {_SETTING_MAX[key]:g}")
        if "pole_spacing_m" in values and values["pole_spacing_m"] < MIN_POLE_SPACING_M:
            raise tab.error(None, f"setting 'pole_spacing_m' = {values['pole_spacing_m']:g} is below "
                                  f"{MIN_POLE_SPACING_M:g} m (poles are 60-90 m apart)")
    name = str(values["name"])
    if not _NAME.fullmatch(name):
        where = "settings.csv" if tab is not None else "the folder name"
        raise FeederFormatError(folder / "settings.csv" if tab is not None else folder, None,
                                f"feeder name {name!r} (from {where}) must be 1-64 letters, digits, '_', '.' or '-', "
                                "not starting with '.' (it names files)")
    return FeederSettings(**values)  # type: ignore[arg-type]


def default_territory_km(total_line_km: float) -> float:
    """The territory a feeder is scaled to when ``settings.csv`` gives none: the side of a square
    holding ``LINE_KM_PER_KM2`` km of line per km^2 (IEEE 123's density: ~12 km of line over its
    10 km territory), at least ``MIN_TERRITORY_KM`` (6 km; IEEE 13)."""
    return float(max(MIN_TERRITORY_KM, math.sqrt(max(total_line_km, 0.0) / LINE_KM_PER_KM2)))


def read_buses(folder: Path) -> tuple[tuple[Bus, ...], str]:
    """``buses.csv``: buses in the file's own coordinates (:func:`scale_buses` maps them to the territory), and the source."""
    tab = read_table(folder, "buses.csv", ["bus", "x", "y", "base_kv_ll", "n_phases", "is_source"])
    tab.unique("bus")
    raw = []
    for row, rec in tab:
        raw.append((tab.text(row, rec, "bus"), tab.float(row, rec, "x"), tab.float(row, rec, "y"),
                    tab.float(row, rec, "base_kv_ll"), _nodes_count(tab, row, rec), tab.bool(row, rec, "is_source")))
        if raw[-1][3] <= 0:
            raise tab.error(row, "base_kv_ll must be positive")
    sources = [b[0] for b in raw if b[5]]
    if not sources:
        raise tab.error(None, "no source bus: exactly one row needs is_source=true")
    if len(sources) > 1:
        raise tab.error(None, f"{len(sources)} source buses ({', '.join(sources)}); exactly one is allowed")
    xs = np.array([b[1] for b in raw])
    ys = np.array([b[2] for b in raw])
    if not math.isfinite(max(xs.max() - xs.min(), ys.max() - ys.min())):
        raise tab.error(None, "the bus coordinates span more than a float can hold; use coordinates of a plausible size")
    return tuple(Bus(n, x, y, kv, nph, src) for (n, x, y, kv, nph, src) in raw), sources[0]


def scale_buses(buses: tuple[Bus, ...], across_km: float) -> tuple[Bus, ...]:
    """Buses shifted to the origin and scaled so that the longer side spans ``across_km``."""
    xs = np.array([b.x_km for b in buses])
    ys = np.array([b.y_km for b in buses])
    span = max(xs.max() - xs.min(), ys.max() - ys.min())
    scale = across_km / span if span > 0 else 1.0
    return tuple(replace(b, x_km=float((b.x_km - xs.min()) * scale), y_km=float((b.y_km - ys.min()) * scale))
                 for b in buses)


class _BusRef:
    """Resolves bus names (case-insensitive) in any file, with the file's row in the error."""

    def __init__(self, buses: Iterable[Bus]):
        self.by_name = {b.name.lower(): b for b in buses}

    def __call__(self, t: Table, row: int, rec: dict, col: str) -> Bus:
        name = t.text(row, rec, col)
        b = self.by_name.get(name.lower())
        if b is None:
            raise t.error(row, f"unknown bus {name!r} in column '{col}' (not in buses.csv)")
        return b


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
    if not np.isfinite(m).all():
        raise tab.error(row, f"column '{col}' must hold finite numbers")
    return m


def _seq_impedance(m: np.ndarray) -> float:
    """Positive-sequence value of a phase matrix (self - mutual for 3 phases, self otherwise)."""
    n = m.shape[0]
    if n == 3:
        return float(np.mean(np.diag(m)) - np.mean(m[~np.eye(3, dtype=bool)]))
    return float(np.mean(np.diag(m)))


def read_linecodes(folder: Path) -> dict[str, LineCode]:
    """``linecodes.csv`` (optional): phase matrices reduced to positive sequence, by lower-case name."""
    codes: dict[str, LineCode] = {}
    tab = read_table(folder, "linecodes.csv", ["name", "nphases", "length_unit", "rmatrix_lower_ohm_per_length_unit",
                                               "xmatrix_lower_ohm_per_length_unit"], optional=True)
    if tab is None:
        return codes
    tab.unique("name")
    for row, rec in tab:
        unit = tab.text(row, rec, "length_unit", _LENGTH_TO_KM)
        r = _lower_matrix(tab, row, rec["rmatrix_lower_ohm_per_length_unit"], "rmatrix_lower_ohm_per_length_unit")
        x = _lower_matrix(tab, row, rec["xmatrix_lower_ohm_per_length_unit"], "xmatrix_lower_ohm_per_length_unit")
        c_text = (rec.get("cmatrix_lower_nf_per_length_unit") or "").strip()
        c_self = float(np.mean(np.diag(_lower_matrix(tab, row, c_text, "cmatrix_lower_nf_per_length_unit")))) \
            if c_text else 0.0
        per_km = _LENGTH_TO_KM[unit] or 1.0
        codes[rec["name"].strip().lower()] = LineCode(_seq_impedance(r) / per_km, _seq_impedance(x) / per_km,
                                                      c_self / per_km * _LENGTH_TO_KM["mi"])
    return codes


def read_lines(folder: Path, bus: _BusRef, codes: dict[str, LineCode], settings: FeederSettings,
               max_length_km: float) -> dict[str, LineRecord]:
    """``lines.csv``: every ``Line.*`` element, by lower-case name."""
    tab = read_table(folder, "lines.csv", ["name", "from_bus", "to_bus", "phases", "length", "length_unit",
                                           "linecode", "is_switch", "normally_open"])
    tab.unique("name")
    out: dict[str, LineRecord] = {}
    for row, rec in tab:
        name = tab.text(row, rec, "name")
        fb, tb = bus(tab, row, rec, "from_bus"), bus(tab, row, rec, "to_bus")
        nph = _nodes_count(tab, row, rec, "phases")
        unit = tab.text(row, rec, "length_unit", _LENGTH_TO_KM)
        length_km = tab.float(row, rec, "length") * _LENGTH_TO_KM[unit]
        if length_km < 0:
            raise tab.error(row, "length must be non-negative")
        if length_km > max_length_km:
            raise tab.error(row, f"length {length_km:.4g} km is longer than {max_length_km:g} km (the bound for one "
                                 "line; check the value and its length_unit)")
        is_switch = tab.bool(row, rec, "is_switch")
        code = (rec.get("linecode") or "").strip()
        if code:
            if code.lower() not in codes:
                raise tab.error(row, f"unknown linecode {code!r} (not in linecodes.csv)")
            lc = codes[code.lower()]
            r_km, x_km, c_nf_mi = lc.r1_ohm_per_km, lc.x1_ohm_per_km, lc.c_nf_per_mi
        else:
            per_km = _LENGTH_TO_KM[unit] or 1.0
            r_km = tab.float(row, rec, "r1_ohm_per_length_unit", 0.0) / per_km
            x_km = tab.float(row, rec, "x1_ohm_per_length_unit", 0.0) / per_km
            c_nf_mi = 0.0
        amps = tab.float(row, rec, "ampacity_a", settings.line_ampacity_a) if "ampacity_a" in rec \
            else settings.line_ampacity_a
        out[name.lower()] = LineRecord(row, name, fb, tb, nph, length_km, is_switch, tab.bool(row, rec, "normally_open"),
                                       r_km, x_km, (not is_switch) and c_nf_mi > UNDERGROUND_NF_PER_MI, amps)
    return out


def read_transformers(folder: Path, bus: _BusRef) -> dict[str, TransformerRecord]:
    """``transformers.csv`` with the published taps of ``regulators.csv`` (both optional), by lower-case name."""
    out: dict[str, TransformerRecord] = {}
    tab = read_table(folder, "transformers.csv", ["name", "is_regulator", "bus1", "bus2", "kv1", "kv2", "kva1",
                                                  "pct_r1", "pct_r2", "xhl_pct"], optional=True)
    if tab is not None:
        tab.unique("name")
        for row, rec in tab:
            kva = tab.float(row, rec, "kva1")
            if kva <= 0:
                raise tab.error(row, "kva1 must be positive")
            out[tab.text(row, rec, "name").lower()] = TransformerRecord(
                row, bus(tab, row, rec, "bus1"), bus(tab, row, rec, "bus2"), kva, tab.float(row, rec, "kv1"),
                tab.bool(row, rec, "is_regulator"), tab.float(row, rec, "pct_r1") + tab.float(row, rec, "pct_r2"),
                tab.float(row, rec, "xhl_pct"))
    rtab = read_table(folder, "regulators.csv", ["name", "transformer", "published_tap_pu"], optional=True)
    if rtab is not None:
        rtab.unique("name")
        for row, rec in rtab:
            xf = rtab.text(row, rec, "transformer").lower()
            if xf not in out:
                raise rtab.error(row, f"unknown transformer {rec['transformer']!r} (not in transformers.csv)")
            old = out[xf]
            out[xf] = TransformerRecord(old.row, old.bus1, old.bus2, old.kva, old.kv1, old.is_regulator, old.r_pct,
                                        old.x_pct, rtab.float(row, rec, "published_tap_pu", 1.0))
    return out


def _read_branch_rows(folder: Path, bus: _BusRef, lines: dict[str, LineRecord],
                      xfs: dict[str, TransformerRecord]) -> tuple[Table, dict[str, list[_BranchRow]]]:
    """``branches.csv`` rows resolved and grouped (rows sharing a ``bank`` form one group), in file order."""
    tab = read_table(folder, "branches.csv", ["element", "element_type", "from_bus", "to_bus", "phases",
                                              "normally_open"])
    tab.unique("element")
    groups: dict[str, list[_BranchRow]] = {}
    for row, rec in tab:
        element = tab.text(row, rec, "element")
        kind = tab.text(row, rec, "element_type", BRANCH_KINDS)
        fb, tb = bus(tab, row, rec, "from_bus"), bus(tab, row, rec, "to_bus")
        if fb.name == tb.name:
            raise tab.error(row, f"branch {element!r} connects bus {fb.name!r} to itself")
        short = element.split(".", 1)[-1]
        if kind in ("line", "switch"):
            info = lines.get(short.lower())
            if info is None:
                raise tab.error(row, f"element {element!r} has no row in lines.csv")
            if (kind == "switch") != info.is_switch:
                raise tab.error(row, f"element {element!r} is '{kind}' here but is_switch={info.is_switch} in lines.csv")
        else:
            info = xfs.get(short.lower())
            if info is None:
                raise tab.error(row, f"element {element!r} has no row in transformers.csv")
            if (kind == "regulator") != info.is_regulator:
                raise tab.error(row, f"element {element!r} is '{kind}' here but is_regulator={info.is_regulator} "
                                     "in transformers.csv")
        bank = (rec.get("bank") or "").strip()
        key = f"bank:{bank.lower()}" if bank else element
        groups.setdefault(key, []).append(_BranchRow(row, element, kind, fb, tb, tab.int(row, rec, "phases"),
                                                     tab.bool(row, rec, "normally_open"), info, bank))
    return tab, groups


def _branch_of(tab: Table, members: list[_BranchRow]) -> Branch:
    """One :class:`Branch` of the balanced equivalent from a row (or the rows of a bank)."""
    m0 = members[0]
    for m in members[1:]:
        if (m.from_bus.name, m.to_bus.name, m.kind) != (m0.from_bus.name, m0.to_bus.name, m0.kind):
            raise tab.error(m.row, f"bank {m0.bank!r} members must share kind and buses ({m0.element!r} differs)")
    fb, info = m0.from_bus, m0.info
    z_base = (fb.kv_ll ** 2) * 1000.0 / S_BASE_KVA  # ohm
    short = m0.element.split(".", 1)[-1]
    if m0.kind in ("line", "switch"):
        scale_ph = 3.0 / m0.n_phases
        r_pu = info.r_ohm_per_km * info.length_km * scale_ph / z_base
        x_pu = info.x_ohm_per_km * info.length_km * scale_ph / z_base
        rating = m0.n_phases * (fb.kv_ll / math.sqrt(3.0)) * info.ampacity_a
        return Branch(short, m0.kind, fb.name, m0.to_bus.name, m0.n_phases, m0.normally_open, info.length_km,
                      info.underground, r_pu, x_pu, rating, 1.0, (m0.element,))
    # The equivalent carries the bank's whole flow, shared by its units: on the base of the summed
    # unit kVA, %z gives the same relative drop as each unit carrying its phase.
    kva_eq = sum(m.info.kva for m in members)
    n_units = sum(m.n_phases for m in members)
    r_pu = info.r_pct / 100.0 * S_BASE_KVA / kva_eq
    x_pu = info.x_pct / 100.0 * S_BASE_KVA / kva_eq
    tap = float(np.mean([m.info.tap_pu for m in members]))
    return Branch(m0.bank if m0.bank else short, m0.kind, fb.name, m0.to_bus.name,
                  max(m0.n_phases, n_units if m0.bank else m0.n_phases), m0.normally_open, 0.0, False, r_pu, x_pu,
                  kva_eq, tap, tuple(m.element for m in members))


def _check_radial(tab: Table, buses: tuple[Bus, ...], source: str, groups: dict[str, list[_BranchRow]],
                  branches: list[Branch]) -> None:
    """The normal state (normally-open switches open) must be a tree that reaches every bus.

    A union-find forest decides (linear in the feeder size; a path search per branch was quadratic,
    seconds on IEEE 8500); the path of the loop is searched only to report it.
    """
    g = nx.Graph()
    g.add_nodes_from(b.name for b in buses)
    root = {b.name: b.name for b in buses}

    def find(x: str) -> str:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    for members, br in zip(groups.values(), branches):
        if br.normally_open:
            continue
        a, b = find(br.from_bus), find(br.to_bus)
        if a == b:
            path = nx.shortest_path(g, br.from_bus, br.to_bus)
            others = [g.edges[a, b]["name"] for a, b in zip(path[:-1], path[1:])]
            hint = ("mark a tie switch normally_open=true" if br.kind in ("line", "switch")
                    else "two elements in parallel between the same buses must be one branch: give them one "
                         "'bank', or drop the jumper")
            raise tab.error(members[0].row, f"branch {br.name!r} ({br.from_bus}-{br.to_bus}) closes a loop with "
                                            f"{', '.join(repr(o) for o in others)} (path {' - '.join(path)}): the "
                                            f"feeder is not radial in its normal state ({hint})")
        g.add_edge(br.from_bus, br.to_bus, name=br.name)
        root[a] = b
    src_root = find(source)
    unreached = [b.name for b in buses if find(b.name) != src_root]
    if unreached:
        raise tab.error(None, f"{len(unreached)} bus(es) are not connected to source {source!r} in the normal "
                              f"state: {', '.join(unreached[:8])}")


def read_branches(folder: Path, buses: tuple[Bus, ...], source: str, bus: _BusRef, lines: dict[str, LineRecord],
                  xfs: dict[str, TransformerRecord]) -> tuple[tuple[Branch, ...], set[str]]:
    """``branches.csv``: the topology (banks collapsed), checked radial; also the line names it uses."""
    tab, groups = _read_branch_rows(folder, bus, lines, xfs)
    branches = [_branch_of(tab, members) for members in groups.values()]
    _check_radial(tab, buses, source, groups, branches)
    used = {m.element.split(".", 1)[-1].lower() for ms in groups.values() for m in ms if m.kind in ("line", "switch")}
    return tuple(branches), used


def read_loads(folder: Path, bus: _BusRef, settings: FeederSettings, max_kw: float) -> tuple[Load, ...]:
    """``loads.csv`` with the critical tags of ``critical_loads.csv`` (optional)."""
    tab = read_table(folder, "loads.csv", ["name", "bus", "kw", "kvar"])
    tab.unique("name")
    crit: dict[str, str] = {}
    ktab = read_table(folder, "critical_loads.csv", ["load", "facility"], optional=True)
    load_names = {(r.get("name") or "").strip().lower() for r in tab.rows}
    if ktab is not None:
        ktab.unique("load")
        for row, rec in ktab:
            nm = ktab.text(row, rec, "load")
            if nm.lower() not in load_names:
                raise ktab.error(row, f"unknown load {nm!r} (not in loads.csv)")
            crit[nm.lower()] = ktab.text(row, rec, "facility")
    loads = []
    for row, rec in tab:
        name = tab.text(row, rec, "name")
        kw = tab.float(row, rec, "kw")
        if kw < 0:
            raise tab.error(row, "kw must be non-negative")
        kvar = tab.float(row, rec, "kvar")
        for col, v in (("kw", kw), ("kvar", kvar)):
            if abs(v) > max_kw:
                raise tab.error(row, f"{col} = {v:.4g} is beyond {max_kw:g} (a distribution load; check the unit)")
        cust = tab.int(row, rec, "customers", max(1, round(kw * settings.customers_per_kw))) \
            if "customers" in rec else max(1, int(round(kw * settings.customers_per_kw)))
        loads.append(Load(name, bus(tab, row, rec, "bus").name, kw, kvar, cust, name.lower() in crit,
                          crit.get(name.lower(), "")))
    return tuple(loads)


def read_capacitors(folder: Path, bus: _BusRef) -> tuple[Capacitor, ...]:
    """``capacitors.csv`` (optional)."""
    tab = read_table(folder, "capacitors.csv", ["name", "bus", "kvar"], optional=True)
    if tab is None:
        return ()
    tab.unique("name")
    return tuple(Capacitor(tab.text(row, rec, "name"), bus(tab, row, rec, "bus").name, tab.float(row, rec, "kvar"))
                 for row, rec in tab)


def read_protection(folder: Path, branches: tuple[Branch, ...], buses: tuple[Bus, ...], source: str,
                    scheme: str = "sectionalizing") -> tuple[ProtectiveDevice, ...]:
    """``protection.csv``, or the default scheme (:func:`derive_protection`) when it is absent.

    Columns ``device, branch, kind`` (+ ``remote``, ``scheme``, ``normally_open``). ``kind`` is a
    protective device (``breaker``, ``recloser``, ``fuse``) on a line or transformer, or ``switch``:
    a load-break switch on a line (or, on a switch branch of branches.csv, its ``remote`` flag).
    With ``scheme="published"`` the rows of scheme ``sectionalizing`` (added devices) are left out.
    """
    tab = read_table(folder, "protection.csv", ["device", "branch", "kind"], optional=True)
    if tab is None:
        return tuple(derive_protection(branches, {b.name: b for b in buses}, source))
    by_name = {b.name.lower(): b for b in branches}
    for b in branches:
        for el in b.elements:
            by_name.setdefault(el.lower(), b)
            by_name.setdefault(el.split(".", 1)[-1].lower(), b)
    tab.unique("device")
    devices, used = [], set()
    for row, rec in tab:
        br = by_name.get(tab.text(row, rec, "branch").lower())
        if br is None:
            raise tab.error(row, f"unknown branch {rec['branch']!r} (not in branches.csv)")
        kind = tab.text(row, rec, "kind", PROTECTION_KINDS)
        if br.kind == "switch" and kind != "switch":
            raise tab.error(row, f"branch {br.name!r} is a switch; protective devices sit on lines or transformers")
        if kind == "switch" and br.kind not in ("line", "switch"):
            raise tab.error(row, f"a load-break switch sits on a line; branch {br.name!r} is a {br.kind}")
        if br.name in used:
            raise tab.error(row, f"branch {br.name!r} already has a device")
        used.add(br.name)
        sch = tab.text(row, rec, "scheme", PROTECTION_SCHEMES) if (rec.get("scheme") or "").strip() else "published"
        if scheme == "published" and sch != "published":
            continue
        devices.append(ProtectiveDevice(tab.text(row, rec, "device"), br.name, kind,
                                        tab.bool(row, rec, "remote", False), sch,
                                        tab.bool(row, rec, "normally_open", False)))
    if not any(d.kind == "breaker" for d in devices):
        raise tab.error(None, "no feeder breaker: one row needs kind=breaker")
    return tuple(devices)


def derive_protection(branches: Iterable[Branch], buses: dict[str, Bus], source: str) -> list[ProtectiveDevice]:
    """The default protection scheme when a folder has no ``protection.csv``.

    A feeder breaker on the first branch out of the source (SCADA-controlled, ``remote``, as a
    substation breaker is), a fuse on every lateral tap (a line with fewer phases than its
    from-bus) and on every distribution transformer.
    """
    devices = []
    first = True
    for br in branches:
        if br.kind == "switch":
            continue
        if first and br.from_bus == source:
            devices.append(ProtectiveDevice("CB1", br.name, "breaker", remote=True))
            first = False
        elif br.kind == "line" and br.n_phases < buses[br.from_bus].n_phases:
            devices.append(ProtectiveDevice(f"F_{br.name}", br.name, "fuse"))
        elif br.kind == "transformer" and br.from_bus != source:
            devices.append(ProtectiveDevice(f"F_{br.name}", br.name, "fuse"))
    if first:
        raise FeederFormatError("branches.csv", None, f"no branch leaves source bus {source!r}")
    return devices


def read_depots(folder: Path, buses: tuple[Bus, ...], max_offset_km: float) -> tuple[Depot, ...]:
    """``depots.csv`` (optional; km in the territory frame), else three depots around the feeder."""
    tab = read_table(folder, "depots.csv", ["name", "x_km", "y_km"], optional=True)
    xy = np.array([[b.x_km, b.y_km] for b in buses])
    lo, hi = xy.min(0), xy.max(0)
    if tab is None:
        mid = (lo + hi) / 2
        return (Depot("D1", lo[0] - 0.8, mid[1]), Depot("D2", hi[0] + 0.8, mid[1]), Depot("D3", mid[0], lo[1] - 0.8))
    tab.unique("name")
    depots = []
    for r, rec in tab:
        d = Depot(tab.text(r, rec, "name"), tab.float(r, rec, "x_km"), tab.float(r, rec, "y_km"))
        out = max(lo[0] - d.x_km, d.x_km - hi[0], lo[1] - d.y_km, d.y_km - hi[1], 0.0)
        if out > max_offset_km:
            raise tab.error(r, f"depot {d.name!r} at ({d.x_km:g}, {d.y_km:g}) km lies {out:.4g} km outside the feeder's "
                               f"territory (at most {max_offset_km:g} km allowed)")
        depots.append(d)
    if not depots:
        raise tab.error(None, "no depots: at least one row is required")
    return tuple(depots)


# ===================================================================== assembly

#: bounds on sizes derived from a folder (each keeps memory bounded; a larger value is an error)
MAX_LINE_KM = 1000.0
MAX_LOAD_KW = 1e6
MAX_COMPONENTS = 100_000
MAX_ROAD_NODES = 250_000
MIN_POLE_SPACING_M = 10.0
#: depots may lie at most this many territory widths outside the feeder's bounding box
MAX_DEPOT_OFFSET_ACROSS = 2.0
#: the default territory (:func:`default_territory_km`)
LINE_KM_PER_KM2 = 0.12
MIN_TERRITORY_KM = 6.0


def _check_sizes(folder: Path, lines: dict[str, LineRecord], used: set[str], settings: FeederSettings) -> None:
    """Refuse folders whose derived components or road grid would be unreasonably large; warn on unused lines."""
    spacing_km = settings.pole_spacing_m / 1000.0
    poles = sum(max(1, int(round(ln.length_km / spacing_km))) for ln in lines.values()
                if not ln.is_switch and not ln.underground)
    if poles > MAX_COMPONENTS:
        raise FeederFormatError(folder / "lines.csv", None, f"{poles} pole components at pole_spacing_m = "
                                f"{settings.pole_spacing_m:g} (at most {MAX_COMPONENTS}); check the lengths and units")
    across = settings.territory_across_km * (1 + 2 * MAX_DEPOT_OFFSET_ACROSS)
    nodes = (across / max(0.2, settings.road_spacing_km or settings.territory_across_km / 10.0) + 3) ** 2
    if nodes > MAX_ROAD_NODES:
        raise FeederFormatError(folder / "settings.csv", None, f"the road grid would have about {nodes:.0f} nodes "
                                f"(at most {MAX_ROAD_NODES}); raise road_spacing_km or lower territory_across_km")
    unused = sorted((ln.row, ln.name) for key, ln in lines.items() if key not in used)
    if unused:
        shown = ", ".join(f"row {r} ({n})" for r, n in unused[:8]) + (" ..." if len(unused) > 8 else "")
        warnings.warn(f"{folder / 'lines.csv'}: {len(unused)} row(s) not used by branches.csv are ignored: {shown}",
                      FeederWarning, stacklevel=3)


def _check_intact_feasible(feeder: Feeder) -> None:
    """Warn (with the worst bus and branch) when the intact feeder violates the default limits."""
    res = lindistflow(feeder)
    problems = res.violations(DEFAULT_LIMITS)
    if problems:
        warnings.warn(f"{feeder.folder}: the intact feeder violates the default power-flow limits under LinDistFlow "
                      f"({'; '.join(problems[:2])}{'; ...' if len(problems) > 2 else ''}). Switching and re-fusing "
                      "that energize more of it are masked unless they make no violation worse (SimConfig "
                      "limit_rule); repairs are not limited. Set regulator taps in regulators.csv or pass other PowerFlowLimits.",
                      FeederWarning, stacklevel=3)


def load_folder(folder: Path, protection: str | None = None) -> Feeder:
    """Read a feeder folder (no caching; :func:`load_feeder` caches).

    ``protection``: ``"sectionalizing"`` (every device of protection.csv, the default) or
    ``"published"`` (only the published devices); None takes the ``protection`` setting.
    """
    settings = read_settings(folder)
    if protection is not None:
        if protection not in PROTECTION_SCHEMES:
            raise ValueError(f"protection = {protection!r}: choose one of {', '.join(PROTECTION_SCHEMES)}")
        settings = replace(settings, protection=protection)
    raw_buses, source = read_buses(folder)
    bus = _BusRef(raw_buses)
    lines = read_lines(folder, bus, read_linecodes(folder), settings, MAX_LINE_KM)
    branches, used = read_branches(folder, raw_buses, source, bus, lines, read_transformers(folder, bus))
    if not settings.territory_across_km:
        settings = replace(settings, territory_across_km=default_territory_km(sum(ln.length_km for ln in lines.values())))
    _check_sizes(folder, lines, used, settings)
    buses = scale_buses(raw_buses, settings.territory_across_km)
    feeder = Feeder(settings.name, buses, branches, read_loads(folder, bus, settings, MAX_LOAD_KW),
                    read_capacitors(folder, bus), read_protection(folder, branches, buses, source, settings.protection),
                    read_depots(folder, buses, MAX_DEPOT_OFFSET_ACROSS * settings.territory_across_km), settings,
                    source, str(folder))
    _check_intact_feasible(feeder)
    return feeder


class FeederWarning(UserWarning):
    """A feeder folder loads, but something in it is probably not what its author meant."""


def _data_root() -> Path:
    return Path(str(resources.files("marl_restore.grid") / "data"))


def builtin_feeders() -> tuple[str, ...]:
    """Names of the feeders shipped in ``marl_restore/grid/data`` (CSV folders and OpenDSS feeder folders)."""
    return tuple(sorted(p.name for p in _data_root().iterdir()
                        if p.is_dir() and ((p / "buses.csv").is_file() or (p / SOURCE_FILE).is_file())))


def _stamps(folder: Path) -> tuple:
    """What identifies a folder's content: each file's name, size and modification time."""
    out = []
    for p in sorted(folder.iterdir()):
        if p.is_file():
            st = p.stat()
            out.append((p.name, st.st_size, st.st_mtime_ns))
    return tuple(out)


@functools.lru_cache(maxsize=16)
def _load_cached(folder: str, stamps: tuple, protection: str | None) -> Feeder:
    return load_folder(Path(folder), protection)


def load_feeder(name_or_path: str | Path | Feeder, protection: str | None = None) -> Feeder:
    """Load a built-in feeder by name (``"ieee13"``, ``"ieee123"``, ``"ieee8500"``), a feeder folder
    or an OpenDSS master file (``"path/to/Master.dss"``).

    A built-in name always means the built-in feeder (a folder of that name in the working
    directory is ``./ieee13``). Loaded feeders are cached per folder until one of its files changes.
    An OpenDSS circuit (a ``.dss`` file, or a folder with ``opendss.csv`` and no feeder tables) is
    imported once into a cached feeder folder (:mod:`marl_restore.grid.opendss`) and read from it.
    ``protection="published"`` keeps only the published protective devices and switches (the
    library's 0.2 model); the default is the feeder's ``protection`` setting (``sectionalizing``).

    Raises:
        FeederFormatError: the folder is malformed (the message names file, row and problem), or
            the OpenDSS circuit does not compile, has no source or is not radial.
        FileNotFoundError: neither a built-in name nor an existing folder or ``.dss`` file.
    """
    if isinstance(name_or_path, Feeder):
        if protection is not None and protection != name_or_path.settings.protection:
            return load_feeder(name_or_path.folder, protection)
        return name_or_path
    text = str(name_or_path)
    if text.lower() in builtin_feeders():
        folder = _data_root() / text.lower()
    else:
        folder = Path(text)
        if not folder.is_dir() and not (folder.is_file() and folder.suffix.lower() == ".dss"):
            raise FileNotFoundError(f"feeder {text!r} is neither a built-in feeder ({', '.join(builtin_feeders())}) "
                                    "nor a folder nor an OpenDSS .dss file")
    folder = resolve_feeder_path(folder.resolve())
    return _load_cached(str(folder), _stamps(folder), protection)
