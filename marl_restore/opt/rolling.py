"""The epoch model of the rolling-horizon MILP dispatcher (HiGHS).

At a replan epoch (a decision time) the dispatcher knows the crews, the known unrepaired damage
with its estimated remaining work, travel times on the open roads and the switching structure.
:class:`EpochProblem` holds that knowledge in plain arrays (the policy in
:mod:`marl_restore.policies.milp` builds it from the observations); :func:`solve_epoch` chooses
one task per crew due now (or none), co-optimising repairs, joins, re-fusing and switching.

Time runs in buckets from now (``edges_h``: fine inside the look-ahead, coarser after). The
objective is the weighted energy not supplied over the buckets plus a travel term:

``min  sum_g P_g sum_t w_t (1 - y[g, t])  +  travel_weight * sum_a tau_a x_a``

* ``x_a`` (binary): candidate ``a`` = (crew due now, task) is the crew's next task. Only tasks the
  crew can *start within the look-ahead* are candidates (its travel, plus a clearing wait, at most
  ``lookahead_h``). A crew takes at most one task, a task at most ``cap`` new crews.
* A repair job ``j`` (remaining single-crew work ``d_j``) progresses by the fraction
  ``f[j, t] <= base_j(t) + sum_a x_a prog_a(t) + p[j, t]``: ``base`` is the work of the crews
  already on it, ``prog_a(t) = r_a * (min(t, shift_end) - s_a)^+ / d_j`` that of the candidate
  (start ``s_a``; rate 1 alone, ``1 / join_factor - 1`` when joining a crew), and ``p`` the
  *pool*: after the look-ahead every crew's remaining duty hours are a divisible resource,
  ``sum_j d_j p[j, t] + sum_a x_a hours_a(t) <= W(t)`` (``hours_a``: the hours the candidate's crew
  spends on its own job past the look-ahead), with at most ``pool_rate`` per job. The pool is
  the value of the work that runs past the window: the fluid (LP) relaxation of scheduling what
  remains, which ranks jobs by Smith's ratio like the time-indexed LP of weighted completion.
* A switching option ``o`` (one device operation, or an isolation followed by a tie closure)
  serves the sections it gains from the bucket share after its completion:
  ``u_o(t) = sum_a x_a share_a(t)``.
* An opening cuts the sections below it off for the rest of the horizon unless a tie back-feeds
  them: ``y[g, t] <= 1 - u_o(t)`` for every option ``o`` that cuts group ``g`` (re-closing waits
  until no crew works below, so an isolation is worth its gain only when that load would stay
  dark anyway).
* A *group* ``g`` of dark sections with the same blockers and options (MW weight ``P_g``, critical
  loads counted ``1 + critical_weight`` times by the policy) is served at
  ``y[g, t] <= q[g, t] + sum_o u_o(t)``, ``q[g, t] <= f[j, t]`` for every blocker ``j`` (the known
  faults whose protective device darkens it, blown fuses on its path, a damaged service
  transformer), ``0 <= y <= 1``.

Approximations, stated: loads are at their nominal level (the multiplier is not observed);
served load grows with the *fraction* of the blocking work done (the time-indexed LP relaxation
of completion, exact for single-job blocks at bucket resolution only in the limit); the pool
drives nowhere; switching options do not compose (each is valued on the current configuration);
hidden damage is not planned for (patrols find it). The binary variables are only the due crews'
choices, so the model stays small (a few hundred binaries) and HiGHS solves most epochs to
optimality well inside a 1 s cap; ``time_limit_s`` is a hard limit on the solve and the build
is timed with it (:attr:`EpochPlan.seconds`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ._highs import LinearModel, solve

__all__ = ["EpochProblem", "EpochPlan", "solve_epoch", "epoch_edges_h", "worked_h"]


def epoch_edges_h(lookahead_h: float = 2.0, horizon_h: float = 48.0, window_step_h: float = 1.0) -> np.ndarray:
    """Bucket edges from now: ``window_step_h`` inside the look-ahead, then 2 h to 12 h, 4 h to 24 h,
    8 h after, up to ``horizon_h`` (the look-ahead end is always an edge). Coarse buckets past the
    window keep the model small: only the pool's fluid schedule lives there."""
    if not lookahead_h > 0 or not horizon_h > 0 or not window_step_h > 0:
        raise ValueError(f"epoch buckets: lookahead_h={lookahead_h}, horizon_h={horizon_h}, "
                         f"window_step_h={window_step_h} must be > 0")
    horizon_h = max(float(horizon_h), float(lookahead_h))
    edges = [0.0]
    while edges[-1] < lookahead_h - 1e-9:
        edges.append(min(edges[-1] + window_step_h, lookahead_h))
    while edges[-1] < horizon_h - 1e-9:
        t = edges[-1]
        step = 2.0 if t < 12 - 1e-9 else (4.0 if t < 24 - 1e-9 else 8.0)
        edges.append(min(t + step, horizon_h))
    return np.asarray(edges)


@dataclass
class EpochProblem:
    """What the dispatcher knows at one epoch, as the model reads it (times in hours from now).

    Jobs (``n_jobs``): ``work_h`` remaining single-crew work; ``base_rate`` the fraction per hour
    done by the crews already on it (0 for none); ``base_until_h`` when those crews stop (their
    shift end); ``pool_release_h`` the earliest the pool may work it (at least the look-ahead;
    later for a tree still to clear); ``cap`` new due crews it may take.

    Candidates (``n_cand``): ``cand_crew`` (index into ``crews``), ``cand_job`` (job index or -1),
    ``cand_options`` (per candidate a list of ``(option, done_h)``: the options it completes and
    when; an isolation that enables a tie closure completes two), ``cand_start_h`` (work start),
    ``cand_rate`` (fraction of the job's work per hour, 1 for a single crew), ``cand_travel_h``,
    ``cand_shift_end_h`` (the crew stops working then) and ``cand_action`` (the env action it
    stands for; candidates with the same action exclude each other).

    Nodes (the supply tree of sections): ``node_parent`` (-1 at the top) and ``node_jobs`` (the
    jobs that darken the node's subtree: the faults whose protective device feeds it, the blown
    fuse that feeds it). A node is lit when its jobs and every ancestor's are done.

    Groups (``n_groups``): ``group_mw`` weights, ``group_node`` (-1: none), ``group_jobs`` (jobs
    of the group's own, e.g. a damaged service transformer), ``group_options`` (options that light
    it) and ``group_cuts`` (options that cut it off: an opening leaves the sections below it dark
    until someone closes it again, which the model does not plan) index lists.
    ``pool_hours_h``: cumulative pool hours by each bucket end (0 inside the look-ahead).
    ``tail_h``: hours after the last edge that the final bucket's service lasts (the rest of the
    episode). ``crews``: the due crews' names (the plan maps them to actions).
    """

    edges_h: np.ndarray
    lookahead_h: float
    work_h: np.ndarray
    base_rate: np.ndarray
    base_until_h: np.ndarray
    pool_release_h: np.ndarray
    pool_rate: np.ndarray
    cap: np.ndarray
    pool_hours_h: np.ndarray
    group_mw: np.ndarray
    node_parent: np.ndarray
    node_jobs: list
    group_node: np.ndarray
    group_jobs: list
    group_options: list
    group_cuts: list
    n_options: int
    crews: list
    cand_crew: np.ndarray
    cand_job: np.ndarray
    cand_options: list
    cand_start_h: np.ndarray
    cand_rate: np.ndarray
    cand_travel_h: np.ndarray
    cand_shift_end_h: np.ndarray
    cand_action: np.ndarray
    tail_h: float = 0.0
    travel_weight: float = 0.01

    @property
    def n_jobs(self) -> int:
        return len(self.work_h)

    @property
    def n_cand(self) -> int:
        return len(self.cand_crew)


@dataclass
class EpochPlan:
    """The solved epoch: ``actions`` per due crew name (absent: the model gives it no task) and the
    solve record kept by the recorder (:meth:`record`)."""

    actions: dict = field(default_factory=dict)
    status: str = "Empty"
    objective: float = float("nan")
    bound: float = float("nan")
    gap: float = float("nan")
    seconds: float = 0.0
    solve_seconds: float = 0.0
    n_vars: int = 0
    n_rows: int = 0
    n_binaries: int = 0
    warm_started: bool = False
    has_solution: bool = False

    def record(self) -> dict:
        return {"status": self.status, "objective": self.objective, "bound": self.bound, "gap": self.gap,
                "seconds": self.seconds, "solve_seconds": self.solve_seconds, "n_vars": self.n_vars,
                "n_rows": self.n_rows, "n_binaries": self.n_binaries, "warm_started": self.warm_started,
                "has_solution": self.has_solution}


class _Builder:
    """Columns and sparse rows of one model."""

    def __init__(self):
        self.lo, self.hi, self.c, self.integer = [], [], [], []
        self.rows_r, self.rows_c, self.rows_v, self.row_lo, self.row_hi = [], [], [], [], []

    def var(self, lo=0.0, hi=1.0, cost=0.0, integer=False) -> int:
        self.lo.append(float(lo))
        self.hi.append(float(hi))
        self.c.append(float(cost))
        self.integer.append(bool(integer))
        return len(self.lo) - 1

    def row(self, cols, vals, lo=-np.inf, hi=np.inf) -> None:
        r = len(self.row_lo)
        for c, v in zip(cols, vals):
            if v != 0.0:
                self.rows_r.append(r)
                self.rows_c.append(int(c))
                self.rows_v.append(float(v))
        self.row_lo.append(float(lo))
        self.row_hi.append(float(hi))

    def model(self) -> LinearModel:
        n = len(self.lo)
        A = sp.csr_matrix((self.rows_v, (self.rows_r, self.rows_c)), shape=(len(self.row_lo), n))
        return LinearModel(np.array(self.c), np.array(self.lo), np.array(self.hi), A, np.array(self.row_lo),
                           np.array(self.row_hi), np.array(self.integer))


def worked_h(t: np.ndarray, start: float, stop: float, after: float = 0.0) -> np.ndarray:
    """Hours worked by each time ``t`` on an interval ``[start, stop)``, counting only after ``after``."""
    lo = max(start, after)
    return np.clip(np.minimum(t, stop) - lo, 0.0, None)


def _depth(parent: np.ndarray, v: int) -> int:
    d = 0
    while parent[v] >= 0:
        v = int(parent[v])
        d += 1
    return d


def solve_epoch(p: EpochProblem, time_limit_s: float = 1.0, warm: dict | None = None,
                mip_rel_gap: float = 1e-2) -> EpochPlan:
    """Build and solve the epoch model; ``warm`` maps crew names to the action the previous plan
    gave them (a feasible start for HiGHS where they are still candidates). The search stops at
    ``mip_rel_gap`` (relative to the whole weighted served energy of the horizon, so 1e-2 is tight
    on the decision) or at the time cap, whichever comes first."""
    t_start = time.perf_counter()
    if time_limit_s <= 0:
        raise ValueError(f"milp time_limit_s = {time_limit_s}: must be > 0")
    plan = EpochPlan()
    if p.n_cand == 0 or not len(p.group_mw):
        plan.seconds = time.perf_counter() - t_start
        return plan
    e = np.asarray(p.edges_h, float)
    t0, t1 = e[:-1], e[1:]
    T = len(t1)
    w = t1 - t0
    w[-1] += max(float(p.tail_h), 0.0)
    L = float(p.lookahead_h)
    B = _Builder()
    # candidates: binaries, with the travel term on them
    x = np.array([B.var(0, 1, p.travel_weight * float(p.cand_travel_h[a]), True) for a in range(p.n_cand)], np.int64)
    plan.n_binaries = len(x)
    for k in range(len(p.crews)):
        idx = np.flatnonzero(p.cand_crew == k)
        if len(idx) > 1:
            B.row(x[idx], np.ones(len(idx)), hi=1.0)
    for j in range(p.n_jobs):
        idx = np.flatnonzero(p.cand_job == j)
        if len(idx) > int(p.cap[j]):
            B.row(x[idx], np.ones(len(idx)), hi=float(p.cap[j]))
    for o in range(p.n_options):
        idx = [a for a in range(p.n_cand) if any(int(oo) == o for oo, _ in p.cand_options[a])]
        if len(idx) > 1:
            B.row(x[idx], np.ones(len(idx)), hi=1.0)
    acts = np.asarray(p.cand_action, np.int64)
    for act in np.unique(acts):
        idx = np.flatnonzero((acts == act) & (np.asarray(p.cand_job) < 0))
        if len(idx) > 1:  # one device operation, whatever it is valued for
            B.row(x[idx], np.ones(len(idx)), hi=1.0)
    # nodes some group needs, with a job on their path (the others are lit as far as known jobs go)
    parent = np.asarray(p.node_parent, np.int64)
    blocked = {}

    def is_blocked(v: int) -> bool:
        if v not in blocked:
            blocked[v] = bool(len(p.node_jobs[v])) or (parent[v] >= 0 and is_blocked(int(parent[v])))
        return blocked[v]

    need_nodes: set[int] = set()
    for v in np.asarray(p.group_node, np.int64):
        v = int(v)
        while v >= 0 and v not in need_nodes and is_blocked(v):
            need_nodes.add(v)
            v = int(parent[v])
    needed = sorted({int(j) for g in p.group_jobs for j in g} | {int(j) for v in need_nodes for j in p.node_jobs[v]})
    f = {}
    pool_terms_x: list[tuple[int, np.ndarray]] = []  # (x column, hours past the look-ahead by t)
    pool_terms_p: list[tuple[np.ndarray, float]] = []  # (p columns, work)
    for j in needed:
        d = max(float(p.work_h[j]), 1e-3)
        base = np.minimum(1.0, p.base_rate[j] * worked_h(t1, 0.0, float(p.base_until_h[j])))
        # pool: cumulative fraction, growing after its release by at most pool_rate per hour
        rel = max(float(p.pool_release_h[j]), L)
        avail = np.clip(t1 - np.maximum(t0, rel), 0.0, None)
        reach = np.minimum(np.cumsum(p.pool_rate[j] * avail), 1.0)
        pc = []
        for t in range(T):
            if reach[t] <= 0:
                pc.append(-1)
                continue
            pc.append(B.var(0.0, reach[t]))
            if t > 0 and pc[t - 1] >= 0:
                B.row([pc[t], pc[t - 1]], [1.0, -1.0], 0.0, float(p.pool_rate[j] * avail[t]))
        pc = np.array(pc, np.int64)
        if (pc >= 0).any():
            pool_terms_p.append((pc, d))
        cands = np.flatnonzero(p.cand_job == j)
        prog = {}
        for a in cands:
            s, r, stop = float(p.cand_start_h[a]), float(p.cand_rate[a]), float(p.cand_shift_end_h[a])
            prog[a] = np.minimum(1.0, r * worked_h(t1, s, stop) / d)
            hrs = worked_h(t1, s, min(stop, s + d / max(r, 1e-9)), after=L)
            if hrs.any():
                pool_terms_x.append((int(x[a]), hrs))
        fj = np.empty(T, np.int64)
        for t in range(T):
            fj[t] = B.var(0.0, 1.0)
            cols = [fj[t]] + [int(x[a]) for a in cands] + ([int(pc[t])] if pc[t] >= 0 else [])
            vals = [1.0] + [-float(prog[a][t]) for a in cands] + ([-1.0] if pc[t] >= 0 else [])
            B.row(cols, vals, hi=float(base[t]))
        f[j] = fj
    # pool capacity: the pool's work and the candidates' own hours past the look-ahead
    cap_h = np.asarray(p.pool_hours_h, float)
    for t in range(T):
        cols, vals = [], []
        for pc, d in pool_terms_p:
            if pc[t] >= 0:
                cols.append(int(pc[t]))
                vals.append(d)
        for col, hrs in pool_terms_x:
            if hrs[t] > 0:
                cols.append(col)
                vals.append(float(hrs[t]))
        if cols:
            B.row(cols, vals, hi=float(max(cap_h[t], 0.0)))
    # options: served share of each bucket after completion
    opt_share = {}  # (candidate, option) -> share of each bucket served
    for a in range(p.n_cand):
        for o, c in p.cand_options[a]:
            opt_share[(a, int(o))] = np.clip((t1 - np.maximum(t0, float(c))) / np.maximum(t1 - t0, 1e-9), 0.0, 1.0)
    # nodes: lit share A[v, t] <= A[parent, t] and <= f[j, t] for its own jobs
    A = {}
    for v in sorted(need_nodes, key=lambda v: _depth(parent, v)):
        A[v] = np.array([B.var(0.0, 1.0) for _ in range(T)], np.int64)
        par = int(parent[v])
        for t in range(T):
            if par in A:
                B.row([A[v][t], A[par][t]], [1.0, -1.0], hi=0.0)
            for j in p.node_jobs[v]:
                B.row([A[v][t], int(f[int(j)][t])], [1.0, -1.0], hi=0.0)
    # groups: y <= q + options, q <= the node's lit share and the group's own jobs
    for g in range(len(p.group_mw)):
        mw = float(p.group_mw[g])
        v = int(p.group_node[g])
        jobs = [int(j) for j in p.group_jobs[g]]
        node = A.get(v) if v >= 0 else None
        opts = {int(o) for o in p.group_options[g]}
        ocands = [(a, o) for (a, o) in opt_share if o in opts]
        cuts = {int(o) for o in p.group_cuts[g]}
        ccands = [(a, o) for (a, o) in opt_share if o in cuts]
        if mw <= 0 or (node is None and not jobs and not ocands and not ccands):
            continue
        for t in range(T):
            y = B.var(0.0, 1.0, -mw * float(w[t]))
            cols, vals = [y], [1.0]
            if node is not None and not jobs:
                cols.append(int(node[t]))
                vals.append(-1.0)
            elif jobs:
                q = B.var(0.0, 1.0)
                for j in jobs:
                    B.row([q, int(f[j][t])], [1.0, -1.0], hi=0.0)
                if node is not None:
                    B.row([q, int(node[t])], [1.0, -1.0], hi=0.0)
                cols.append(q)
                vals.append(-1.0)
            for a, o in ocands:
                cols.append(int(x[a]))
                vals.append(-float(opt_share[(a, o)][t]))
            if node is None and not jobs and not ocands:  # lit now: only a cut can darken it
                cols, vals = [y], [1.0]
                B.row(cols, vals, hi=1.0)
            else:
                B.row(cols, vals, hi=0.0)
            if ccands:
                B.row([y] + [int(x[a]) for a, _ in ccands], [1.0] + [float(opt_share[(a, o)][t]) for a, o in ccands],
                      hi=1.0)
    model = B.model()
    plan.n_vars, plan.n_rows = int(len(model.c)), int(model.A.shape[0])
    start = None
    if warm:
        start = np.zeros(len(model.c))
        hit = False
        for a in range(p.n_cand):
            if warm.get(p.crews[int(p.cand_crew[a])]) == int(p.cand_action[a]):
                start[x[a]] = 1.0
                hit = True
        start = start if hit else None
    remaining = max(float(time_limit_s) - (time.perf_counter() - t_start), 1e-3)
    sol = solve(model, time_limit_s=remaining, mip_rel_gap=mip_rel_gap, start=start,
                start_cols=x if start is not None else None, hard_limit=True)
    plan.warm_started = start is not None
    plan.status = sol.status
    const = float(np.sum(np.asarray(p.group_mw, float)) * w.sum())
    plan.objective = const + sol.objective if np.isfinite(sol.objective) else float("nan")
    plan.bound = const + sol.bound if np.isfinite(sol.bound) else float("nan")
    plan.gap = float(sol.gap)
    plan.solve_seconds = sol.seconds
    plan.has_solution = bool(len(sol.x))
    if len(sol.x):
        chosen = np.flatnonzero(sol.x[x] > 0.5)
        for a in chosen:
            plan.actions[p.crews[int(p.cand_crew[a])]] = int(p.cand_action[a])
    plan.seconds = time.perf_counter() - t_start
    return plan
