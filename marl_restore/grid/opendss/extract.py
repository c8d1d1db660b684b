"""Reading a compiled OpenDSS circuit into plain records (no modelling decisions yet).

:func:`read_circuit` walks the engine once and returns a :class:`DssCircuit`: the source, every
bus with its base kV, nodes and coordinates, every power-delivery element (lines, switches,
transformers, regulators, series reactors), loads, capacitors and protective devices, with names
in the spelling of the circuit files (OpenDSS itself lower-cases them). Regulator taps and
capacitor states are those of the snapshot solution (RegControls and CapControls act in it).
What becomes of them in the feeder folder is decided in :mod:`.tables`.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import FeederFormatError
from .engine import CompiledCircuit, dss_error, element_error

__all__ = ["DssBus", "DssBranch", "DssLoad", "DssCapacitor", "DssDevice", "DssCircuit", "read_circuit",
           "UNIT_NAMES"]

#: OpenDSS length-unit codes (``Lines.Units``); in/cm/mm are converted to m by the tables
UNIT_NAMES = {0: "none", 1: "mi", 2: "kft", 3: "km", 4: "m", 5: "ft", 6: "in", 7: "cm", 8: "mm"}
#: element classes that carry power between buses and are modelled as branches
BRANCH_CLASSES = ("line", "transformer", "reactor")
#: shunt/load classes that are read (loads, capacitors) or ignored with a note (generation)
IGNORED_SOURCES = ("generator", "pvsystem", "storage", "isource", "windgen")
#: element classes that are controls or meters (never in the feeder graph)
CONTROL_CLASSES = ("regcontrol", "capcontrol", "fuse", "recloser", "relay", "swtcontrol", "energymeter", "monitor",
                   "loadshape", "growthshape", "tcc_curve", "xycurve", "spectrum", "linecode", "wiredata", "linegeometry",
                   "linespacing", "cndata", "tsdata", "xfmrcode", "priceshape", "tshape", "sensor", "invcontrol",
                   "expcontrol", "storagecontroller", "gencontrol", "upfccontrol", "esppvcontrol")


@dataclass
class DssBus:
    name: str
    kv_ll: float
    nodes: tuple[int, ...]
    x: float = math.nan
    y: float = math.nan
    has_coords: bool = False

    @property
    def n_phases(self) -> int:
        return max(1, min(3, sum(1 for n in self.nodes if 1 <= n <= 3)))


@dataclass
class DssBranch:
    """A power-delivery element between two buses.

    ``kind`` is ``line``, ``switch``, ``transformer``, ``regulator`` or ``reactor``. Lines carry
    ``length``/``units``/``linecode`` and their per-length phase matrices (``rmatrix`` ...,
    row-major, ohm and nF per length unit); transformers carry ``windings`` (kV, kVA, %r,
    connection, tap per winding), ``xhl_pct``, ``bank`` and their regulator control.
    """

    element: str           # "Line.name" in the files' spelling
    kind: str
    bus1: str
    bus2: str
    nodes1: tuple[int, ...]
    nodes2: tuple[int, ...]
    phases: int
    normally_open: bool = False
    note: str = ""
    # lines
    length: float = 0.0
    units: int = 0
    linecode: str = ""
    rmatrix: tuple[float, ...] = ()
    xmatrix: tuple[float, ...] = ()
    cmatrix: tuple[float, ...] = ()
    norm_amps: float = 400.0
    emerg_amps: float = 600.0
    # transformers
    windings: tuple[dict, ...] = ()
    xhl_pct: float = 0.0
    bank: str = ""
    regcontrol: dict | None = None
    # reactors
    r_ohm: float = 0.0
    x_ohm: float = 0.0

    @property
    def name(self) -> str:
        return self.element.split(".", 1)[1]


@dataclass
class DssLoad:
    name: str
    bus: str
    nodes: tuple[int, ...]
    phases: int
    conn: str
    model: int
    kv: float
    kw: float
    kvar: float
    vminpu: float
    num_cust: int


@dataclass
class DssCapacitor:
    name: str
    bus: str
    nodes: tuple[int, ...]
    phases: int
    conn: str
    kv: float
    kvar: float          # in service after the snapshot solution
    kvar_rated: float


@dataclass
class DssDevice:
    """A fuse, recloser, relay or switch control acting on one element."""

    name: str
    cls: str            # "Fuse", "Recloser", "Relay", "SwtControl"
    element: str        # the switched element, e.g. "Line.ln123"
    normally_open: bool = False


@dataclass
class DssCircuit:
    name: str
    master: Path
    files: tuple[Path, ...]
    source_bus: str
    source_pu: float
    source_kv: float
    buses: dict[str, DssBus]
    branches: list[DssBranch]
    loads: list[DssLoad]
    capacitors: list[DssCapacitor]
    devices: list[DssDevice]
    converged: bool
    linecodes: dict[str, dict] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)


# ===================================================================== spelling

_NEW = re.compile(r"\bnew\s+(?:object\s*=\s*)?([A-Za-z_]+)\.([^\s\"'\]\)]+)", re.IGNORECASE)
_BUS = re.compile(r"\b(?:bus1|bus2|bus)\s*=\s*[\"']?([^\s.,\"'\]\)]+)", re.IGNORECASE)
_BUSES = re.compile(r"\bbuses\s*=\s*[\[\(\"']([^\]\)\"']*)", re.IGNORECASE)


def _is_coordinate_file(path: Path) -> bool:
    return path.suffix.lower() in (".csv", ".dat", ".txt") or "buscoord" in path.name.lower()


def spellings(files: tuple[Path, ...]) -> tuple[dict[str, str], dict[str, str]]:
    """``(elements, buses)``: lower-case name -> first spelling seen in the circuit files.

    Elements come from ``New Class.Name`` commands, buses from ``bus1=``/``bus2=``/``bus=``/
    ``buses=[...]`` and from the first column of coordinate files. Names not found keep
    OpenDSS's lower case.
    """
    elements: dict[str, str] = {}
    buses: dict[str, str] = {}
    for path in files:
        try:
            text = path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            continue
        coords = _is_coordinate_file(path)
        for line in text.splitlines():
            s = line.split("!", 1)[0].split("//", 1)[0].strip()
            if not s:
                continue
            if coords:
                tok = re.split(r"[\s,]+", s)[0]
                buses.setdefault(tok.lower(), tok)
                continue
            for m in _NEW.finditer(s):
                elements.setdefault(f"{m.group(1).lower()}.{m.group(2).lower()}", m.group(2))
            for m in _BUS.finditer(s):
                buses.setdefault(m.group(1).lower(), m.group(1))
            for m in _BUSES.finditer(s):
                for tok in re.split(r"[\s,]+", m.group(1).strip()):
                    if tok:
                        b = tok.split(".", 1)[0]
                        buses.setdefault(b.lower(), b)
    return elements, buses


def _split_bus(spec: str) -> tuple[str, tuple[int, ...]]:
    parts = spec.split(".")
    nodes = tuple(int(p) for p in parts[1:] if p.strip().isdigit())
    return parts[0], nodes


# ===================================================================== reading

def read_circuit(cc: CompiledCircuit) -> DssCircuit:
    """Solve the snapshot and read every element of ``cc`` (see the module docstring).

    Raises:
        FeederFormatError: the solution does not converge, a bus has no voltage base, or an
            element of an unsupported kind carries power (the file and element named).
    """
    d = cc.dss
    # protective devices and switch controls must not act in the snapshot (a fuse could blow in
    # its control loop): they are read with their enabled state and disabled for the solution
    device_enabled: dict[str, bool] = {}
    for cls, api in (("Fuse", d.Fuses), ("Recloser", d.Reclosers), ("Relay", d.Relays), ("SwtControl", d.SwtControls)):
        for low in api.AllNames():
            d.Circuit.SetActiveElement(f"{cls}.{low}")
            device_enabled[f"{cls}.{low}".lower()] = bool(d.CktElement.Enabled())
            d.CktElement.Enabled(False)
    try:
        d.Solution.Solve()
    except Exception as exc:  # DSSException
        raise dss_error(exc, cc.master, "solve the snapshot power flow") from None
    converged = bool(d.Solution.Converged())
    el_spell, bus_spell = spellings(cc.files)

    def el_name(cls: str, low: str) -> str:
        return el_spell.get(f"{cls.lower()}.{low.lower()}", low)

    def bus_name(low: str) -> str:
        return bus_spell.get(low.lower(), low)

    notes: list[str] = []
    # ---- source
    vs = d.Vsources.AllNames()
    enabled_vs = []
    for n in vs:
        d.Vsources.Name(n)
        if d.CktElement.Enabled():
            enabled_vs.append((n, d.CktElement.BusNames()[0], d.Vsources.PU(), d.Vsources.BasekV()))
    if not enabled_vs:
        raise FeederFormatError(cc.master, None, "the circuit has no enabled Vsource: the feeder has no source")
    if len(enabled_vs) > 1:
        extra = ", ".join(f"Vsource.{el_name('vsource', v[0])}" for v in enabled_vs[1:])
        raise element_error(f"Vsource.{el_name('vsource', enabled_vs[1][0])}",
                            f"a second voltage source ({extra}); a radial feeder has exactly one source",
                            cc.files, cc.master)
    _, src_spec, src_pu, src_kv = enabled_vs[0]
    source = bus_name(_split_bus(src_spec)[0])

    # ---- element classes present
    classes: dict[str, int] = {}
    for full in d.Circuit.AllElementNames():
        cls = full.split(".", 1)[0].lower()
        classes[cls] = classes.get(cls, 0) + 1
    for cls in IGNORED_SOURCES:
        if classes.get(cls):
            notes.append(f"{classes[cls]} {cls} element(s) ignored: generation is not modelled")
    supported = set(BRANCH_CLASSES) | set(CONTROL_CLASSES) | set(IGNORED_SOURCES) | {"vsource", "load", "capacitor"}
    for full in d.Circuit.AllElementNames():
        cls = full.split(".", 1)[0].lower()
        if cls not in supported:
            d.Circuit.SetActiveElement(full)
            if d.CktElement.NumTerminals() >= 2:
                raise element_error(f"{full.split('.', 1)[0]}.{el_name(cls, full.split('.', 1)[1])}",
                                    f"elements of class {full.split('.', 1)[0]} are not supported by the importer "
                                    "(lines, switches, transformers, regulators and series reactors are)",
                                    cc.files, cc.master)
            notes.append(f"{full} ignored (class {cls} is not modelled)")

    # ---- buses
    buses: dict[str, DssBus] = {}
    for low in d.Circuit.AllBusNames():
        d.Circuit.SetActiveBus(low)
        kv_ln = float(d.Bus.kVBase())
        name = bus_name(low)
        if not kv_ln > 0:
            raise FeederFormatError(cc.master, None, f"bus {name!r} has no voltage base: list its kV in "
                                                     "'Set VoltageBases=[...]' and run 'CalcVoltageBases'")
        has = bool(d.Bus.Coorddefined())
        buses[low] = DssBus(name, kv_ln * math.sqrt(3.0), tuple(int(n) for n in d.Bus.Nodes()),
                            float(d.Bus.X()) if has else math.nan, float(d.Bus.Y()) if has else math.nan, has)

    def bus_of(spec: str) -> tuple[str, tuple[int, ...]]:
        low, nodes = _split_bus(spec.lower())
        return buses[low].name if low in buses else bus_name(low), nodes

    # ---- regulator controls
    regs: dict[str, dict] = {}
    for n in d.RegControls.AllNames():
        d.RegControls.Name(n)
        d.Circuit.SetActiveElement(f"RegControl.{n}")
        if not d.CktElement.Enabled():
            continue
        regs[d.RegControls.Transformer().lower()] = dict(
            name=el_name("regcontrol", n), winding=int(d.RegControls.Winding()), vreg=float(d.RegControls.ForwardVreg()),
            band=float(d.RegControls.ForwardBand()), ptratio=float(d.RegControls.PTRatio()),
            ctprim=float(d.RegControls.CTPrimary()), ldc_r=float(d.RegControls.ForwardR()),
            ldc_x=float(d.RegControls.ForwardX()))

    branches: list[DssBranch] = []
    # ---- lines
    for low in d.Lines.AllNames():
        d.Lines.Name(low)
        name = el_name("line", low)
        enabled = bool(d.CktElement.Enabled())
        is_switch = bool(d.Lines.IsSwitch())
        b1, n1 = bus_of(d.Lines.Bus1())
        b2, n2 = bus_of(d.Lines.Bus2())
        note = ""
        if not enabled:
            if not is_switch:
                notes.append(f"Line.{name} is disabled (enabled=false) and not a switch: left out")
                continue
            note = "disabled switch line: normally open"
        opened = enabled and any(d.CktElement.IsOpen(t, 0) for t in (1, 2))
        if opened and not is_switch:
            note = "line with an open terminal: a normally-open switch"
            is_switch = True
        ph = int(d.Lines.Phases())
        branches.append(DssBranch(
            f"Line.{name}", "switch" if is_switch else "line", b1, b2, n1 or tuple(range(1, ph + 1)),
            n2 or tuple(range(1, ph + 1)), ph, normally_open=(not enabled) or opened, note=note,
            length=float(d.Lines.Length()), units=int(d.Lines.Units()),
            linecode=el_name("linecode", d.Lines.LineCode()) if d.Lines.LineCode() else "",
            rmatrix=tuple(d.Lines.RMatrix()), xmatrix=tuple(d.Lines.XMatrix()), cmatrix=tuple(d.Lines.CMatrix()),
            norm_amps=float(d.Lines.NormAmps()), emerg_amps=float(d.Lines.EmergAmps())))

    # ---- transformers
    for low in d.Transformers.AllNames():
        d.Transformers.Name(low)
        name = el_name("transformer", low)
        if not d.CktElement.Enabled():
            notes.append(f"Transformer.{name} is disabled: left out")
            continue
        specs = d.CktElement.BusNames()
        wdgs = []
        for w in range(1, int(d.Transformers.NumWindings()) + 1):
            d.Transformers.Wdg(w)
            bus, nodes = bus_of(specs[w - 1])
            wdgs.append(dict(bus=bus, nodes=nodes, kv=float(d.Transformers.kV()), kva=float(d.Transformers.kVA()),
                             pct_r=float(d.Transformers.R()), conn="delta" if d.Transformers.IsDelta() else "wye",
                             tap=float(d.Transformers.Tap())))
        if len(wdgs) > 2 and any(w["bus"] != wdgs[1]["bus"] for w in wdgs[2:]):
            raise element_error(f"Transformer.{name}", f"{len(wdgs)} windings on different buses "
                                f"({', '.join(w['bus'] for w in wdgs)}); only 2-winding transformers and center-tapped "
                                "service transformers (windings 2 and 3 on one bus) are supported", cc.files, cc.master)
        d.Circuit.SetActiveElement(f"Transformer.{low}")
        bank = (d.Properties.Value("bank") or "").strip()
        rc = regs.get(low)
        ph = int(d.CktElement.NumPhases())
        branches.append(DssBranch(
            f"Transformer.{name}", "regulator" if rc else "transformer", wdgs[0]["bus"], wdgs[1]["bus"],
            wdgs[0]["nodes"] or tuple(range(1, ph + 1)), wdgs[1]["nodes"] or tuple(range(1, ph + 1)), ph,
            windings=tuple(wdgs), xhl_pct=float(d.Transformers.Xhl()), bank=bank, regcontrol=rc))

    # ---- series reactors
    for low in d.Reactors.AllNames():
        d.Reactors.Name(low)
        name = el_name("reactor", low)
        d.Circuit.SetActiveElement(f"Reactor.{low}")
        specs = d.CktElement.BusNames()
        b1, n1 = bus_of(specs[0])
        b2, n2 = bus_of(specs[1]) if len(specs) > 1 else ("", ())
        if not d.CktElement.Enabled() or not b2 or b2.lower() == b1.lower():
            notes.append(f"Reactor.{name} is a shunt reactor or disabled: left out")
            continue
        ph = int(d.Reactors.Phases())
        branches.append(DssBranch(f"Reactor.{name}", "reactor", b1, b2, n1 or tuple(range(1, ph + 1)),
                                  n2 or tuple(range(1, ph + 1)), ph, r_ohm=float(d.Reactors.R()),
                                  x_ohm=float(d.Reactors.X()), norm_amps=float(d.CktElement.NormalAmps()),
                                  emerg_amps=float(d.CktElement.EmergAmps())))

    # ---- loads
    loads: list[DssLoad] = []
    for low in d.Loads.AllNames():
        d.Loads.Name(low)
        name = el_name("load", low)
        if not d.CktElement.Enabled():
            notes.append(f"Load.{name} is disabled: left out")
            continue
        bus, nodes = bus_of(d.CktElement.BusNames()[0])
        loads.append(DssLoad(name, bus, nodes, int(d.Loads.Phases()), "delta" if d.Loads.IsDelta() else "wye",
                             int(d.Loads.Model()), float(d.Loads.kV()), float(d.Loads.kW()), float(d.Loads.kvar()),
                             float(d.Loads.Vminpu()), int(d.Loads.NumCust())))

    # ---- capacitors
    caps: list[DssCapacitor] = []
    for low in d.Capacitors.AllNames():
        d.Capacitors.Name(low)
        name = el_name("capacitor", low)
        specs = d.CktElement.BusNames()
        b1 = _split_bus(specs[0].lower())[0]
        b2 = _split_bus(specs[1].lower())[0] if len(specs) > 1 else b1
        if not d.CktElement.Enabled():
            notes.append(f"Capacitor.{name} is disabled: left out")
            continue
        if b2 != b1:
            notes.append(f"Capacitor.{name} is a series capacitor ({b1}-{b2}): left out")
            continue
        bus, nodes = bus_of(specs[0])
        states = np.asarray(d.Capacitors.States(), float)
        rated = float(d.Capacitors.kvar())
        on = rated * float(states.mean()) if len(states) else rated
        caps.append(DssCapacitor(name, bus, nodes, int(d.CktElement.NumPhases()),
                                 "delta" if d.Capacitors.IsDelta() else "wye", float(d.Capacitors.kV()), on, rated))

    # ---- protection and switch controls
    devices: list[DssDevice] = []
    for cls, api in (("Fuse", d.Fuses), ("Recloser", d.Reclosers), ("Relay", d.Relays), ("SwtControl", d.SwtControls)):
        for low in api.AllNames():
            api.Name(low)
            if not device_enabled.get(f"{cls}.{low}".lower(), True):
                continue
            target = api.SwitchedObj() or (api.MonitoredObj() if hasattr(api, "MonitoredObj") else "")
            if not target:
                continue
            t_cls, _, t_name = target.partition(".")
            element = f"{t_cls.capitalize()}.{el_name(t_cls, t_name)}"
            normally_open = False
            if cls == "SwtControl":
                normally_open = int(api.NormalState()) == 1  # ActionCodes.Open
            devices.append(DssDevice(el_name(cls, low), cls, element, normally_open))

    # ---- linecodes (name, phases, units and matrices per linecode unit)
    codes: dict[str, dict] = {}
    for low in d.LineCodes.AllNames():
        d.LineCodes.Name(low)
        codes[low.lower()] = dict(name=el_name("linecode", low), nphases=int(d.LineCodes.Phases()),
                                  units=int(d.LineCodes.Units()), rmatrix=tuple(d.LineCodes.Rmatrix()),
                                  xmatrix=tuple(d.LineCodes.Xmatrix()), cmatrix=tuple(d.LineCodes.Cmatrix()))

    return DssCircuit(el_name("circuit", d.Circuit.Name()), cc.master, cc.files, source, float(src_pu), float(src_kv), buses, branches,
                      loads, caps, devices, converged, codes, notes)
