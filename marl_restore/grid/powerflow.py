"""Vectorised LinDistFlow on the balanced positive-sequence equivalent of a feeder.

LinDistFlow (Baran & Wu 1989, linearised) on a radial network, per unit on
``S_BASE_KVA`` (1000 kVA) with the branch impedances of :mod:`.feeder`:

* branch flows are the sums of the downstream injections (losses neglected):
  ``P_b = sum_{j below b} (p_load_j)``, ``Q_b = sum_{j below b} (q_load_j - q_cap_j)``;
* squared voltages follow ``W_j = t_b^2 * (W_i - 2 (r_b P_b + x_b Q_b))`` for branch ``b`` from
  ``i`` (source side) to ``j``, with ``t_b`` the regulator tap (1 for lines, switches, transformers).
  A regulator fed backwards (from its ``to_bus``, through a tie) gives ``W_from = W_to / t^2 -
  2 (r P + x Q)``: a fixed tap bucks in reverse;
* loads are constant PQ, capacitors constant Q (their kvar at 1 pu).

Each call takes the supply tree of the configuration from :mod:`.supply_tree` (cached, keyed
by the energized-bus and switch-state bytes): BFS order from the source, the feeding branch of
every bus and its orientation, the cumulative tap products and a sparse LU of the tree. With
``M`` the path matrix (``M[j, b] = 1`` when branch ``b`` lies on the path from the source to bus
``j``) the numeric part is ``P = M.T @ p`` (``tree.subtree_sum``), and with ``U = W / T`` (``T`` =
product of ``t^2`` from the source) ``U = W_0 - 2 M @ ((r P + x Q) * coef)`` (``tree.path_sum``)
with a per-branch coefficient that folds in the taps; both are linear in the feeder size.

With ``FeederSettings.loss_sweeps`` > 0 the loss terms of DistFlow are added by fixed-point
sweeps on the same tree: ``l = (P^2 + Q^2) / W_send`` adds ``r l`` and ``x l`` to the flows of the
branch and all above it, and ``W_child = a W_parent - c (2 (r P + x Q) - (r^2 + x^2) l)``; a
diverging sweep (voltage collapse) marks the result infeasible (``collapsed``). The result also
flags *phase-starved* buses (fed through a branch with fewer phases than they have), which the
limits refuse (``PowerFlowLimits.phase_check``).

Compared with the full AC power flow of :mod:`.ac` (pandapower 3.5) on the same equivalent,
LinDistFlow overestimates voltages (it drops the loss terms, about 3 % of the head flow):
max |dV| is 0.0035 pu on intact ieee13, 0.0012 pu on intact ieee123, at most 0.004 pu on the
switched/damaged cases of ``tests/grid/test_powerflow.py`` except the long backfeed of ieee123
(Sw2 open, Sw7 closed, reg4 walked backwards), 0.0129 pu; 0.0077 pu with ieee13 loads x1.3.
Flows on the main branches are within 5 % (losses).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields

import numpy as np

from .feeder import S_BASE_KVA
from .supply_tree import CACHE_MAX, NonRadialError, feeder_arrays, supply_tree

__all__ = ["PowerFlowLimits", "LinDistFlowResult", "lindistflow", "within_limits", "limit_excess", "NonRadialError",
           "resolve_state"]


@dataclass(frozen=True)
class PowerFlowLimits:
    """Operating limits checked on a power-flow result.

    Voltages of the intact feeders with the published regulator taps (LinDistFlow / AC):

    * ieee13: minimum 1.0000 / 0.9977 pu (bus 650 ahead of the regulator at the source
      voltage; 652 is the lowest load bus, LinDistFlow 1.0012), maximum 1.0603 pu at the
      regulator output RG60 (mean tap 1.0604 on a 1.0 pu source; no load there);
    * ieee123: minimum 1.0000 pu (source 150; the lowest load bus is 66 at 1.0021 / 1.0012),
      maximum 1.0437 pu at the regulator output 150r.

    ``v_min_pu`` is therefore ANSI C84.1 Range A (0.95); the Range A and Range B maxima (1.05,
    1.058) both reject the published IEEE 13 regulator setting at RG60, so ``v_max_pu``
    defaults to 1.07. Pass ``PowerFlowLimits(0.917, 1.058)`` for the Range B check.
    """

    v_min_pu: float = 0.95
    """Lowest admissible voltage on an energized bus, pu (ANSI C84.1 Range A service minimum)."""
    v_max_pu: float = 1.07
    """Highest admissible voltage on an energized bus, pu. Range A allows 1.05 at the service
    entrance; the regulator output buses of the published IEEE 13 setting sit at 1.0604 pu
    (the mean of the published taps 1.0625/1.05/1.06875 on a 1.0 pu source), so the default
    is 1.07 to keep the intact feeders feasible."""
    max_loading: float = 1.5
    """Highest admissible branch loading, as a fraction of ``Branch.rating_kva``. The feeder
    ratings use the 400 A line ampacity (OpenDSS ``normamps``); 1.5 is the OpenDSS emergency
    rating (``emergamps`` = 600 A). The intact trunks carry 1.36 (ieee13) and 1.33 (ieee123)
    of the 400 A rating, so 1.0 would make the intact feeders infeasible."""
    source_v_pu: float | None = None
    """Voltage magnitude held at the source bus, pu; ``None`` (default) takes the feeder's
    ``settings.source_v_pu`` (1.0 for ieee13 and ieee123, the Vsource's 1.05 for ieee8500)."""
    phase_check: bool = True
    """Refuse a configuration that feeds a bus through fewer phases than it has (a phase-starved
    bus: e.g. ieee123's single-phase tie Sw8 back-feeding the three-phase area behind Sw4). The
    balanced equivalent would serve all its load; the unbalanced solution (OpenDSS) leaves the
    missing phases dead. No normal state of the built-in feeders has a starved bus."""

    def validate(self) -> "PowerFlowLimits":
        """Raise ValueError naming the first bad field; return self when all are valid."""
        for f in fields(self):
            v = getattr(self, f.name)
            if (f.name == "source_v_pu" and v is None) or f.name == "phase_check":
                continue
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ValueError(f"PowerFlowLimits.{f.name} = {v!r} must be a positive finite number")
        if self.v_min_pu >= self.v_max_pu:
            raise ValueError(f"PowerFlowLimits.v_min_pu = {self.v_min_pu} must be below v_max_pu = {self.v_max_pu}")
        if self.source_v_pu is not None and not 0.5 <= self.source_v_pu <= 1.5:
            raise ValueError(f"PowerFlowLimits.source_v_pu = {self.source_v_pu} must lie in [0.5, 1.5]")
        return self

    def source_for(self, feeder) -> float:
        """The source voltage used for ``feeder``: this field, else the feeder's setting."""
        return float(feeder.settings.source_v_pu if self.source_v_pu is None else self.source_v_pu)


DEFAULT_LIMITS = PowerFlowLimits()


@dataclass(frozen=True, eq=False)
class LinDistFlowResult:
    """LinDistFlow solution.

    Attributes:
        v_pu: voltage magnitude per bus (feeder bus order), nan on de-energized buses.
        p_kw: active flow per branch in the direction of supply (source side toward the
            load), kW; 0 on unused branches (open, de-energized).
        q_kvar: reactive flow per branch, same direction, kvar.
        loading: ``|S| / rating_kva`` per branch (0 for unused ones and infinite ratings).
        direction: +1 when the branch is fed from its ``from_bus``, -1 when fed from its
            ``to_bus`` (through a tie), 0 when unused.
        bus_energized: energized flag per bus.
        load_served: served flag per load (feeder load order).
        feeder: the feeder (for names in :meth:`violations`).
    """

    v_pu: np.ndarray
    p_kw: np.ndarray
    q_kvar: np.ndarray
    loading: np.ndarray
    direction: np.ndarray
    bus_energized: np.ndarray
    load_served: np.ndarray
    feeder: object = field(repr=False)
    source_v_pu: float = 1.0
    phase_starved: np.ndarray | None = None
    """Per bus: energized through a path with fewer phases than the bus has (see
    ``PowerFlowLimits.phase_check``)."""
    collapsed: bool = False
    """The loss sweeps (``FeederSettings.loss_sweeps``) diverged: no solution near the LinDistFlow
    point (voltage collapse); the result holds the last converging sweep and is infeasible."""

    @property
    def served_kw(self) -> float:
        return float(sum(ld.kw for ld, s in zip(self.feeder.loads, self.load_served) if s))

    @property
    def v_min(self) -> float:
        v = self.v_pu[self.bus_energized]
        return float(v.min()) if len(v) else math.nan

    @property
    def v_max(self) -> float:
        v = self.v_pu[self.bus_energized]
        return float(v.max()) if len(v) else math.nan

    def feasible(self, limits: PowerFlowLimits | None = None) -> bool:
        lim = DEFAULT_LIMITS if limits is None else limits
        v = self.v_pu[self.bus_energized]
        starved = lim.phase_check and self.phase_starved is not None and bool(self.phase_starved.any())
        return bool(np.all(v >= lim.v_min_pu) and np.all(v <= lim.v_max_pu)
                    and np.all(self.loading <= lim.max_loading)) and not starved and not self.collapsed

    def excess(self, limits: PowerFlowLimits | None = None) -> np.ndarray | None:
        """How far the energized part lies outside ``limits``: ``[over-voltage (pu above
        v_max_pu), under-voltage (pu below v_min_pu), overload (loading above max_loading)]``, each
        0 when within. ``None`` when no amount of excess describes it: a voltage collapse or a
        phase-starved bus (with ``phase_check``)."""
        lim = DEFAULT_LIMITS if limits is None else limits
        if self.collapsed or (lim.phase_check and self.phase_starved is not None and bool(self.phase_starved.any())):
            return None
        v = self.v_pu[self.bus_energized]
        over = float(v.max()) - lim.v_max_pu if len(v) else 0.0
        under = lim.v_min_pu - float(v.min()) if len(v) else 0.0
        load = float(self.loading.max()) - lim.max_loading if len(self.loading) else 0.0
        return np.maximum([over, under, load], 0.0)

    def violations(self, limits: PowerFlowLimits | None = None) -> list[str]:
        """Human-readable violations, worst first within each kind (buses, then branches)."""
        lim = DEFAULT_LIMITS if limits is None else limits
        f = self.feeder
        out: list[str] = []
        on = self.bus_energized
        v = np.where(on, self.v_pu, 1.0)
        for i in np.argsort(v):
            if v[i] >= lim.v_min_pu:
                break
            out.append(f"bus {f.buses[i].name}: V = {v[i]:.4f} pu < v_min_pu {lim.v_min_pu}")
        for i in np.argsort(-v):
            if v[i] <= lim.v_max_pu:
                break
            out.append(f"bus {f.buses[i].name}: V = {v[i]:.4f} pu > v_max_pu {lim.v_max_pu}")
        for k in np.argsort(-self.loading):
            if self.loading[k] <= lim.max_loading:
                break
            br = f.branches[k]
            s = math.hypot(self.p_kw[k], self.q_kvar[k])
            out.append(f"branch {br.name} ({br.from_bus}-{br.to_bus}): loading {self.loading[k]:.3f} "
                       f"({s:.0f} of {br.rating_kva:.0f} kVA) > max_loading {lim.max_loading}")
        if self.collapsed:
            out.append("the DistFlow loss sweeps diverge: no power-flow solution (voltage collapse)")
        if lim.phase_check and self.phase_starved is not None and self.phase_starved.any():
            idx = np.flatnonzero(self.phase_starved)
            out.append(f"{len(idx)} bus(es) fed through fewer phases than they have: "
                       + ", ".join(f.buses[i].name for i in idx[:8]) + (" ..." if len(idx) > 8 else ""))
        return out


def _switch_array(feeder, switch_closed) -> np.ndarray:
    return feeder.topology.switch_states_array(switch_closed)


def resolve_state(feeder, switch_closed=None, load_served=None, bus_energized=None, damaged=None):
    """``(switch_closed, bus_energized, load_served)`` arrays from the optional arguments.

    Energized buses come from ``feeder.topology.state(damaged, switch_closed)`` unless given;
    loads default to all loads on energized buses and are always masked by them.
    """
    d = feeder_arrays(feeder)
    sw = _switch_array(feeder, switch_closed)
    if bus_energized is None:
        if damaged is None:
            key = sw.tobytes()
            hit = d.states.get(key)
            if hit is None:
                hit = feeder.topology.state(d.no_damage, sw)
                if len(d.states) < CACHE_MAX:
                    d.states[key] = hit
            on, served0 = hit
        else:
            on, served0 = feeder.topology.state(feeder.topology.damage_mask(damaged), sw)
    else:
        on = np.asarray(bus_energized, bool)
        if on.shape != (d.nb,):
            raise ValueError(f"bus_energized has shape {on.shape}, expected ({d.nb},)")
        served0 = on[d.load_bus]
    if load_served is None:
        served = served0
    else:
        served = np.asarray(load_served, bool)
        if served.shape != (len(d.load_bus),):
            raise ValueError(f"load_served has shape {served.shape}, expected ({len(d.load_bus)},)")
        served = served & on[d.load_bus]
    return sw, on, served


def lindistflow(feeder, switch_closed=None, load_served=None, limits: PowerFlowLimits | None = None, *,
                bus_energized=None, damaged=None, load_scale: float = 1.0, open_branches=None) -> LinDistFlowResult:
    """LinDistFlow of ``feeder`` in one radial configuration.

    Args:
        feeder: a :class:`~marl_restore.grid.feeder.Feeder`.
        switch_closed: bool per switch in ``feeder.topology.switch_names`` order, or a mapping
            name -> closed (default: the normal state).
        load_served: bool per feeder load (default: every load on an energized bus); loads on
            de-energized buses are never served.
        limits: only ``source_v_pu`` is used here (checks happen in ``feasible``/``violations``).
        bus_energized: energized flag per bus; default ``feeder.topology.state(damaged, switch_closed)``.
        damaged: damaged components (mask, indices or names) for the topology, default none.
        load_scale: multiplier on every load's kW and kvar (capacitors unchanged).
        open_branches: indices of further open branches (blown fuses), with ``bus_energized``.

    Raises:
        NonRadialError: the energized closed network is not a tree.
    """
    d = feeder_arrays(feeder)
    sw, on, served = resolve_state(feeder, switch_closed, load_served, bus_energized, damaged)
    v0 = (DEFAULT_LIMITS if limits is None else limits).source_for(feeder)
    nb, nl = d.nb, d.nl
    if not on[d.source]:
        zb = np.zeros(nl)
        return LinDistFlowResult(np.full(nb, np.nan), zb, zb.copy(), zb.copy(), np.zeros(nl, np.int64),
                                 on.copy(), served.copy(), feeder, v0)
    t = supply_tree(feeder, on, sw, open_branches)
    n_on = len(t.on_idx)
    # injections per energized bus (rows of M): loads minus capacitor kvar
    p = np.zeros(n_on)
    q = -d.cap_q[t.on_idx]
    rows = t.load_row[served]
    np.add.at(p, rows, d.load_p[served] * load_scale)
    np.add.at(q, rows, d.load_q[served] * load_scale)
    Pb = t.subtree_sum(p)   # (n_used,) downstream sums
    Qb = t.subtree_sum(q)
    drop = (t.r * Pb + t.x * Qb) * t.coef
    U = v0 * v0 - 2.0 * t.path_sum(drop)
    W = U * t.T
    sweeps = int(feeder.settings.loss_sweeps)
    collapsed = False
    if sweeps and len(t.used):
        # DistFlow with its loss terms (Baran & Wu 1989), by fixed-point sweeps from the LinDistFlow
        # point: l = (P^2 + Q^2) / W_send on every used branch adds r l and x l to the flows of the
        # branch and all above it, and W_child = a W_parent - c (2 (r P + x Q) - (r^2 + x^2) l)
        p_c, q_c = p[t.child_row], q[t.child_row]
        z2 = t.r * t.r + t.x * t.x
        step = np.inf
        for _ in range(sweeps):
            w_send = np.maximum(W[t.parent_row] * t.send_mul, 1e-6)
            ell = (Pb * Pb + Qb * Qb) / w_send
            P_new = t.lu.solve(p_c + t.r * ell)
            Q_new = t.lu.solve(q_c + t.x * ell)
            drop = (t.r * P_new + t.x * Q_new - 0.5 * z2 * ell) * t.coef
            W_new = (v0 * v0 - 2.0 * t.path_sum(drop)) * t.T
            new_step = float(np.max(np.abs(W_new - W)))
            if not np.all(np.isfinite(W_new)) or W_new.min() <= 0.25 or new_step > step:
                collapsed = True  # the sweeps diverge: no power-flow solution near (voltage collapse)
                break
            Pb, Qb, W, step = P_new, Q_new, W_new, new_step
            if step < 1e-10:
                break
    v = np.full(nb, np.nan)
    v[t.on_idx] = np.sqrt(np.maximum(W, 0.0))
    pk = np.zeros(nl)
    qk = np.zeros(nl)
    pk[t.used] = Pb * S_BASE_KVA
    qk[t.used] = Qb * S_BASE_KVA
    loading = np.hypot(pk, qk) * d.inv_rating
    starved = np.zeros(nb, bool)
    starved[t.on_idx] = t.starved
    return LinDistFlowResult(v, pk, qk, loading, t.direction, on, served, feeder, v0, starved, collapsed)


def within_limits(feeder, switch_closed=None, load_served=None, limits: PowerFlowLimits | None = None,
                  **kwargs) -> bool:
    """Whether the LinDistFlow solution satisfies ``limits`` (False for a non-radial network)."""
    try:
        res = lindistflow(feeder, switch_closed, load_served, limits, **kwargs)
    except NonRadialError:
        return False
    return res.feasible(limits)


def limit_excess(feeder, switch_closed=None, load_served=None, limits: PowerFlowLimits | None = None,
                 **kwargs) -> np.ndarray | None:
    """:meth:`LinDistFlowResult.excess` of the LinDistFlow solution (None for a non-radial network)."""
    try:
        res = lindistflow(feeder, switch_closed, load_served, limits, **kwargs)
    except NonRadialError:
        return None
    return res.excess(limits)
