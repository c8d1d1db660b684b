"""``milp``: the rolling-horizon MILP dispatcher (HiGHS), replanning at every decision epoch.

At an epoch (a decision time at which line crews are due) the policy builds the epoch model of
:mod:`marl_restore.opt.rolling` from what a dispatcher knows, solves it under a hard time cap and
hands the plan out to the crews due then; the next due crew at the same time gets its planned
action without a new solve while the plan is still feasible for it (its mask), else the policy
replans. The previous plan warm-starts the next solve.

What the model is built from (the observation and the static ``env_info`` only):

* crews: the ``crew`` block (type, skills, on shift, remaining shift, time to the end of the
  current task, road node), speeds from ``env_info``;
* damage: known, unrepaired components with their remaining-work estimate (true once a crew has
  been on site), crews on them, trees still to clear; blown fuses;
* travel: the acting crew's access-aware times from its observation; the other due crews' over
  the open road segments at the current ``rho_t`` (``road_edge.open``, the global ``rho``);
* structure: the topology's sections and protective devices with the observed switch states:
  a known fault darkens every section below its nearest protective device, a blown fuse every
  section below it; each candidate switch operation is valued by the sections it lights under
  the known damage (an opening also with the best tie closure it enables, as a two-step plan).

Crews the model gives no task (an empty epoch: nothing a line crew can start within the
look-ahead; or the optimum leaves the crew free), tree crews (span clearing) and assessors
(patrols) act as ``greedy-value`` does (the ``fallback``; see :mod:`.heuristics`). A crew whose
epoch has no solution (HiGHS reports it infeasible, or the cap passes before any incumbent) holds
until the next event; the solve record says so (``has_solution``).

Every solve is recorded (:attr:`MILPPolicy.solves`: time, crews, status, wall time, gap, objective,
bound, size); :meth:`explain` hands the record of the current epoch to the replay recorder and
:meth:`episode_stats` summarises them in the episode metrics.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.sparse.csgraph import dijkstra

from ..envs.observation import COLUMNS, SHIFT_SCALE_H, TRAVEL_SCALE_H
from ..opt.rolling import EpochProblem, epoch_edges_h, solve_epoch, worked_h
from ..sim.fleet import TYPE_NAMES
from .heuristics import CLEAR_ESTIMATE_H, GreedyValuePolicy, SwitchGreedyPolicy, value_rate
from .protocol import register

__all__ = ["MILPPolicy", "PRESETS"]

_C, _K, _S = COLUMNS["component"], COLUMNS["crew"], COLUMNS["switch"]
_F, _P, _E, _G = COLUMNS["fuse"], COLUMNS["section"], COLUMNS["road_edge"], COLUMNS["global"]
_TYPES = _K.prefix("type_")
_SKILLS = _K.prefix("skill_")
#: the named time caps per replan (s): ``preset="paper"`` is the paper's 30 s
PRESETS = {"default": 1.0, "paper": 30.0}


@register("milp")
class MILPPolicy:
    """Rolling-horizon MILP (see the module docstring).

    Args:
        time_limit_s: hard cap on each replan (model build and HiGHS solve); None: the preset's.
        preset: ``"default"`` (1 s per replan) or ``"paper"`` (30 s, the paper's cap).
        lookahead_h: the window in which tasks are sequenced (a crew's candidates are the tasks
            it can start within it).
        horizon_h: planning horizon of the epoch model (the rest of the episode counts as the
            last bucket's state).
        critical_weight: critical loads count ``1 + critical_weight`` times (as in the heuristics).
        travel_weight: MWh of objective per hour of travel (a tie-breaker toward shorter drives).
        warm_start: start HiGHS from the previous plan.
        fallback: the heuristic for the crews the model gives no task, tree crews and assessors.
        max_candidates: repairs considered per due crew (its best by greedy-value's rate with its
            own drive; switching and re-fusing options are all kept).
        patrolled_only: value back-feeding only into patrolled sections (an ablation).
        switching: plan switch operations (off: repairs, joins and re-fusing only; an ablation).
        mip_rel_gap: HiGHS stops at this relative gap, or at the cap (most epochs solve to it
            well inside 1 s; the cap binds on the largest).
    """

    def __init__(self, time_limit_s: float | None = None, lookahead_h: float = 2.0, horizon_h: float = 48.0,
                 critical_weight: float = 2.0, travel_weight: float = 0.01, warm_start: bool = True,
                 mip_rel_gap: float = 1e-2, switching: bool = True, fallback: str = "greedy-value",
                 patrolled_only: bool = False, max_candidates: int = 32, preset: str = "default"):
        if preset not in PRESETS:
            raise ValueError(f"milp preset = {preset!r}: choose one of {', '.join(PRESETS)}")
        time_limit_s = PRESETS[preset] if time_limit_s is None else time_limit_s
        for name, v in (("time_limit_s", time_limit_s), ("lookahead_h", lookahead_h), ("horizon_h", horizon_h)):
            if not float(v) > 0:
                raise ValueError(f"milp {name} = {v}: must be > 0")
        if critical_weight < 0 or travel_weight < 0:
            raise ValueError(f"milp critical_weight = {critical_weight}, travel_weight = {travel_weight}: must be >= 0")
        self.time_limit_s = float(time_limit_s)
        self.lookahead_h = float(lookahead_h)
        self.horizon_h = float(horizon_h)
        self.critical_weight = float(critical_weight)
        self.travel_weight = float(travel_weight)
        self.warm_start = bool(warm_start)
        if not 0 <= float(mip_rel_gap) < 1:
            raise ValueError(f"milp mip_rel_gap = {mip_rel_gap}: must be in [0, 1)")
        self.mip_rel_gap = float(mip_rel_gap)
        self.switching = bool(switching)
        self.patrolled_only = bool(patrolled_only)
        if int(max_candidates) < 1:
            raise ValueError(f"milp max_candidates = {max_candidates}: must be >= 1")
        self.max_candidates = int(max_candidates)
        if fallback not in ("switch-greedy", "greedy-value"):
            raise ValueError(f"milp fallback = {fallback!r}: choose switch-greedy or greedy-value")
        self.fallback = (SwitchGreedyPolicy if fallback == "switch-greedy" else GreedyValuePolicy)(
            critical_weight=critical_weight)
        self.solves: list[dict] = []

    # ------------------------------------------------------------------ static structure
    def reset(self, env_info: dict, seed: int | None = None) -> None:
        self.info = env_info
        self.fallback.reset(env_info, seed)
        self.L = env_info["layout"]
        topo = self.topo = env_info["topology"]
        roads = self.roads = env_info["roads"]
        self.agents = list(env_info["agents"])
        self.speed = np.asarray(env_info["crew_speed_kmph"], float)
        self.H = float(env_info["horizon_h"])
        self.jf = float(env_info["join_factor"])
        self.max_crews = int(env_info["max_crews_per_job"])
        self.comp_node = np.asarray(roads.component_node, np.int64)
        self.comp_leg = np.asarray(roads.component_leg_km, float)
        self._hops: dict = {}  # switch-to-switch drives of this feeder
        # loads per section (critical ones weighted), and those behind each service transformer
        w = topo.load_kw * (1.0 + self.critical_weight * topo.load_critical) / 1000.0
        load_sec = topo.bus_section[topo.load_bus]
        self.load_sec, self.load_w = load_sec, w
        self.svc_of_load = np.asarray(topo.load_service_comp, np.int64)
        self.comp_section = np.asarray(topo.comp_section, np.int64)
        self.is_svc = np.asarray(topo.comp_is_service, bool)
        # the device of every fuse, and the device -> fuse index
        self.fuse_of_device = {int(d): i for i, d in enumerate(topo.fuse_device)}
        self.switch_device = np.asarray(topo.switch_device, np.int64)
        self.solves = []
        self._plan = None
        self._plan_t = None
        self._last_actions: dict = {}

    # ------------------------------------------------------------------ the Policy protocol
    def act(self, observation: dict, agent: str) -> int:
        obs = observation["observation"]
        mask = observation["action_mask"].astype(bool)
        t = float(obs["global"][_G.t_frac]) * self.H
        crew = obs["crew"]
        me = int(np.argmax(crew[:, _K.self]))
        kind = TYPE_NAMES[int(np.argmax(crew[me, _TYPES]))]
        L = self.L
        work = mask.copy()
        work[L.hold] = work[L.ret] = False
        if kind != "line" or not work.any():
            return self.fallback.act(observation, agent)
        plan = self._plan if self._plan_t == t else None
        if plan is None or agent not in plan.crews_planned or (
                agent in plan.actions and not mask[plan.actions[agent]]):
            plan = self._replan(observation, t, me)
        a = plan.actions.get(agent)
        if a is not None and mask[a]:
            self._last_actions[agent] = a
            return int(a)
        if plan.n_binaries and not plan.has_solution:  # infeasible, or no incumbent within the cap
            return int(L.hold)
        return self.fallback.act(observation, agent)

    def explain(self, observation: dict, agent: str) -> dict:
        """The solve record of the current epoch (for the replay recorder)."""
        return {"solve": dict(self.solves[-1])} if self.solves else {}

    def episode_stats(self) -> dict:
        """Solve statistics of the episode so far (merged into the episode metrics)."""
        if not self.solves:
            return {"milp_solves": 0}
        sec = np.array([s["seconds"] for s in self.solves])
        gap = np.array([s["gap"] for s in self.solves], float)
        return {"milp_solves": len(self.solves), "milp_solve_ms_mean": float(sec.mean() * 1e3),
                "milp_solve_ms_max": float(sec.max() * 1e3),
                "milp_cap_hits": int(sum(s["status"] == "Time limit reached" for s in self.solves)),
                "milp_gap_mean": float(np.nanmean(gap)) if np.isfinite(gap).any() else float("nan"),
                "milp_no_solution": int(sum(not s["has_solution"] and s["n_binaries"] > 0 for s in self.solves))}

    # ------------------------------------------------------------------ one replan
    def _replan(self, observation: dict, t: float, me: int):
        t_start = time.perf_counter()
        prob = self.problem(observation, t, me)
        plan = solve_epoch(prob, time_limit_s=self.time_limit_s,
                           warm=self._last_actions if self.warm_start else None, mip_rel_gap=self.mip_rel_gap)
        plan.crews_planned = set(prob.crews)
        rec = plan.record()
        rec.update(t_h=round(t, 6), crews=list(prob.crews), actions={k: int(v) for k, v in plan.actions.items()},
                   seconds=time.perf_counter() - t_start)
        self.solves.append(rec)
        self._plan, self._plan_t = plan, t
        return plan

    def _road_hours(self, obs: dict, nodes: np.ndarray) -> np.ndarray:
        """Free-flow hours per km-equivalent from each node in ``nodes`` to every road node on the
        open segments (shape (len(nodes), n_nodes)); multiply by ``rho / speed``."""
        adj = self.roads.adjacency(obs["road_edge"][:, _E.open] > 0.5)
        return np.atleast_2d(dijkstra(adj, directed=False, indices=np.asarray(nodes, np.int64)))

    def problem(self, observation: dict, t: float, me: int) -> EpochProblem:
        """The epoch model of this decision (public for tests and inspection)."""
        obs = observation["observation"]
        mask = observation["action_mask"].astype(bool)
        L, topo = self.L, self.topo
        comp, crew, g = obs["component"], obs["crew"], obs["global"]
        rho = float(g[_G.rho])
        la = self.lookahead_h
        remaining = max(self.H - t, la)
        edges = epoch_edges_h(la, min(self.horizon_h, remaining))
        t1 = edges[1:]
        # ---- crews
        types = [TYPE_NAMES[int(np.argmax(crew[k, _TYPES]))] for k in range(len(crew))]
        line = np.array([ty == "line" for ty in types])
        on = crew[:, _K.on_shift] > 0
        due = (crew[:, _K.due] > 0) & line & on
        due[me] = True
        due_idx = [me] + [int(k) for k in np.flatnonzero(due) if k != me]
        shift_left = crew[:, _K.remaining_shift_12h] * SHIFT_SCALE_H
        task_left = crew[:, _K.task_left_12h] * SHIFT_SCALE_H
        # ---- jobs: known unrepaired damage, and blown fuses
        known = comp[:, _C.known_damaged] > 0
        jobs_c = np.flatnonzero(known)
        job_of_comp = {int(c): i for i, c in enumerate(jobs_c)}
        n_on = np.rint(comp[:, _C.crews_on] * self.max_crews).astype(int)
        claimed = (comp[:, _C.claimed_other] > 0) | (n_on > 0)
        work_h = np.maximum(comp[jobs_c, _C.work_left_12h] * SHIFT_SCALE_H, 0.05)
        n_here = np.maximum(n_on[jobs_c], claimed[jobs_c].astype(int))
        base_rate = np.where(n_here >= 2, 1.0 / (self.jf * work_h), np.where(n_here == 1, 1.0 / work_h, 0.0))
        clearing = comp[jobs_c, _C.needs_clearing] > 0
        release = np.where(clearing, la + CLEAR_ESTIMATE_H, la)
        rate_max = (1.0 / self.jf) if self.max_crews >= 2 else 1.0
        cap = np.where(n_here == 0, min(self.max_crews, 1), np.where(n_here < self.max_crews, 1, 0))
        fuse = obs["fuse"] if L.n_fuses else np.zeros((0, len(_F)))
        blown = fuse[:, _F.blown] > 0.5 if L.n_fuses else np.zeros(0, bool)
        refuse_h = float(self.info["refuse_h"])
        fuse_job = {int(f): len(jobs_c) + i for i, f in enumerate(np.flatnonzero(blown))}
        nj = len(jobs_c) + len(fuse_job)
        work_all = np.r_[work_h, np.full(len(fuse_job), refuse_h)]
        base_all = np.r_[base_rate, np.zeros(len(fuse_job))]
        rel_all = np.r_[release, np.full(len(fuse_job), la)]
        cap_all = np.r_[cap, np.ones(len(fuse_job))]
        pool_rate = np.r_[rate_max / work_h, np.full(len(fuse_job), 1.0 / refuse_h)]
        # ---- sections: blockers under the observed configuration (fuses counted closed)
        sw = obs["switch"][:, _S.closed] > 0.5 if L.n_switches else np.zeros(0, bool)
        faulted = sorted({int(self.comp_section[c]) for c in jobs_c if not self.is_svc[c]})
        energized = obs["section"][:, _P.energized] > 0.5 if L.n_sections else np.zeros(topo.n_sections, bool)
        node_parent, node_jobs, reached = self._tree(sw, faulted, jobs_c, fuse_job)
        # ---- switching options: the sections each candidate operation lights under the known damage
        cand = {k: [] for k in ("crew", "job", "opts", "start", "rate", "travel", "shift", "action")}
        options: list[np.ndarray] = []
        before = topo.energized_sections(faulted, sw, blown if L.n_fuses else None) if L.n_switches else None
        if before is not None and self.patrolled_only and L.n_sections:
            # value only sections known free of hidden damage (patrolled): back-feeding an
            # unpatrolled one may close onto a fault nobody has reported
            self._unsure = obs["section"][:, _P.patrolled] <= 0.5
        else:
            self._unsure = np.zeros(topo.n_sections, bool)
        # ---- travel of the due crews
        others = [k for k in due_idx if k != me]
        node_h = self._road_hours(obs, obs["crew_node"][others]) if others else None
        comp_cls = np.argmax(comp[:, _C.prefix("cls_")], axis=1)
        for pos, k in enumerate(due_idx):
            if k == me:
                t_comp = comp[:, _C.travel_10h] * TRAVEL_SCALE_H
                t_sw = obs["switch"][:, _S.travel_10h] * TRAVEL_SCALE_H if L.n_switches else None
                t_fu = fuse[:, _F.travel_10h] * TRAVEL_SCALE_H if L.n_fuses else None
                feasible = mask
            else:
                hk = node_h[pos - 1] * rho / self.speed[k]
                t_comp = hk[self.comp_node] + self.comp_leg * rho / self.speed[k]
                t_sw = t_comp[topo.switch_comp] if L.n_switches else None
                if L.n_switches:
                    t_sw = np.where(obs["switch"][:, _S.remote] > 0, 0.0, t_sw)
                t_fu = t_comp[topo.fuse_comp] if L.n_fuses else None
                feasible = mask.copy()  # the acting crew's view, restricted to this crew's skills
                rep = L.block("repair")
                skill = crew[k, _SKILLS] > 0
                feasible[rep] = mask[rep] & skill[comp_cls]
                feasible[rep] &= ~(comp[:, _C.claimed_self] > 0)  # the acting crew's own claim
            end = shift_left[k] if shift_left[k] > 0 else la
            # repairs and joins
            rep = L.block("repair")
            reps = np.flatnonzero(feasible[rep] & known)
            if len(reps) > self.max_candidates:
                # the crew's most promising repairs by greedy-value's rate with its own drive: the
                # root node of a 350-binary epoch model outlasted a 1 s cap
                rate = value_rate(comp, self.critical_weight, 0.1, self.jf)
                hours = comp[:, _C.travel_10h] * TRAVEL_SCALE_H
                rate = rate * np.maximum(hours, 1e-3) / np.maximum(t_comp + comp[:, _C.work_left_12h] * SHIFT_SCALE_H, 1e-3)
                reps = reps[np.argsort(-rate[reps], kind="stable")[: self.max_candidates]]
            for c in reps:
                j = job_of_comp[int(c)]
                start = float(t_comp[c]) + (CLEAR_ESTIMATE_H if clearing[j] else 0.0)
                if start > la or cap_all[j] <= 0 or not np.isfinite(start):
                    continue
                self._add(cand, pos, j, [], start, (1.0 / self.jf - 1.0) if n_here[j] > 0 else 1.0,
                          float(t_comp[c]), end, rep.start + int(c))
            if L.n_fuses:
                rf = L.block("refuse")
                for f in np.flatnonzero(feasible[rf] & blown):
                    start = float(t_fu[f])
                    if start <= la:
                        self._add(cand, pos, fuse_job[int(f)], [], start, 1.0, start, end, rf.start + int(f))
            if L.n_switches and self.switching:
                swb = L.block("switch")
                op = np.where(obs["switch"][:, _S.remote] > 0, self.info["remote_op_h"], self.info["switch_op_h"])
                for s in np.flatnonzero(feasible[swb]):
                    if t_sw[s] > la:
                        continue
                    gains = self._switch_options(sw, s, faulted, blown, before, energized,
                                                 obs["switch"][s, _S.gain_mw], obs["switch"][s, _S.gain_two_step_mw])
                    opts = []
                    for kind_, lit, extra_h in gains:
                        options.append((lit if kind_ != "cut" else None, lit if kind_ == "cut" else None))
                        opts.append((len(options) - 1, float(t_sw[s] + op[s] + extra_h)))
                    if any(k != "cut" for k, _, _ in gains):
                        self._add(cand, pos, -1, opts, float(t_sw[s]), 0.0, float(t_sw[s]), end, swb.start + int(s))
        # ---- groups of dark load with the same blockers and options
        groups: dict[tuple, float] = {}
        opt_of_sec: dict[int, set] = {}
        cut_of_sec: dict[int, set] = {}
        for o, (lit, cut) in enumerate(options):
            for s in np.flatnonzero(lit) if lit is not None else ():
                opt_of_sec.setdefault(int(s), set()).add(o)
            for s in np.flatnonzero(cut) if cut is not None else ():
                cut_of_sec.setdefault(int(s), set()).add(o)
        for li, s in enumerate(self.load_sec):
            s = int(s)
            svc = int(self.svc_of_load[li])
            own = [job_of_comp[svc]] if svc >= 0 and svc in job_of_comp else []
            dark = not energized[s]
            node = s if dark and reached[s] else -1
            opts = opt_of_sec.get(s, set()) if dark else set()
            cuts = cut_of_sec.get(s, set())
            if node < 0 and not own and not opts:
                continue
            key = (node, tuple(own), tuple(sorted(opts)), tuple(sorted(cuts)))
            groups[key] = groups.get(key, 0.0) + float(self.load_w[li])
        keys = list(groups)
        # ---- pool hours: line crews' duty hours past the look-ahead, after their current task
        pool = np.zeros(len(t1))
        shift_h, rest_h = float(self.info["shift_h"]), float(self.info["rest_h"])
        arrived = crew[:, _K.arrived] > 0
        for k in np.flatnonzero(line & arrived):
            free_at = 0.0 if due[k] else max(float(task_left[k]), 0.0)
            if on[k]:
                spans = [(0.0, float(shift_left[k]))]
                a = float(shift_left[k]) + rest_h
            else:
                a = float(task_left[k]) if task_left[k] > 0 else 0.5 * rest_h
                spans = []
            while a < t1[-1]:
                spans.append((a, a + shift_h))
                a += shift_h + rest_h
            for lo, hi in spans:
                pool += worked_h(t1, max(lo, free_at, la), hi)
        return EpochProblem(
            edges_h=edges, lookahead_h=la, work_h=work_all, base_rate=base_all,
            base_until_h=np.full(nj, np.inf), pool_release_h=rel_all, pool_rate=pool_rate, cap=cap_all,
            pool_hours_h=pool, group_mw=np.array([groups[k] for k in keys]),
            node_parent=node_parent, node_jobs=node_jobs, group_node=np.array([k[0] for k in keys], np.int64),
            group_jobs=[list(k[1]) for k in keys], group_options=[list(k[2]) for k in keys],
            group_cuts=[list(k[3]) for k in keys],
            n_options=len(options), crews=[self.agents[k] for k in due_idx],
            cand_crew=np.array(cand["crew"], np.int64), cand_job=np.array(cand["job"], np.int64),
            cand_options=cand["opts"], cand_start_h=np.array(cand["start"], float),
            cand_rate=np.array(cand["rate"], float), cand_travel_h=np.array(cand["travel"], float),
            cand_shift_end_h=np.array(cand["shift"], float), cand_action=np.array(cand["action"], np.int64),
            tail_h=max(self.H - t - float(edges[-1]), 0.0), travel_weight=self.travel_weight)

    @staticmethod
    def _add(cand, crew, job, opts, start, rate, travel, shift_end, action) -> None:
        for key, v in (("crew", crew), ("job", job), ("opts", opts), ("start", start), ("rate", rate),
                       ("travel", travel), ("shift", shift_end), ("action", action)):
            cand[key].append(v)

    def _tree(self, sw, faulted, jobs_c, fuse_job):
        """The supply tree of sections under the observed switch states (fuses counted closed):
        per section its parent section (-1 at the source and for sections the source does not
        reach) and the jobs that darken its subtree (the known faults whose nearest protective
        device feeds it; the blown fuse that feeds it); and the reached flags."""
        topo = self.topo
        reached, parent, order = topo.reach(sw)
        n = topo.n_sections
        root = np.full(n, topo.source_section, np.int64)  # section below the nearest protective device
        par = np.full(n, -1, np.int64)
        node_jobs: list[list[int]] = [[] for _ in range(n)]
        for s in order[1:]:
            d = int(parent[s])
            p = topo.parent_section(s, parent)
            par[s] = p
            root[s] = s if topo.device_protective[d] else root[p]
            fz = self.fuse_of_device.get(d)
            if fz is not None and fz in fuse_job:
                node_jobs[s].append(fuse_job[fz])
        for i, c in enumerate(jobs_c):
            f = int(self.comp_section[c])
            if not self.is_svc[c] and reached[f]:
                node_jobs[int(root[f])].append(i)
        return par, node_jobs, reached

    def _switch_options(self, sw, s, faulted, blown, before, energized, gain_mw=1.0, two_step_mw=1.0):
        """``[(kind, lit_sections, extra_h)]`` for operating switch ``s``: the dark sections it lights
        under the known damage, and for an opening the best tie closure after it (two-step). An
        operation the simulator's own reckoning gives no gain (``gain_mw``, ``two_step_mw`` of the
        observation: it also checks the power-flow limits and phase supply) is not an option."""
        topo = self.topo
        bl = blown if len(blown) else None
        after_sw = sw.copy()
        after_sw[s] = ~after_sw[s]
        after = topo.energized_sections(faulted, after_sw, bl)
        lit = after & ~before & ~energized & ~self._unsure
        out = []
        if lit.any() and gain_mw > 1e-9:
            out.append(("one", lit, 0.0))
        back_fed = np.zeros_like(lit)
        if sw[s] and two_step_mw > max(gain_mw, 0.0) + 1e-9:  # an opening: the tie it lets close
            best, best_kw = None, 0.0
            for s2 in np.flatnonzero(~after_sw):
                if s2 == s or not topo.closing_keeps_radial(after_sw, int(s2), bl):
                    continue
                two = after_sw.copy()
                two[s2] = True
                lit2 = topo.energized_sections(faulted, two, bl) & ~before & ~energized & ~lit & ~self._unsure
                kw = float(topo.section_load_kw[lit2].sum())
                if kw > best_kw:
                    best, best_kw = (s2, lit2), kw
            if best is not None:
                s2, back_fed = best
                remote = bool(topo.switch_remote[s2])
                extra = float(self.info["remote_op_h"]) if remote else float(self.info["switch_op_h"]) + self._hop_h(s, s2)
                out.append(("two", back_fed, extra))
        if sw[s] and out:
            # an opening: the sections below it lose their supply path until it is closed again
            below = topo.reach(sw, bl)[0] & ~topo.reach(after_sw, bl)[0] & ~back_fed
            if below.any():
                out.append(("cut", below, 0.0))
        return out

    def _hop_h(self, s1: int, s2: int) -> float:
        """Free-flow drive between two switches (all roads open; the slowest crew's speed), h."""
        key = (s1, s2)
        if key not in self._hops:
            a, b = self.topo.switch_comp[s1], self.topo.switch_comp[s2]
            d = dijkstra(self.roads.adjacency(), directed=False, indices=[int(self.comp_node[a])])[0][int(self.comp_node[b])]
            self._hops[key] = float(d + self.comp_leg[a] + self.comp_leg[b]) / float(self.speed.min())
        return self._hops[key]
