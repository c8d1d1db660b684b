"""From a read OpenDSS circuit to the tables of a feeder folder (``docs/feeder_format.md``).

The modelling decisions of the importer live here, each one written to the folder's
``IMPORT.md`` when it applies:

* **Secondaries.** A transformer whose low-voltage side is below 1 kV and feeds a network of
  its own (at least one line, no other transformer, switch or source below it) is a service
  transformer: by default it and its secondary (triplex) network collapse onto its primary bus,
  and the loads behind it move there (``loads.csv`` keeps ``service_transformer`` and the
  original ``dss_bus``). The folder format then gives that bus a service-transformer component.
  A transformer feeding loads directly on its LV bus (IEEE 13's XFM1) stays a branch.
  ``keep_secondaries=True`` keeps every transformer and secondary line.
* **Lines.** Impedances are the per-length phase matrices OpenDSS computed for each line: through
  its linecode when the linecode gives the same matrices (in the linecode's units), otherwise through
  a linecode of its own named ``line.NAME``; switches carry ``r1``/``x1``. ``ampacity_a`` is the
  line's ``NormAmps`` and ``emergency_ampacity_a`` its ``EmergAmps``. A non-switch line without a
  length unit (``units=none``) is read in km. Lengths in in/cm/mm are written in m.
* **Switches.** ``switch=yes`` lines and lines under a SwtControl; a disabled switch line, a line
  with an open terminal or a SwtControl whose normal state is open is normally open.
* **Series reactors** are lines of 1 m with the reactor's impedance.
* **Regulators.** Transformers under a RegControl; their tap is the snapshot solution's
  (``published_tap_pu`` = winding-2 tap / winding-1 tap); a bank is the transformers' ``bank``.
* **Capacitors** are written with the kvar in service after the snapshot solution.
* **Protection.** Fuses, reclosers and relays (a relay opens a breaker) on the element they
  switch, plus a feeder breaker on the first branch out of the source when none is defined; with
  none defined at all, no ``protection.csv`` is written and the folder default applies.
* **Coordinates.** ``BusCoords`` of each bus; a bus without them is placed at the mean of its
  neighbours that have them (repeated outwards). With no coordinates at all the import is refused
  unless ``layout="tree"`` (a layered drawing of the radial tree).
"""

from __future__ import annotations

import csv
import io
import math
import sys
from collections import deque
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..io import FeederFormatError
from .extract import UNIT_NAMES, DssCircuit

__all__ = ["FeederTables", "build_tables", "SIDECAR_FILES", "LV_KV"]

#: low-voltage threshold (kV line to line) of a service transformer's secondary side
LV_KV = 1.0
#: the largest secondary network (buses) collapsed behind one service transformer
MAX_SECONDARY_BUSES = 500
#: assumption files a sidecar folder may supply (settings.csv is merged by key, the others replace)
SIDECAR_FILES = ("settings.csv", "critical_loads.csv", "depots.csv", "protection.csv")
_TO_M = {6: 0.0254, 7: 0.01, 8: 0.001}
_UNIT_KM = {"ft": 0.0003048, "kft": 0.3048, "mi": 1.609344, "km": 1.0, "m": 0.001, "none": 0.0}


@dataclass
class FeederTables:
    """The CSV tables of a feeder folder: file name -> (columns, rows), plus the import notes."""

    tables: dict[str, tuple[list[str], list[dict]]] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    def rows(self, name: str) -> list[dict]:
        return self.tables[name][1] if name in self.tables else []

    def text(self, name: str) -> str:
        cols, rows = self.tables[name]
        buf = io.StringIO()
        w = csv.DictWriter(buf, cols, extrasaction="ignore", lineterminator="\n")
        w.writeheader()
        for r in rows:
            w.writerow({k: _fmt(v) for k, v in r.items()})
        return buf.getvalue()

    def write(self, folder: str | Path) -> Path:
        """Write every table (and ``IMPORT.md``) into ``folder`` (created)."""
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        for name in self.tables:
            (folder / name).write_text(self.text(name), encoding="utf-8")
        lines = ["# Imported from OpenDSS", "", "Decisions and approximations of the importer "
                 "(see marl_restore/grid/opendss/tables.py):", ""]
        lines += [f"- {n}" for n in self.notes] or ["- none"]
        (folder / "IMPORT.md").write_text("\n".join(lines) + "\n", encoding="utf-8")
        return folder


def _fmt(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if v == int(v) and abs(v) < 1e15:
            return str(int(v))
        return f"{v:.10g}"
    if isinstance(v, (tuple, list)):
        return ".".join(str(x) for x in v)
    return "" if v is None else str(v)


def _lower(mat: tuple[float, ...], scale: float = 1.0) -> str:
    n = int(round(math.sqrt(len(mat))))
    m = np.asarray(mat, float).reshape(n, n) * scale
    return "|".join(" ".join(f"{m[i, j]:.10g}" for j in range(i + 1)) for i in range(n))


def _seq(mat: tuple[float, ...]) -> float:
    """Positive-sequence value as the folder loader computes it (z1 for 3 phases, self otherwise)."""
    n = int(round(math.sqrt(len(mat))))
    if n == 0:
        return 0.0
    m = np.asarray(mat, float).reshape(n, n)
    if n == 3:
        return float(np.mean(np.diag(m)) - np.mean(m[~np.eye(3, dtype=bool)]))
    return float(np.mean(np.diag(m)))


def _self(mat: tuple[float, ...]) -> float:
    n = int(round(math.sqrt(len(mat))))
    return float(np.mean(np.diag(np.asarray(mat, float).reshape(n, n)))) if n else 0.0


def _close(a: float, b: float) -> bool:
    return abs(a - b) <= 1e-6 * max(abs(a), abs(b), 1e-12)


# ===================================================================== secondaries

def _collapse_secondaries(ckt: DssCircuit, keep: bool) -> tuple[set[str], set[str], dict[str, tuple[str, str]], int]:
    """``(dropped_buses, dropped_elements, moved, n_transformers)``; ``moved`` maps a dropped bus
    (lower case) to ``(primary bus, service transformer)``."""
    if keep:
        return set(), set(), {}, 0
    kv = {b.name.lower(): b.kv_ll for b in ckt.buses.values()}
    adj: dict[str, list[tuple[str, object]]] = {}
    for br in ckt.branches:
        a, b = br.bus1.lower(), br.bus2.lower()
        adj.setdefault(a, []).append((b, br))
        adj.setdefault(b, []).append((a, br))
    source = ckt.source_bus.lower()
    dropped_b: set[str] = set()
    dropped_e: set[str] = set()
    moved: dict[str, tuple[str, str]] = {}
    n_xf = 0
    for br in ckt.branches:
        if br.kind != "transformer":
            continue
        hv, lv = br.bus1.lower(), br.bus2.lower()
        if kv.get(lv, 99.0) >= LV_KV or kv.get(hv, 0.0) < LV_KV or lv in dropped_b:
            continue
        seen, elems, ok, has_line = {lv}, set(), True, False
        queue = deque([lv])
        while queue and ok:
            x = queue.popleft()
            for y, e in adj.get(x, ()):
                if e is br:
                    continue
                if e.kind != "line" or y == source or kv.get(y, 0.0) >= LV_KV:
                    ok = False
                    break
                has_line = True
                elems.add(e.element)
                if y not in seen:
                    seen.add(y)
                    queue.append(y)
            if len(seen) > MAX_SECONDARY_BUSES:
                ok = False
        if not ok or not has_line:
            continue
        n_xf += 1
        dropped_e.add(br.element)
        dropped_e |= elems
        for b in seen:
            dropped_b.add(b)
            moved[b] = (br.bus1, br.name)
    return dropped_b, dropped_e, moved, n_xf


# ===================================================================== coordinates

def _fill_coordinates(names: list[str], xy: dict[str, tuple[float, float]], edges: list[tuple[str, str]],
                      source: str, layout: str, master: Path) -> tuple[dict[str, tuple[float, float]], int]:
    adj: dict[str, list[str]] = {n: [] for n in names}
    for a, b in edges:
        adj[a].append(b)
        adj[b].append(a)
    if not xy:
        if layout != "tree":
            raise FeederFormatError(master, None, "no bus has coordinates (BusCoords): give a coordinates file "
                                                  "(--buscoords FILE) or ask for a drawn layout (--layout tree)")
        return _tree_layout(names, adj, source), len(names)
    out = dict(xy)
    missing = [n for n in names if n not in out]
    filled = 0
    while missing:
        progress = []
        for n in missing:
            pts = [out[m] for m in adj[n] if m in out]
            if pts:
                progress.append((n, (float(np.mean([p[0] for p in pts])), float(np.mean([p[1] for p in pts])))))
        if not progress:
            cx = float(np.mean([p[0] for p in out.values()]))
            cy = float(np.mean([p[1] for p in out.values()]))
            progress = [(n, (cx, cy)) for n in missing]
        for n, p in progress:
            out[n] = p
        filled += len(progress)
        done = {n for n, _ in progress}
        missing = [n for n in missing if n not in done]
    return out, filled


def _tree_layout(names: list[str], adj: dict[str, list[str]], source: str) -> dict[str, tuple[float, float]]:
    """A layered drawing: depth from the source downwards, leaves side by side (unit spacing)."""
    order, parent = [source], {source: None}
    queue = deque([source])
    while queue:
        x = queue.popleft()
        for y in sorted(adj[x]):
            if y not in parent:
                parent[y] = x
                order.append(y)
                queue.append(y)
    kids: dict[str, list[str]] = {n: [] for n in order}
    for n in order[1:]:
        kids[parent[n]].append(n)
    pos: dict[str, tuple[float, float]] = {}
    depth = {source: 0}
    for n in order[1:]:
        depth[n] = depth[parent[n]] + 1
    leaf = [0.0]

    def place(n: str) -> float:  # iterative post-order would avoid recursion; depth is small per feeder
        if not kids[n]:
            x = leaf[0]
            leaf[0] += 1.0
        else:
            xs = [place(k) for k in kids[n]]
            x = 0.5 * (xs[0] + xs[-1])
        pos[n] = (x, -float(depth[n]))
        return x

    old = sys.getrecursionlimit()
    sys.setrecursionlimit(max(old, 4 * len(order) + 100))
    try:
        place(source)
    finally:
        sys.setrecursionlimit(old)
    for n in names:  # unreached buses (the loader refuses them later) sit at the origin
        pos.setdefault(n, (0.0, 0.0))
    return pos


# ===================================================================== tables

def build_tables(ckt: DssCircuit, *, keep_secondaries: bool = False, layout: str = "error") -> FeederTables:
    """The feeder-folder tables of ``ckt`` (see the module docstring)."""
    out = FeederTables(notes=list(ckt.notes))
    notes = out.notes
    if not ckt.converged:
        raise FeederFormatError(ckt.master, None, "the OpenDSS snapshot solution did not converge (regulator taps "
                                                  "and capacitor states are taken from it); raise max_iterations")
    dropped_b, dropped_e, moved, n_xf = _collapse_secondaries(ckt, keep_secondaries)
    if n_xf:
        notes.append(f"{n_xf} service transformers and their secondary networks ({len(dropped_b)} buses, "
                     f"{len(dropped_e) - n_xf} lines) collapsed onto their primary buses")

    # ---- SwtControls make switches; protective devices collect
    swt = {dv.element.lower(): dv for dv in ckt.devices if dv.cls == "SwtControl"}
    branches = _merge_phases([br for br in ckt.branches if br.element not in dropped_e], notes)
    for br in branches:
        dv = swt.get(br.element.lower())
        if dv is not None and br.kind in ("line", "switch"):
            br.kind = "switch"
            br.normally_open = br.normally_open or dv.normally_open
            br.note = f"switched by SwtControl.{dv.name}"

    # ---- buses
    used = {ckt.source_bus.lower()}
    for br in branches:
        used.add(br.bus1.lower())
        used.add(br.bus2.lower())
    bus_list = [b for low, b in ckt.buses.items() if low not in dropped_b and low in used]
    names = [b.name for b in bus_list]
    xy = {b.name: (b.x, b.y) for b in bus_list if b.has_coords}
    edges = [(br.bus1, br.bus2) for br in branches if br.bus1 in set(names) and br.bus2 in set(names)]
    pos, filled = _fill_coordinates(names, xy, edges, ckt.source_bus, layout, ckt.master)
    if filled and xy:
        notes.append(f"{filled} bus(es) without coordinates placed at the mean of their neighbours")
    elif filled:
        notes.append(f"no coordinates in the circuit: all {filled} buses placed by the tree layout")
    out.tables["buses.csv"] = (
        ["bus", "x", "y", "base_kv_ll", "nodes", "n_phases", "has_coords", "is_source"],
        [dict(bus=b.name, x=pos[b.name][0], y=pos[b.name][1], base_kv_ll=round(b.kv_ll, 6), nodes=b.nodes,
              n_phases=b.n_phases, has_coords=b.has_coords, is_source=b.name.lower() == ckt.source_bus.lower())
         for b in bus_list])

    # ---- lines, linecodes
    lc_rows: dict[str, dict] = {}
    line_rows, branch_rows = [], []
    line_names: set[str] = set()
    lc_cache: dict[str, dict] = {}
    synth = 0
    for br in branches:
        if br.kind not in ("line", "switch", "reactor"):
            continue
        if br.name.lower() in line_names:
            raise FeederFormatError(ckt.master, None, f"{br.element}: its name is also used by another line-like "
                                                      "element; the folder format needs unique line names")
        line_names.add(br.name.lower())
        row = dict(name=br.name, from_bus=br.bus1, to_bus=br.bus2, from_nodes=br.nodes1, to_nodes=br.nodes2,
                   phases=br.phases, is_switch=br.kind == "switch", normally_open=br.normally_open,
                   ampacity_a=br.norm_amps, emergency_ampacity_a=br.emerg_amps, note=br.note)
        if br.kind == "reactor":
            row.update(length=0.001, length_unit="km", linecode="", r1_ohm_per_length_unit=br.r_ohm / 0.001,
                       x1_ohm_per_length_unit=br.x_ohm / 0.001, note=f"series reactor {br.element} as a 1 m line")
        else:
            units = br.units
            if units == 0 and br.linecode.lower() in ckt.linecodes:  # no units on the line: its linecode's
                units = ckt.linecodes[br.linecode.lower()]["units"]
            br.units = units
            unit, length, scale = UNIT_NAMES.get(units, "none"), br.length, 1.0
            if units in _TO_M:
                unit, length, scale = "m", br.length * _TO_M[br.units], 1.0 / _TO_M[br.units]
            if unit == "none" and br.kind == "line":
                unit = "km"
                notes.append(f"{br.element}: OpenDSS reports no length unit (units=none): its length {br.length:g} "
                             "is read in km")
            if br.kind == "switch":
                row.update(length=length, length_unit=unit, linecode="",
                           r1_ohm_per_length_unit=_seq(br.rmatrix) * scale,
                           x1_ohm_per_length_unit=_seq(br.xmatrix) * scale)
            else:
                code = _matching_linecode(br, ckt, lc_cache, unit)
                if code is None:
                    code = f"line.{br.name}"
                    synth += 1
                    lc_rows[code.lower()] = dict(
                        name=code, nphases=br.phases, length_unit=unit, rmatrix_lower_ohm_per_length_unit=_lower(
                            br.rmatrix, scale), xmatrix_lower_ohm_per_length_unit=_lower(br.xmatrix, scale),
                        cmatrix_lower_nf_per_length_unit=_lower(br.cmatrix, scale), note=f"matrices of {br.element}")
                else:
                    lc_rows.setdefault(code.lower(), lc_cache[br.linecode.lower()]["row"])
                row.update(length=length, length_unit=unit, linecode=code)
        line_rows.append(row)
        branch_rows.append(dict(element=br.element, element_type="switch" if br.kind == "switch" else "line",
                                from_bus=br.bus1, to_bus=br.bus2, phases=br.phases, normally_open=br.normally_open,
                                bank=""))
    if synth:
        notes.append(f"{synth} line(s) without a matching linecode got one of their own (line.NAME)")
    out.tables["linecodes.csv"] = (["name", "nphases", "length_unit", "rmatrix_lower_ohm_per_length_unit",
                                    "xmatrix_lower_ohm_per_length_unit", "cmatrix_lower_nf_per_length_unit", "note"],
                                   list(lc_rows.values()))
    out.tables["lines.csv"] = (["name", "from_bus", "to_bus", "from_nodes", "to_nodes", "phases", "length",
                                "length_unit", "linecode", "r1_ohm_per_length_unit", "x1_ohm_per_length_unit",
                                "ampacity_a", "emergency_ampacity_a", "is_switch", "normally_open", "note"], line_rows)

    # ---- transformers, regulators
    xf_rows, reg_rows = [], []
    banks: dict[str, set[tuple[str, str, str]]] = {}
    for br in branches:
        if br.kind in ("transformer", "regulator") and br.bank:
            banks.setdefault(br.bank.lower(), set()).add((br.bus1.lower(), br.bus2.lower(), br.kind))
    for br in branches:
        if br.kind not in ("transformer", "regulator"):
            continue
        w1, w2 = br.windings[0], br.windings[1]
        bank = br.bank if br.bank and len(banks[br.bank.lower()]) == 1 else ""
        if br.bank and not bank:
            notes.append(f"{br.element}: bank {br.bank!r} members do not share buses; written without the bank")
        xf_rows.append(dict(name=br.name, bank=bank, is_regulator=br.kind == "regulator",
                            regcontrol=br.regcontrol["name"] if br.regcontrol else "", phases=br.phases,
                            windings=len(br.windings), bus1=w1["bus"], nodes1=w1["nodes"], bus2=w2["bus"],
                            nodes2=w2["nodes"], conn1=w1["conn"], conn2=w2["conn"], kv1=w1["kv"], kv2=w2["kv"],
                            kva1=w1["kva"], kva2=w2["kva"], pct_r1=w1["pct_r"], pct_r2=w2["pct_r"],
                            xhl_pct=br.xhl_pct, tap1=w1["tap"], tap2=w2["tap"]))
        if len(br.windings) > 2:
            notes.append(f"{br.element}: center-tapped service transformer written as 2 windings (H to X, xhl)")
        if br.kind == "transformer" and (w1["tap"] != 1.0 or w2["tap"] != 1.0):
            notes.append(f"{br.element}: fixed off-nominal taps ({w1['tap']:g}, {w2['tap']:g}) are not modelled")
        if br.regcontrol:
            rc = br.regcontrol
            reg_rows.append(dict(name=rc["name"], transformer=br.name, bank=bank, winding=rc["winding"],
                                 vreg_v_120base=rc["vreg"], band_v_120base=rc["band"], ptratio=rc["ptratio"],
                                 ctprim_a=rc["ctprim"], ldc_r_v=rc["ldc_r"], ldc_x_v=rc["ldc_x"],
                                 published_tap_pu=round(w2["tap"] / w1["tap"], 10),
                                 published_tap_source="OpenDSS snapshot solution (RegControl action)"))
        branch_rows.append(dict(element=br.element, element_type=br.kind, from_bus=br.bus1, to_bus=br.bus2,
                                phases=br.phases, normally_open=False, bank=bank))
    if reg_rows:
        notes.append(f"{len(reg_rows)} regulator tap(s) taken from the snapshot solution of the RegControls")
    out.tables["transformers.csv"] = (["name", "bank", "is_regulator", "regcontrol", "phases", "windings", "bus1",
                                       "nodes1", "bus2", "nodes2", "conn1", "conn2", "kv1", "kv2", "kva1", "kva2",
                                       "pct_r1", "pct_r2", "xhl_pct", "tap1", "tap2"], xf_rows)
    out.tables["regulators.csv"] = (["name", "transformer", "bank", "winding", "vreg_v_120base", "band_v_120base",
                                     "ptratio", "ctprim_a", "ldc_r_v", "ldc_x_v", "published_tap_pu",
                                     "published_tap_source"], reg_rows)
    out.tables["branches.csv"] = (["element", "element_type", "from_bus", "to_bus", "phases", "normally_open", "bank"],
                                  branch_rows)

    # ---- loads, capacitors
    bus_of = {b.name.lower(): b.name for b in bus_list}
    load_rows = []
    customers = any(ld.num_cust != 1 for ld in ckt.loads)
    for ld in ckt.loads:
        low = ld.bus.lower()
        primary, xfmr = moved.get(low, (ld.bus, ""))
        row = dict(name=ld.name, bus=bus_of.get(primary.lower(), primary), nodes=ld.nodes, phases=ld.phases,
                   connection=ld.conn, model=ld.model, kv_rated=ld.kv, kw=ld.kw, kvar=round(ld.kvar, 6),
                   vminpu=ld.vminpu, service_transformer=xfmr, dss_bus=ld.bus if xfmr else "")
        if customers:
            row["customers"] = max(1, ld.num_cust)
        load_rows.append(row)
    out.tables["loads.csv"] = (["name", "bus", "nodes", "phases", "connection", "model", "kv_rated", "kw", "kvar",
                                "vminpu", "service_transformer", "dss_bus"] + (["customers"] if customers else []),
                               load_rows)
    cap_rows = []
    for cp in ckt.capacitors:
        primary, _ = moved.get(cp.bus.lower(), (cp.bus, ""))
        cap_rows.append(dict(name=cp.name, bus=bus_of.get(primary.lower(), primary), nodes=cp.nodes, phases=cp.phases,
                             connection=cp.conn, kv_rated=cp.kv, kvar=cp.kvar, kvar_rated=cp.kvar_rated))
        if cp.kvar != cp.kvar_rated:
            notes.append(f"Capacitor.{cp.name}: {cp.kvar:g} of {cp.kvar_rated:g} kvar in service after the solution")
    out.tables["capacitors.csv"] = (["name", "bus", "nodes", "phases", "connection", "kv_rated", "kvar", "kvar_rated"],
                                    cap_rows)

    # ---- protection
    prot = _protection(ckt, branches, branch_rows, dropped_e, notes)
    if prot is not None:
        out.tables["protection.csv"] = (["device", "branch", "kind", "note"], prot)

    # ---- settings and the source
    out.tables["settings.csv"] = (["key", "value", "note"], [
        dict(key="name", value=ckt.name, note="the OpenDSS circuit name"),
        dict(key="source_v_pu", value=round(ckt.source_pu, 6), note="Vsource pu of the circuit"),
    ])
    return out


def _merge_phases(branches: list, notes: list[str]) -> list:
    """Single-phase elements side by side between the same two buses on different phases are one branch.

    Lines (e.g. the IEEE 8500 capacitor connectors CAP_1A/B/C) merge into one multi-phase line
    named after the first, with the block-diagonal matrices of the members (scaled to the first
    member's length); transformers without a ``bank`` get the first unit's name as their bank.
    """
    groups: dict[tuple, list] = {}
    order = []
    for br in branches:
        key = (frozenset((br.bus1.lower(), br.bus2.lower())), "line" if br.kind in ("line", "switch") else br.kind)
        if key not in groups:
            groups[key] = []
            order.append(key)
        groups[key].append(br)
    out = []
    for key in order:
        members = groups[key]
        if len(members) == 1:
            out.append(members[0])
            continue
        nodes = [n for m in members for n in m.nodes1]
        same_dir = all(m.bus1.lower() == members[0].bus1.lower() for m in members)
        if len(set(nodes)) != len(nodes) or not same_dir:
            out.extend(members)  # a real parallel path: the radiality check refuses it
            continue
        first = members[0]
        if key[1] == "line" and first.kind in ("line", "switch"):
            mats = []
            for attr in ("rmatrix", "xmatrix", "cmatrix"):
                n = sum(m.phases for m in members)
                big = np.zeros((n, n))
                o = 0
                for m in members:
                    k = m.phases
                    f = (m.length / first.length) if first.length else 1.0
                    big[o:o + k, o:o + k] = np.asarray(getattr(m, attr), float).reshape(k, k) * f
                    o += k
                mats.append(tuple(big.ravel()))
            merged = replace(first, nodes1=tuple(nodes), nodes2=tuple(n for m in members for n in m.nodes2),
                             phases=sum(m.phases for m in members), rmatrix=mats[0], xmatrix=mats[1], cmatrix=mats[2],
                             linecode="", kind="switch" if any(m.kind == "switch" for m in members) else "line",
                             normally_open=first.normally_open,
                             note=f"phases of {', '.join(m.element for m in members)} merged")
            out.append(merged)
            notes.append(f"{', '.join(m.element for m in members)}: single-phase lines side by side, merged into "
                         f"one {merged.phases}-phase line {first.name}")
        else:
            for m in members:
                if not m.bank:
                    m.bank = first.name
            out.extend(members)
            if not first.bank or first.bank == first.name:
                notes.append(f"{', '.join(m.element for m in members)}: single-phase units side by side, "
                             f"written as bank {first.name}")
    return out


def _matching_linecode(br, ckt: DssCircuit, cache: dict, unit: str) -> str | None:
    """The line's linecode if the folder loader reads the same per-km sequence values from it."""
    low = br.linecode.lower()
    if not low or low not in ckt.linecodes:
        return None
    if low not in cache:
        lc = ckt.linecodes[low]
        u = lc["units"]
        lu, scale = UNIT_NAMES.get(u, "none"), 1.0
        if u in _TO_M:
            lu, scale = "m", 1.0 / _TO_M[u]
        r, x, c = lc["rmatrix"], lc["xmatrix"], lc["cmatrix"]
        cache[low] = dict(unit=lu, r=_seq(r) * scale, x=_seq(x) * scale, c=_self(c) * scale, row=dict(
            name=lc["name"], nphases=lc["nphases"], length_unit=lu,
            rmatrix_lower_ohm_per_length_unit=_lower(r, scale), xmatrix_lower_ohm_per_length_unit=_lower(x, scale),
            cmatrix_lower_nf_per_length_unit=_lower(c, scale), note=""))
    lc = cache[low]
    per_line = _UNIT_KM[unit] or 1.0
    per_code = _UNIT_KM[lc["unit"]] or 1.0
    scale_line = 1.0 / _TO_M[br.units] if br.units in _TO_M else 1.0
    # loader: value per km = code value / per_code; the engine's line value per line unit -> per km
    ok = (_close(lc["r"] / per_code, _seq(br.rmatrix) * scale_line / per_line)
          and _close(lc["x"] / per_code, _seq(br.xmatrix) * scale_line / per_line)
          and _close(lc["c"] / per_code, _self(br.cmatrix) * scale_line / per_line)
          and int(round(math.sqrt(len(br.rmatrix)))) == lc["row"]["nphases"])
    return lc["row"]["name"] if ok else None


def _protection(ckt: DssCircuit, branches, branch_rows, dropped_e: set[str], notes: list[str]) -> list[dict] | None:
    kinds = {"Fuse": "fuse", "Recloser": "recloser", "Relay": "breaker"}
    devs = [dv for dv in ckt.devices if dv.cls in kinds]
    if not devs:
        return None
    by_el = {br.element.lower(): br for br in branches}
    rows, used = [], set()
    for dv in devs:
        br = by_el.get(dv.element.lower())
        if br is None:
            why = "collapsed with a secondary" if dv.element in dropped_e else "not a branch of the feeder"
            notes.append(f"{dv.cls}.{dv.name} on {dv.element} left out ({why})")
            continue
        if br.kind == "switch":
            notes.append(f"{dv.cls}.{dv.name} left out: it acts on the switch {br.element} (devices sit on lines "
                         "or transformers)")
            continue
        key = br.bank if br.bank else br.name
        if key.lower() in used:
            notes.append(f"{dv.cls}.{dv.name} left out: {br.element} already has a protective device")
            continue
        used.add(key.lower())
        rows.append(dict(device=dv.name, branch=key, kind=kinds[dv.cls], note=f"{dv.cls}.{dv.name} in the circuit"))
    if not any(r["kind"] == "breaker" for r in rows):
        src = ckt.source_bus.lower()
        first = next((r for r in branch_rows if r["from_bus"].lower() == src and r["element_type"] != "switch"), None)
        if first is None:
            raise FeederFormatError(ckt.master, None, f"no branch leaves the source bus {ckt.source_bus!r}")
        key = first["bank"] or first["element"].split(".", 1)[1]
        rows = [r for r in rows if r["branch"].lower() != key.lower()]
        rows.insert(0, dict(device="CB1", branch=key, kind="breaker",
                            note="feeder breaker on the first branch out of the source (none in the circuit)"))
        notes.append(f"no relay in the circuit: a feeder breaker CB1 is placed on {key}")
    notes.append(f"{len(rows)} protective device(s) from the circuit's fuses, reclosers and relays")
    return rows
