"""The unbalanced three-phase reference: OpenDSS solves a feeder in a given switch and damage state.

:func:`run_opendss` takes the same state arguments as :func:`~marl_restore.grid.powerflow.lindistflow`
and :func:`~marl_restore.grid.ac.run_ac`, and solves the feeder's own OpenDSS circuit (found
through the ``opendss.csv`` of its folder: the built-in ``ieee13``/``ieee123`` point at their
``raw/`` masters, an imported feeder at the circuit it came from) with:

* the regulator taps of the feeder folder's ``regulators.csv`` (per unit, as published for the
  built-in feeders, as solved for imported ones) fixed, capacitors as in the folder (a bank with
  0 kvar open), and controls off (``Set ControlMode=OFF``), so that the comparison measures the
  balanced equivalent and the linearisation, not different control actions;
* the source at the feeder's ``source_v_pu`` (``FeederSettings.source_v_pu`` unless given);
* switches as given (a disabled tie is enabled to close it);
* every element touching a de-energized bus opened, and the loads that are not served disabled.
  Buses of collapsed secondary networks follow the primary bus they hang from.

Loads keep their OpenDSS models (constant PQ, Z or I and ``vminpu``), so ``load_kw`` is what the
unbalanced solution actually serves. Branch loading is ``n_phases * V_ln,base * max_phase |I| /
rating_kva``: the highest phase current against the per-phase share of the feeder's rating (for
a line: the worst phase current over its ampacity).

The compiled circuit is kept per feeder (in its own engine context) and every change is undone
before the next call.
"""

from __future__ import annotations

import math
import weakref
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..io import FeederFormatError, read_table
from ..powerflow import resolve_state
from .engine import compile_circuit, dss_error
from .importer import SOURCE_FILE, read_source

__all__ = ["UnbalancedResult", "run_opendss", "has_opendss_source"]


@dataclass(frozen=True, eq=False)
class UnbalancedResult:
    """OpenDSS solution of one configuration (feeder bus, branch and load order).

    Attributes:
        v_phase_pu: (n_buses, 3) phase-to-neutral voltage magnitude per phase A, B, C, pu of the
            bus's base; nan on absent phases and de-energized buses.
        p_kw, q_kvar: (n_branches,) power entering the branch at its ``from_bus``, summed over
            phases (negative when it flows ``to -> from``); 0 on unused branches.
        loading: (n_branches,) worst phase current against the rating share (module docstring).
        load_kw: (n_loads,) active power each load draws (0 when not served).
        loss_kw: total circuit losses.
        converged: whether the solution converged.
        bus_energized, load_served: the state solved.
    """

    v_phase_pu: np.ndarray
    p_kw: np.ndarray
    q_kvar: np.ndarray
    loading: np.ndarray
    load_kw: np.ndarray
    loss_kw: float
    converged: bool
    bus_energized: np.ndarray
    load_served: np.ndarray
    feeder: object = field(repr=False, default=None)

    @property
    def v_min_phase_pu(self) -> np.ndarray:
        """Lowest phase voltage per bus (nan where de-energized)."""
        with np.errstate(all="ignore"):
            v = np.where(np.isnan(self.v_phase_pu), np.inf, self.v_phase_pu).min(axis=1)
        return np.where(np.isfinite(v), v, np.nan)

    @property
    def v_max_phase_pu(self) -> np.ndarray:
        with np.errstate(all="ignore"):
            v = np.where(np.isnan(self.v_phase_pu), -np.inf, self.v_phase_pu).max(axis=1)
        return np.where(np.isfinite(v), v, np.nan)

    @property
    def served_kw(self) -> float:
        return float(self.load_kw.sum())

    def feasible(self, limits) -> bool:
        """The limits of :class:`~marl_restore.grid.powerflow.PowerFlowLimits` on every phase."""
        on = self.bus_energized
        lo, hi = self.v_min_phase_pu[on], self.v_max_phase_pu[on]
        return bool(np.all(lo >= limits.v_min_pu) and np.all(hi <= limits.v_max_pu)
                    and np.all(self.loading <= limits.max_loading))


def has_opendss_source(feeder) -> bool:
    """Whether ``feeder``'s folder names an OpenDSS circuit (``opendss.csv``)."""
    return bool(feeder.folder) and (Path(feeder.folder) / SOURCE_FILE).is_file()


class _Circuit:
    """One compiled circuit with the maps from feeder buses, branches, loads and switches to it."""

    def __init__(self, feeder):
        if not has_opendss_source(feeder):
            raise FeederFormatError(Path(feeder.folder or feeder.name) / SOURCE_FILE, None,
                                    f"feeder {feeder.name!r} names no OpenDSS circuit: its folder needs an "
                                    f"{SOURCE_FILE} with a 'master' row (import it with 'marl-restore import-dss')")
        folder = Path(feeder.folder)
        src = read_source(folder)
        self.cc = cc = compile_circuit(src.master, src.redirects, src.buscoords, src.max_iterations)
        d = self.d = cc.dss
        cc.command("set controlmode=off", "turn the controls off")
        # fixed taps from the folder's regulators.csv
        regs = read_table(folder, "regulators.csv", ["transformer", "published_tap_pu"], optional=True)
        if regs is not None:
            for row, rec in regs:
                name = regs.text(row, rec, "transformer")
                tap = regs.float(row, rec, "published_tap_pu", 1.0)
                cc.command(f"Transformer.{name}.Taps=[1.0 {tap!r}]", f"set the tap of Transformer.{name}")
        fb = {b.name.lower(): i for i, b in enumerate(feeder.buses)}
        # every PD element with its buses; DSS buses outside the feeder follow the feeder bus they hang from
        self.elements: list[tuple[str, tuple[str, ...], int]] = []
        adj: dict[str, set[str]] = {}
        for full in d.Circuit.AllElementNames():
            cls = full.split(".", 1)[0].lower()
            if cls not in ("line", "transformer", "reactor"):
                continue
            d.Circuit.SetActiveElement(full)
            buses = tuple(b.split(".", 1)[0].lower() for b in d.CktElement.BusNames())
            self.elements.append((full, buses, int(d.CktElement.NumTerminals())))
            for a in buses:
                for b in buses:
                    if a != b:
                        adj.setdefault(a, set()).add(b)
        owner = {b: i for b, i in fb.items()}
        frontier = list(owner)
        while frontier:
            nxt = []
            for a in frontier:
                for b in adj.get(a, ()):
                    if b not in owner:
                        owner[b] = owner[a]
                        nxt.append(b)
            frontier = nxt
        self.owner = owner
        # element groups per feeder bus pair (banks, merged phases, collapsed nothing)
        self.pair: dict[frozenset, list[str]] = {}
        for full, buses, _ in self.elements:
            if len(buses) >= 2 and buses[0] in fb and buses[1] in fb and buses[0] != buses[1]:
                self.pair.setdefault(frozenset((buses[0], buses[1])), []).append(full)
        self.branch_elements = [self.pair.get(frozenset((br.from_bus.lower(), br.to_bus.lower())), [])
                                for br in feeder.branches]
        self.from_bus = [br.from_bus.lower() for br in feeder.branches]
        self.switch_elements = [self.branch_elements[k] for k in feeder.topology.switch_branch]
        self.enabled0 = {}
        for els in self.switch_elements:
            for el in els:
                d.Circuit.SetActiveElement(el)
                self.enabled0[el] = bool(d.CktElement.Enabled())
        self.loads = [f"Load.{ld.name}" for ld in feeder.loads]
        caps = {c.name.lower(): c.kvar for c in feeder.capacitors}
        self.caps_off = []
        for n in d.Capacitors.AllNames():
            if caps.get(n.lower(), 1.0) <= 0.0:
                self.caps_off.append(f"Capacitor.{n}")
        self.fb = fb
        self._node_names: tuple | None = None
        self.bus_kv_ln = np.array([b.kv_ll / math.sqrt(3.0) for b in feeder.buses])
        self.vsource = d.Vsources.AllNames()[0]
        self.undo: list[tuple] = []

    def node_map(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(feeder bus, phase column, valid)`` per node of ``AllNodeNames`` (its order changes when
        elements are enabled or disabled, so it is read after every solution)."""
        names = tuple(self.d.Circuit.AllNodeNames())
        if names != self._node_names:
            low = [n.lower() for n in names]
            bus = np.array([self.fb.get(n.split(".")[0], -1) for n in low], np.int64)
            ph = np.array([int(n.split(".")[1]) - 1 if "." in n else -1 for n in low], np.int64)
            self._node_names, self._map = names, (bus, ph, (bus >= 0) & (ph >= 0) & (ph <= 2))
        return self._map

    # ------------------------------------------------------------------ state changes (undone next call)
    def _set_enabled(self, el: str, on: bool) -> None:
        d = self.d
        d.Circuit.SetActiveElement(el)
        was = bool(d.CktElement.Enabled())
        if was != on:
            d.CktElement.Enabled(on)
            self.undo.append(("enabled", el, was))

    def _open(self, el: str, n_terms: int) -> None:
        d = self.d
        d.Circuit.SetActiveElement(el)
        for t in range(1, n_terms + 1):
            d.CktElement.Open(t, 0)
        self.undo.append(("open", el, n_terms))

    def _close(self, el: str) -> None:
        d = self.d
        d.Circuit.SetActiveElement(el)
        for t in range(1, int(d.CktElement.NumTerminals()) + 1):
            if d.CktElement.IsOpen(t, 0):
                d.CktElement.Close(t, 0)
                self.undo.append(("reopen", el, t))

    def reset(self) -> None:
        d = self.d
        for kind, el, arg in reversed(self.undo):
            d.Circuit.SetActiveElement(el)
            if kind == "enabled":
                d.CktElement.Enabled(arg)
            elif kind == "open":
                for t in range(1, arg + 1):
                    d.CktElement.Close(t, 0)
            elif kind == "reopen":
                d.CktElement.Open(arg, 0)
        self.undo = []

    def apply(self, feeder, sw, on, served, load_scale: float, source_v_pu: float) -> None:
        self.reset()
        d = self.d
        self.cc.command(f"Vsource.{self.vsource}.pu={source_v_pu!r}")
        d.Solution.LoadMult(float(load_scale))
        for s, els in enumerate(self.switch_elements):
            for el in els:
                if sw[s]:
                    self._set_enabled(el, True)
                    self._close(el)
                elif self.enabled0.get(el, True):
                    d.Circuit.SetActiveElement(el)
                    if not d.CktElement.IsOpen(1, 0):
                        self._open(el, 1)
        dead = set(int(i) for i in np.flatnonzero(~on))
        if dead:
            for full, buses, n_terms in self.elements:
                if any(self.owner.get(b, -1) in dead for b in buses):
                    self._open(full, n_terms)
        for i, el in enumerate(self.loads):
            self._set_enabled(el, bool(served[i]))
        for el in self.caps_off:
            self._set_enabled(el, False)
        for c, cap in enumerate(feeder.capacitors):
            if not on[feeder.bus_index[cap.bus]]:
                self._set_enabled(f"Capacitor.{cap.name}", False)


_CIRCUITS: "weakref.WeakKeyDictionary[object, _Circuit]" = weakref.WeakKeyDictionary()


def run_opendss(feeder, switch_closed=None, load_served=None, *, bus_energized=None, damaged=None,
                load_scale: float = 1.0, source_v_pu: float | None = None) -> UnbalancedResult:
    """Unbalanced three-phase power flow of one configuration with OpenDSS (module docstring).

    Arguments as for :func:`~marl_restore.grid.powerflow.lindistflow`; ``source_v_pu`` defaults
    to ``feeder.settings.source_v_pu``.

    Raises:
        FeederFormatError: the feeder's folder names no OpenDSS circuit, or OpenDSS refuses it.
    """
    ck = _CIRCUITS.get(feeder)
    if ck is None:
        ck = _CIRCUITS[feeder] = _Circuit(feeder)
    sw, on, served = resolve_state(feeder, switch_closed, load_served, bus_energized, damaged)
    v0 = feeder.settings.source_v_pu if source_v_pu is None else float(source_v_pu)
    nb, nl = feeder.n_buses, feeder.n_branches
    v = np.full((nb, 3), np.nan)
    pk, qk, loading = np.zeros(nl), np.zeros(nl), np.zeros(nl)
    load_kw = np.zeros(len(feeder.loads))
    if not on[feeder.bus_index[feeder.source_bus]]:
        return UnbalancedResult(v, pk, qk, loading, load_kw, 0.0, False, on, served, feeder)
    ck.apply(feeder, sw, on, served, load_scale, v0)
    d = ck.d
    try:
        d.Solution.Solve()
    except Exception as exc:  # DSSException: the engine failed on this configuration
        raise dss_error(exc, ck.cc.master, "solve the configuration") from None
    converged = bool(d.Solution.Converged())
    mag = np.asarray(d.Circuit.AllBusMagPu(), float)
    node_bus, node_ph, ok = ck.node_map()
    v[node_bus[ok], node_ph[ok]] = mag[ok]
    v[~on] = np.nan
    v[v <= 0.0] = np.nan
    ends = feeder.branch_ends
    for k, els in enumerate(ck.branch_elements):
        if not els or not (on[ends[k, 0]] and on[ends[k, 1]]):
            continue
        p = q = 0.0
        imax = 0.0
        fbus = ck.from_bus[k]
        for el in els:
            d.Circuit.SetActiveElement(el)
            buses = [b.split(".", 1)[0].lower() for b in d.CktElement.BusNames()]
            t = buses.index(fbus) if fbus in buses else 0
            nc = int(d.CktElement.NumConductors())
            pw = np.asarray(d.CktElement.Powers(), float).reshape(-1, 2)[t * nc:(t + 1) * nc]
            p += float(pw[:, 0].sum())
            q += float(pw[:, 1].sum())
            cur = np.asarray(d.CktElement.CurrentsMagAng(), float).reshape(-1, 2)[t * nc:(t + 1) * nc, 0]
            nph = int(d.CktElement.NumPhases())
            imax = max(imax, float(cur[:nph].max()) if nph else 0.0)
        pk[k], qk[k] = p, q
        br = feeder.branches[k]
        if math.isfinite(br.rating_kva) and br.rating_kva > 0:
            loading[k] = br.n_phases * ck.bus_kv_ln[ends[k, 0]] * imax / br.rating_kva
    for i, el in enumerate(ck.loads):
        if served[i]:
            d.Circuit.SetActiveElement(el)
            load_kw[i] = float(np.asarray(d.CktElement.Powers(), float)[0::2].sum())
    loss_kw = float(d.Circuit.Losses()[0]) / 1000.0
    return UnbalancedResult(v, pk, qk, loading, load_kw, loss_kw, converged, on, served, feeder)
