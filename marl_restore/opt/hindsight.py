"""Hindsight lower bound on the ENS of any dispatch policy for one scenario (HiGHS).

The bound solves a relaxation of the simulator's rules with full information: every fault is
known at t=0 with its true repair and clearing time, travel is a lower bound (the free-flow drive
from the nearest depot at the lowest travel-time inflation, and none between jobs), switching is
ideal (any section reachable from the source over fault-free sections is served, radiality and
power-flow limits are dropped), a closed road opens when its water recedes or (tree-blocked
ones) as soon as a crew could have driven there and cleared it, fuses need no re-fusing, patrols no time, and crew work is a
divisible quantity. Time runs in buckets on the hourly grid of the load multiplier (1 h over
the first day, 2 h over the next two, 4 h after: :func:`bucket_edges_h`).

Variables (per bucket ``t``):

* ``f[c, t]``: cumulative fraction of job ``c``'s rebuild done by the end of ``t`` (and ``g[c, t]``
  for its tree clearing), non-decreasing, increments at most ``rho * available_h / duration``:
  ``rho`` is the work rate of the most crews a job takes (``1 / join_factor`` for two; one crew
  clears a span);
  ``available_h`` is the part of the bucket after the job's release (the earliest arrival of a
  crew that can do it);
* ``z[j, t]``: section ``j`` is free of faults (``z <= f`` and ``z <= g`` for its jobs);
* ``y[s, t]``: the load of section ``s`` is served: ``y <= z[j, t]`` for every faulted section
  ``j`` that lies on *every* path from the source to ``s`` (its dominators in the section graph
  over all devices, normally open ties included); a load behind a damaged service transformer
  also needs that transformer (``v <= y``, ``v <= f``).

Crew capacity, with ``W_G(t)`` the on-shift hours by the end of ``t`` of the crews of group ``G``
under the nominal rotation (``SimConfig.first_shift_h``, ``shift_h``, ``rest_h``): cumulative
rebuild work ``<= W_repair``, clearing ``<= W_clear``, both together ``<= W_either``, and per bucket
at most one hour per crew that has arrived. A shift can only start later than nominal (a crew that
finishes a switching in overtime rests from then), and under the ``handover`` rule no rebuild or
clearing is done in overtime, so the cumulative form holds for every policy. Under the paper's
``fit`` rule a crew finishes its job past its shift end: every crew then counts as on shift from
its first shift start (a weaker bound, still valid).

Every real schedule maps to a feasible point of this model with an objective no larger than its
ENS: a load is served only when its bus is reached over closed devices through sections without
an unrepaired fault (a fault trips the device above it, which darkens everything below) and its
service transformer is intact; so ``y`` = the served share of a bucket is at most the completion
fraction at the bucket's end of every job on every path. The minimum of the model is therefore a
lower bound on the ENS of any policy on the scenario, and the MIP variant (``integer=True``: a
job counts only once complete, binary ``w[c, t] <= f[c, t]``) gives HiGHS's MIP dual bound, which
is valid whether or not the search finishes in its time limit.

The model's solution also gives a plan: the order in which jobs complete
(:attr:`HindsightResult.completion_h`), which the hindsight incumbent follows in the real simulator
(:class:`marl_restore.policies.hindsight.HindsightPolicy`).
"""

from __future__ import annotations

import heapq
import math
import time
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import breadth_first_order, dijkstra

from ..sim.fleet import Fleet
from ..sim.metrics import hourly_integral
from ._highs import LinearModel, solve

__all__ = ["HindsightResult", "hindsight_bound", "section_dominators", "duty_hours", "release_h", "arrival_by_crew_h", "road_windows_h", "bucket_edges_h",
           "restoration_order"]


@dataclass(frozen=True, eq=False)
class HindsightResult:
    """The bound for one scenario.

    Attributes:
        bound_mwh: a valid lower bound on the ENS of any policy (MWh).
        objective_mwh: the model's value at the solution found (equal to ``bound_mwh`` for the LP).
        status: HiGHS status.
        jobs: component index of every job (the scenario's damaged components).
        completion_h: per job, when the model's plan completes it (the end of the first bucket at
            which its rebuild and clearing fractions reach 1; ``inf`` if it does not within the
            horizon or the job restores nothing).
        seconds: time to build and solve.
        n_vars / n_rows: model size.
    """

    bound_mwh: float
    objective_mwh: float
    status: str
    jobs: np.ndarray
    completion_h: np.ndarray
    seconds: float
    n_vars: int
    n_rows: int


def section_dominators(topo) -> list[np.ndarray]:
    """Per section ``s``: the sections on every path from the source to ``s`` (``s`` and the source
    section included) in the graph of sections joined by all devices (ties closed, fuses in)."""
    n = topo.n_sections
    e = topo.device_sections
    src = topo.source_section
    adj = sp.csr_matrix((np.ones(2 * len(e)), (np.r_[e[:, 0], e[:, 1]], np.r_[e[:, 1], e[:, 0]])), shape=(n, n))
    dom = [{s, src} for s in range(n)]
    for j in range(n):
        if j == src:
            continue
        keep = np.ones(n, bool)
        keep[j] = False
        sub = sp.diags(keep.astype(float)) @ adj @ sp.diags(keep.astype(float))
        reach = np.zeros(n, bool)
        reach[breadth_first_order(sp.csr_matrix(sub), src, directed=False, return_predecessors=False)] = True
        for s in np.flatnonzero(~reach & keep):
            dom[s].add(j)
    return [np.array(sorted(d), np.int64) for d in dom]


def duty_hours(cfg, fleet: Fleet, t: np.ndarray, first_site_h: np.ndarray | None = None) -> np.ndarray:
    """Working hours each crew can have by each time in ``t`` under the nominal rotation, shape
    ``(K, len(t))``: its on-shift hours, less those of its first shift before ``first_site_h`` (the
    earliest it can stand at any job). Under the ``fit`` rule every crew counts as on shift from
    its first shift start (or first site) on."""
    t = np.asarray(t, float)
    out = np.zeros((fleet.K, len(t)))
    for k in range(fleet.K):
        s = float(fleet.first_shift_h[k])
        site = s if first_site_h is None else max(s, float(first_site_h[k]))
        if cfg.job_rule == "fit":
            out[k] = np.clip(t - max(float(fleet.arrival_h[k]), site), 0.0, None)
            continue
        period = cfg.shift_h + cfg.rest_h
        n = int(math.ceil(max(float(t.max(initial=0.0)) - s, 0.0) / period)) + 1
        for i in range(n):
            a = s + i * period
            lo = max(a, site) if i == 0 else a
            out[k] += np.clip(t - lo, 0.0, max(a + cfg.shift_h - lo, 0.0))
    return out


def road_windows_h(feeder, fleet: Fleet, scenario, config, h_per_km: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per road segment: ``(close_h, open_h)``, the interval in which it cannot be entered (inf,
    inf for a segment that never closes). It closes at ``road_close_h`` and opens when its water
    recedes (``road_reopen_h``) or, if crews may clear it, no earlier than the first shift start of
    any crew plus its free-flow drive to the segment (after the closure) plus the clearing time.
    Entering just before the closure counts as getting through (optimistic, hence valid)."""
    roads = feeder.roads
    closed = np.asarray(scenario.road_closed, bool)
    close = np.where(closed, np.maximum(np.asarray(scenario.road_close_h, float), 0.0), np.inf)
    reopen = np.where(closed, np.nan_to_num(np.asarray(scenario.road_reopen_h, float), nan=np.inf), np.inf)
    clearable = closed & np.asarray(scenario.road_clearable, bool) & bool(config.tree_work)
    if clearable.any():
        adj = roads.adjacency(np.ones(roads.n_edges, bool))
        depots = sorted({int(d) for d in fleet.depot})
        dist = np.atleast_2d(dijkstra(adj, directed=False, indices=[int(roads.depot_node[d]) for d in depots]))
        ends = roads.edges
        clear_h = np.nan_to_num(np.asarray(scenario.road_clear_h, float), nan=0.0)
        for k in range(fleet.K):
            d = dist[depots.index(int(fleet.depot[k]))]
            reach = np.minimum(d[ends[:, 0]], d[ends[:, 1]]) * h_per_km[k]
            start = max(float(fleet.first_shift_h[k]), float(fleet.arrival_h[k]))
            cleared = np.maximum(start + reach, close) + clear_h
            reopen = np.where(clearable, np.minimum(reopen, cleared), reopen)
    return close, reopen


def _earliest_arrival(roads, close: np.ndarray, reopen: np.ndarray, src: int, t0: float,
                      h_per_km: float, rho=None) -> np.ndarray:
    """Earliest arrival at every road node leaving ``src`` at ``t0``; a segment cannot be entered in
    ``[close, reopen)``. With ``rho`` (a non-increasing travel-time inflation) a segment entered at
    ``t`` takes ``rho(t)`` times its free-flow time: a trip keeps the speed of its start, when the
    inflation was at least as high. Waiting is allowed and arrival times are non-decreasing in the
    departure time, so Dijkstra on arrival times is exact."""
    n = roads.n_nodes
    e = roads.edges
    eff = roads.effective_length_km * h_per_km
    infl = (lambda t: 1.0) if rho is None else (lambda t: float(rho(t)))
    tails = np.r_[e[:, 0], e[:, 1]]
    order = np.argsort(tails, kind="stable")
    head = np.r_[e[:, 1], e[:, 0]][order]
    seg = np.r_[np.arange(len(e)), np.arange(len(e))][order]
    start = np.searchsorted(tails[order], np.arange(n + 1))
    arr = np.full(n, np.inf)
    arr[src] = t0
    heap = [(t0, int(src))]
    done = np.zeros(n, bool)
    while heap:
        t, u = heapq.heappop(heap)
        if done[u]:
            continue
        done[u] = True
        for j in range(start[u], start[u + 1]):
            v, g = int(head[j]), int(seg[j])
            depart = t if (t < close[g] or t >= reopen[g]) else reopen[g]
            tv = depart + infl(depart) * eff[g]
            if tv < arr[v]:
                arr[v] = tv
                heapq.heappush(heap, (tv, v))
    return arr


def arrival_by_crew_h(feeder, fleet: Fleet, scenario, horizon_h: float, config=None) -> np.ndarray:
    """Per crew and component, shape ``(K, n_components)``: the earliest time the crew can be on
    site: from its depot (and the depot's off-road leg) at its first shift start, over the roads as
    they close and can open (:func:`road_windows_h`; all open when ``config`` is None), each segment
    at the travel-time inflation of the moment it is entered when the inflation only falls over the
    horizon (the scenario's schedule), else at its lowest."""
    roads = feeder.roads
    rho = scenario.rho
    rho_min = float(np.min(rho(np.array([0.0, min(rho.t_end_h, horizon_h), horizon_h]))))
    falling = float(rho(0.0)) >= float(rho(horizon_h)) and float(rho(0.0)) >= float(rho(min(rho.t_end_h, horizon_h)))
    h_per_km = rho_min / fleet.speed_kmph
    if config is not None:
        close, reopen = road_windows_h(feeder, fleet, scenario, config, h_per_km)
    else:
        close = reopen = np.full(roads.n_edges, np.inf)
    out = np.full((fleet.K, feeder.components.n), np.inf)
    seen: dict[tuple, np.ndarray] = {}
    for k in range(fleet.K):
        t0 = max(float(fleet.first_shift_h[k]), float(fleet.arrival_h[k]))
        # the crew stands at its depot, off the road by the depot's leg
        t0 += float(roads.depot_leg_km[int(fleet.depot[k])]) * float(h_per_km[k]) * (
            float(rho(t0)) / rho_min if falling else 1.0)
        key = (int(fleet.depot[k]), t0, float(h_per_km[k]))
        if key not in seen:
            if falling:  # inflation rho(t) / rho_min on top of the rho_min speed
                seen[key] = _earliest_arrival(roads, close, reopen, int(roads.depot_node[key[0]]), t0, key[2],
                                              lambda t: rho(t) / rho_min)
            else:
                seen[key] = _earliest_arrival(roads, close, reopen, int(roads.depot_node[key[0]]), t0, key[2])
        at = seen[key][roads.component_node]
        leg = roads.component_leg_km * h_per_km[k]
        out[k] = at + (rho(np.minimum(at, horizon_h)) / rho_min * leg if falling else leg)
    return out


def release_h(feeder, fleet: Fleet, scenario, crews: np.ndarray, horizon_h: float, config=None) -> np.ndarray:
    """Per component: the earliest time one of ``crews`` can be on site (:func:`arrival_by_crew_h`)."""
    if not np.any(crews):
        return np.full(feeder.components.n, np.inf)
    return arrival_by_crew_h(feeder, fleet, scenario, horizon_h, config)[np.asarray(crews, bool)].min(axis=0)


class _Vars:
    def __init__(self):
        self.n = 0
        self.lo: list[np.ndarray] = []
        self.hi: list[np.ndarray] = []
        self.c: list[np.ndarray] = []
        self.integer: list[np.ndarray] = []

    def add(self, shape, lo=0.0, hi=1.0, cost=0.0, integer=False) -> np.ndarray:
        size = int(np.prod(shape))
        idx = np.arange(self.n, self.n + size).reshape(shape)
        self.n += size
        self.lo.append(np.broadcast_to(np.asarray(lo, float), (size,)).copy() if np.ndim(lo) == 0
                       else np.asarray(lo, float).ravel())
        self.hi.append(np.broadcast_to(np.asarray(hi, float), (size,)).copy() if np.ndim(hi) == 0
                       else np.asarray(hi, float).ravel())
        self.c.append(np.broadcast_to(np.asarray(cost, float), (size,)).copy() if np.ndim(cost) == 0
                      else np.asarray(cost, float).ravel())
        self.integer.append(np.full(size, bool(integer)))
        return idx


class _Rows:
    def __init__(self):
        self.r: list[np.ndarray] = []
        self.cidx: list[np.ndarray] = []
        self.v: list[np.ndarray] = []
        self.lo: list[float] = []
        self.hi: list[float] = []

    def add(self, cols, vals, lo=-np.inf, hi=np.inf) -> None:
        """One row per leading index: ``cols`` and ``vals`` of shape (n_rows, n_terms)."""
        cols = np.atleast_2d(np.asarray(cols, np.int64))
        vals = np.broadcast_to(np.asarray(vals, float), cols.shape)
        m = cols.shape[0]
        base = len(self.lo)
        self.r.append(np.repeat(np.arange(base, base + m), cols.shape[1]))
        self.cidx.append(cols.ravel())
        self.v.append(vals.ravel())
        self.lo.extend(np.broadcast_to(np.asarray(lo, float), (m,)).tolist())
        self.hi.extend(np.broadcast_to(np.asarray(hi, float), (m,)).tolist())

    def matrix(self, n_cols: int) -> sp.csr_matrix:
        if not self.r:
            return sp.csr_matrix((0, n_cols))
        r, c, v = np.concatenate(self.r), np.concatenate(self.cidx), np.concatenate(self.v)
        keep = v != 0
        return sp.csr_matrix((v[keep], (r[keep], c[keep])), shape=(len(self.lo), n_cols))


def bucket_edges_h(horizon_h: float, fine_h: float = 1.0) -> np.ndarray:
    """Bucket edges over ``[0, horizon_h]``: ``fine_h`` buckets for the first day, twice that over
    the next two days, four times after (most of the ENS and every early decision sit in the
    first day; later buckets only loosen the bound a little)."""
    if not (fine_h > 0 and abs(round(1.0 / fine_h) - 1.0 / fine_h) < 1e-9):
        raise ValueError(f"hindsight_bound fine_h = {fine_h}: must divide one hour (1, 0.5, 0.25, ...)")
    edges = [0.0]
    while edges[-1] < horizon_h - 1e-9:
        t = edges[-1]
        step = fine_h if t < 24 - 1e-9 else (2 * fine_h if t < 72 - 1e-9 else 4 * fine_h)
        edges.append(min(t + step, horizon_h))
    return np.asarray(edges)


def hindsight_bound(feeder, config, scenario, fine_h: float = 1.0, integer: bool = False,
                    time_limit_s: float = 60.0) -> HindsightResult:
    """Lower bound on the ENS (MWh) of any policy on ``scenario`` (see the module docstring).

    Args:
        feeder: the feeder the scenario was drawn on.
        config: the :class:`~marl_restore.sim.SimConfig` the policies run under.
        scenario: the scenario (its true damage and durations are used).
        fine_h: bucket length of the first day (:func:`bucket_edges_h`); must divide 1 h.
        integer: solve the MIP (jobs count only once complete) instead of the LP.
        time_limit_s: HiGHS time limit (the MIP's dual bound is valid at any stop; an LP stopped
            early gives no bound: ``bound_mwh`` is then 0).
    """
    t_start = time.perf_counter()
    cfg = config
    topo = feeder.topology
    fleet = Fleet.build(cfg, len(feeder.depots))
    H = float(cfg.horizon_h)
    edges = bucket_edges_h(H, fine_h)
    t0, t1 = edges[:-1], edges[1:]
    T = len(t0)
    dt = t1 - t0
    mult = np.asarray(scenario.load_multiplier, float)
    cum = np.r_[0.0, np.cumsum(mult)]
    m_t = np.array([hourly_integral(mult, cum, a, b) for a, b in zip(t0, t1)])  # load-hours of 1 kW
    total_kw = float(topo.load_kw.sum())
    full_mwh = total_kw * float(m_t.sum()) / 1000.0

    damaged = np.asarray(scenario.damaged, bool)
    jobs = np.flatnonzero(damaged)
    nj = len(jobs)
    rep_h = np.nan_to_num(np.asarray(scenario.repair_h, float)[jobs], nan=0.0)
    clear = np.asarray(scenario.needs_clearing, bool)[jobs] & bool(cfg.tree_work)
    clr_h = np.where(clear, np.nan_to_num(np.asarray(scenario.clear_h, float)[jobs], nan=0.0), 0.0)
    can_rep, can_clr = fleet.can_repair, fleet.can_clear
    arrive = arrival_by_crew_h(feeder, fleet, scenario, H, cfg)[:, jobs]  # (K, nj)
    inf = np.full(nj, np.inf)
    rel_rep = arrive[can_rep].min(axis=0) if can_rep.any() else inf
    rel_clr = arrive[can_clr].min(axis=0) if can_clr.any() else inf
    rho = 1.0 if cfg.max_crews_per_job < 2 else 1.0 / cfg.join_factor

    is_svc = topo.comp_is_service[jobs]
    sec_of = topo.comp_section[jobs]
    faulted = sorted({int(x) for x in sec_of[~is_svc]})
    dom = section_dominators(topo)
    load_sec = topo.bus_section[topo.load_bus]
    svc_job = {int(c): i for i, c in enumerate(jobs) if topo.comp_is_service[c]}

    V, R = _Vars(), _Rows()
    # progress variables: a job's rebuild (f) and clearing (g) fractions by the end of each bucket,
    # only for the work it has; a fraction cannot grow before the job's release
    def progress(dur, rel, rate):
        out = {}
        for i in np.flatnonzero(dur > 0):
            avail = np.clip(t1 - np.maximum(t0, rel[i]), 0.0, None)
            reach = np.minimum(np.cumsum(rate * avail / dur[i]), 1.0)  # the most it can have done
            x = V.add((T,), 0.0, reach)
            prev = np.r_[x[0], x[:-1]]
            R.add(np.stack([x, prev], 1), np.stack([np.ones(T), np.r_[0.0, -np.ones(T - 1)]], 1),
                  0.0, rate * avail / dur[i])  # 0 <= f[t] - f[t-1] <= rate * available / duration
            out[int(i)] = x
        return out

    f = progress(rep_h, rel_rep, rho)
    g = progress(clr_h, rel_clr, 1.0)  # one crew clears a span
    # crew capacity: cumulative on-shift hours, and per bucket one hour per crew that has arrived
    # a crew works no job before it can stand at one (that of its skills)
    first_site = np.full(fleet.K, np.inf)
    for k in range(fleet.K):
        need = (rep_h > 0) if can_rep[k] else np.zeros(nj, bool)
        need = need | ((clr_h > 0) if can_clr[k] else False)
        if need.any():
            first_site[k] = arrive[k, need].min()
    duty = duty_hours(cfg, fleet, t1, np.where(np.isfinite(first_site), first_site, 1e18))
    arrived = (fleet.arrival_h[:, None] < t1[None, :]).astype(float)
    for grp, use_f, use_g in ((can_rep, True, False), (can_clr, False, True), (can_rep | can_clr, True, True)):
        terms = ([(f[i], rep_h[i]) for i in f] if use_f else []) + ([(g[i], clr_h[i]) for i in g] if use_g else [])
        if not terms:
            continue
        C = np.stack([x for x, _ in terms], 1)  # (T, n_terms)
        W = np.array([w for _, w in terms])[None, :].repeat(T, 0)
        R.add(C, W, -np.inf, duty[grp].sum(axis=0))
        Cp = np.vstack([C[:1], C[:-1]])
        Wp = np.vstack([np.zeros((1, C.shape[1])), -W[1:]])
        R.add(np.hstack([C, Cp]), np.hstack([W, Wp]), -np.inf, arrived[grp].sum(axis=0) * dt)

    def done_of(i):
        """Variables that must all be complete for job ``i`` to count as done."""
        return [x[i] for x in (f, g) if i in x]

    if integer:  # a job counts only once complete: binary w <= every fraction of it
        done = {}
        for i in range(nj):
            parts = done_of(i)
            if not parts:
                continue
            w = V.add((T,), integer=True)
            for x in parts:
                R.add(np.stack([w, x], 1), np.array([1.0, -1.0]), -np.inf, 0.0)
            done[i] = [w]
    else:
        done = {i: done_of(i) for i in range(nj)}
    z = {}
    for j in faulted:
        parts = [x for i in np.flatnonzero((sec_of == j) & ~is_svc) for x in done.get(int(i), [])]
        if not parts:
            continue  # its faults need no work (cannot happen with positive durations)
        z[j] = V.add((T,))
        for x in parts:
            R.add(np.stack([z[j], x], 1), np.array([1.0, -1.0]), -np.inf, 0.0)
    # served load: per section (loads without a damaged service transformer) and per such load
    sec_kw = np.zeros(topo.n_sections)
    svc_loads = []
    for li, sct in enumerate(load_sec):
        c = int(topo.load_service_comp[li])
        if c >= 0 and c in svc_job:
            svc_loads.append(li)
        else:
            sec_kw[sct] += topo.load_kw[li]
    y: dict[int, np.ndarray | None] = {}
    const_kw = 0.0
    need_y = {int(load_sec[li]) for li in svc_loads}
    for sct in range(topo.n_sections):
        blockers = [j for j in dom[sct] if j in z]
        if not blockers:
            y[sct] = None
            const_kw += sec_kw[sct]
            continue
        if sec_kw[sct] <= 0 and sct not in need_y:
            continue
        y[sct] = V.add((T,), cost=-sec_kw[sct] * m_t / 1000.0)
        for j in blockers:
            R.add(np.stack([y[sct], z[j]], 1), np.array([1.0, -1.0]), -np.inf, 0.0)
    for li in svc_loads:
        sct, i = int(load_sec[li]), svc_job[int(topo.load_service_comp[li])]
        v = V.add((T,), cost=-topo.load_kw[li] * m_t / 1000.0)
        for x in done.get(i, []):
            R.add(np.stack([v, x], 1), np.array([1.0, -1.0]), -np.inf, 0.0)
        if y.get(sct) is not None:
            R.add(np.stack([v, y[sct]], 1), np.array([1.0, -1.0]), -np.inf, 0.0)
    offset = full_mwh - const_kw * float(m_t.sum()) / 1000.0
    completion = np.full(nj, np.inf)
    if V.n == 0:
        return HindsightResult(float(max(offset, 0.0)), float(max(offset, 0.0)), "Empty", jobs, completion,
                               time.perf_counter() - t_start, 0, 0)
    model = LinearModel(np.concatenate(V.c), np.concatenate(V.lo), np.concatenate(V.hi), R.matrix(V.n),
                        np.asarray(R.lo), np.asarray(R.hi), np.concatenate(V.integer) if integer else None)
    sol = solve(model, time_limit_s=time_limit_s)
    bound = offset + sol.bound if np.isfinite(sol.bound) else 0.0
    obj = offset + sol.objective if np.isfinite(sol.objective) else float("nan")
    if len(sol.x):
        for i in range(nj):
            parts = done_of(i)
            if not parts:
                completion[i] = 0.0
                continue
            frac = np.min(np.stack([sol.x[x] for x in parts]), axis=0)
            hit = np.flatnonzero(frac >= 1.0 - 1e-6)
            if len(hit):
                completion[i] = t1[hit[0]]
    # the solver's optimum is exact up to its tolerances: shave it so that it stays a bound
    bound = max(0.0, bound - 1e-6 * max(1.0, abs(bound)))
    return HindsightResult(float(bound), float(obj), sol.status, jobs, completion,
                           time.perf_counter() - t_start, int(V.n), int(len(R.lo)))


def restoration_order(feeder, config, scenario) -> np.ndarray:
    """A sequence of the scenario's damaged components from the model's structure (full information).

    Faulted sections form a forest: the parent of a faulted section is the deepest faulted section
    among its dominators (every path from the source crosses it), so a section can be lit only after
    all its ancestors are repaired. Each node weighs the kW it lights once it and its ancestors are
    done (its own loads and those of the fault-free sections whose deepest faulted dominator it is);
    a damaged service transformer is a leaf under its section's node weighing its own load. Each
    node's work is its jobs' true single-crew repair hours plus half the clearing (tree crews do
    that in parallel). Horn's rule for a single machine with out-tree precedence then merges,
    repeatedly, the node of highest weight-per-hour into its parent (the parent's sequence followed
    by the child's), which minimises the weighted completion time on one crew; the roots' sequences
    follow in order of their ratios. Jobs inside a node come longest first (so that parallel crews
    finish the node together). Components that light nothing come last, by repair time.
    """
    topo = feeder.topology
    damaged = np.asarray(scenario.damaged, bool)
    jobs = np.flatnonzero(damaged)
    if not len(jobs):
        return jobs
    rep = np.nan_to_num(np.asarray(scenario.repair_h, float), nan=0.0)
    clr = np.where(np.asarray(scenario.needs_clearing, bool) & bool(config.tree_work),
                   np.nan_to_num(np.asarray(scenario.clear_h, float), nan=0.0), 0.0)
    work = rep + 0.5 * clr
    dom = section_dominators(topo)
    sec_jobs: dict[int, list[int]] = {}
    svc_jobs = []
    for c in jobs:
        if topo.comp_is_service[c]:
            svc_jobs.append(int(c))
        else:
            sec_jobs.setdefault(int(topo.comp_section[c]), []).append(int(c))
    faulted = set(sec_jobs)
    # depth of each section along its dominator chain (the chain is ordered by its length)
    def deepest(sct: int, exclude_self: bool) -> int:
        cands = [j for j in dom[sct] if j in faulted and not (exclude_self and j == sct)]
        return int(max(cands, key=lambda j: len(dom[j]))) if cands else -1

    nodes: dict[int, dict] = {}
    for j in faulted:
        nodes[j] = {"w": 0.0, "p": float(sum(work[c] for c in sec_jobs[j])), "seq": sorted(sec_jobs[j], key=lambda c: -work[c]),
                    "parent": deepest(j, True)}
    load_sec = topo.bus_section[topo.load_bus]
    svc_of = {int(topo.load_service_comp[li]): li for li in range(len(load_sec)) if topo.load_service_comp[li] >= 0}
    for li, sct in enumerate(load_sec):
        c = int(topo.load_service_comp[li])
        if c >= 0 and damaged[c]:
            continue  # weighs on its transformer's leaf
        j = deepest(int(sct), False)
        if j >= 0:
            nodes[j]["w"] += float(topo.load_kw[li])
    for c in svc_jobs:
        li = svc_of.get(c)
        kw = float(topo.load_kw[li]) if li is not None else 0.0
        parent = deepest(int(load_sec[li]), False) if li is not None else -1
        nodes[("svc", c)] = {"w": kw, "p": float(work[c]), "seq": [c], "parent": parent}
    # Horn's rule: merge the best non-root node into its parent until only roots remain
    alive = dict(nodes)
    while True:
        cand = [k for k, v in alive.items() if v["parent"] != -1]
        if not cand:
            break
        k = max(cand, key=lambda k: (alive[k]["w"] / max(alive[k]["p"], 1e-9), str(k)))
        par = alive[k]["parent"]
        pn = alive[par]
        pn["w"] += alive[k]["w"]
        pn["p"] += alive[k]["p"]
        pn["seq"] = pn["seq"] + alive[k]["seq"]
        for v in alive.values():
            if v["parent"] == k:
                v["parent"] = par
        del alive[k]
    roots = sorted(alive.values(), key=lambda v: (-v["w"] / max(v["p"], 1e-9), v["seq"][0]))
    order = [c for v in roots if v["w"] > 0 for c in v["seq"]]
    rest = sorted((c for v in roots if v["w"] <= 0 for c in v["seq"]), key=lambda c: work[c])
    return np.asarray(order + rest, np.int64)
