"""The event-driven restoration simulator (the paper's Algorithm 1), free of any RL library.

Protocol::

    sim = Simulator(feeder, config)
    sim.reset(scenario)
    while not sim.done:
        for k in sim.due_crews():          # crews that need a decision now, in crew order
            a = policy(sim.mask(k), ...)    # int8 feasibility mask over the action layout
            sim.apply(k, a)                 # commits immediately (claims, dispatch)
        acc = sim.advance()                 # runs events until a crew is due; returns accruals

``apply`` takes decisions for due crews one by one; a job claimed by an earlier crew is masked
for the later ones (a repair takes up to ``max_crews_per_job``). ``advance`` integrates ENS
exactly between events and returns what accrued since the previous call (ENS, travel, idle
crew-hours, critical loads restored).

The pieces: :mod:`.config` (rules and presets), :mod:`.fleet` (who the crews are), :mod:`.jobs`
(who works on what), :mod:`.masks` (feasibility), :mod:`.network` (energization and switching
rules), :mod:`.routing` (roads), :mod:`.events` (the kernel's heap), :mod:`.metrics` (accounting).
Events are handled through a table of one method per :class:`~.events.EventKind`.
"""

from __future__ import annotations

import numpy as np

from .config import SimConfig
from .crews import ActionLayout, CrewStatus, TaskKind, Trip
from .events import Event, EventKind, EventQueue
from .fleet import Fleet
from .jobs import WorkLedger
from .masks import crew_mask
from .metrics import Accrual, EpisodeMetrics
from .network import NetworkState
from .routing import Router

__all__ = ["Simulator"]

#: events after which crews that chose HOLD while idle are asked again
MATERIAL = {EventKind.TICKET, EventKind.REPAIR_END, EventKind.SWITCH_END, EventKind.ROAD_REOPENED,
            EventKind.ROAD_CLOSED, EventKind.WORK_END}
# plain ints for the hot path (IntEnum attribute lookups cost ~1 us each)
IDLE, TRAVEL, REPAIR, SWITCHING, BREAK, OFF, RETURNING, CLEARING, PATROLLING, REFUSING = (int(s) for s in CrewStatus)
MOVING = (TRAVEL, RETURNING)
BUSY = (TRAVEL, REPAIR, SWITCHING, RETURNING, CLEARING, PATROLLING, REFUSING)
#: crew events dropped when the crew's task version has moved on (a diversion, a shift end)
CREW_EVENTS = (EventKind.TRAVEL_END, EventKind.SWITCH_END, EventKind.BREAK_END, EventKind.WORK_END)
#: the claim a task holds while travelling to it
CLAIM = {int(TaskKind.REPAIR): "repair", int(TaskKind.SWITCH): "switch", int(TaskKind.REFUSE): "refuse",
         int(TaskKind.PATROL): "patrol", int(TaskKind.CLEAR_ROAD): "clear_road"}


class Simulator:
    """One feeder, one crew fleet; :meth:`reset` loads a scenario."""

    def __init__(self, feeder, config: SimConfig | None = None):
        self.feeder = feeder
        self.config = (config or SimConfig()).validate()
        cfg = self.config
        comps, topo = feeder.components, feeder.topology
        self.roads = feeder.roads
        self.layout = ActionLayout(comps.n, len(topo.switch_names), len(topo.fuse_names), topo.n_sections,
                                   self.roads.n_edges)
        self.K = cfg.n_crews
        self.fleet = Fleet.build(cfg, len(feeder.depots))
        self.depot_of = self.fleet.depot
        self.skills = self.fleet.skills
        self.can_repair = self.skills[:, comps.cls] if comps.n else np.zeros((self.K, 0), bool)
        self.comp_node = self.roads.component_node
        self.comp_leg = self.roads.component_leg_km
        self.switch_comp = topo.switch_comp
        # where each switch and fuse is reached (the component standing for it), and each section (its head bus)
        self.switch_node, self.switch_leg = self.comp_node[topo.switch_comp], self.comp_leg[topo.switch_comp]
        self.fuse_node, self.fuse_leg = self.comp_node[topo.fuse_comp], self.comp_leg[topo.fuse_comp]
        self.section_node, self.section_leg = self.roads.nearest_node(feeder.bus_xy_km[topo.section_head_bus])
        self.switch_remote = topo.switch_remote.copy()
        self.depot_node = self.roads.depot_node
        self.depot_leg = self.roads.depot_leg_km
        self.scenario = None
        self.done = True
        self._handlers = {EventKind.HORIZON: self._on_horizon, EventKind.TICKET: self._on_ticket,
                          EventKind.SHIFT_START: self._on_shift_start, EventKind.SHIFT_END: self._on_shift_end,
                          EventKind.BREAK_END: self._on_break_end, EventKind.TRAVEL_END: self._arrive,
                          EventKind.REPAIR_END: self._on_repair_end, EventKind.SWITCH_END: self._on_switch_end,
                          EventKind.WORK_END: self._on_work_end, EventKind.ROAD_CLOSED: self._on_road_closed,
                          EventKind.ROAD_REOPENED: self._on_road_reopened}

    # ================================================================== reset
    def reset(self, scenario, record: bool = False) -> None:
        if scenario.feeder_name != self.feeder.name or len(scenario.damaged) != self.layout.n_components:
            raise ValueError(f"scenario is for feeder {scenario.feeder_name!r} with {len(scenario.damaged)} components; "
                             f"this simulator runs {self.feeder.name!r} with {self.layout.n_components}")
        cfg, K, L = self.config, self.K, self.layout
        self.scenario = scenario
        self.t = 0.0
        self.queue = EventQueue()
        self.net = NetworkState(self.feeder, cfg.limits, cfg.fuse_latch, cfg.switch_rules, cfg.reveal_on_energize,
                                cfg.limit_rule)
        known0 = scenario.damaged & (scenario.confirm_h <= 0.0)
        self.net.reset(scenario.damaged, known0)
        self.router = Router(self.roads)
        open0 = ~(scenario.road_closed & (scenario.road_close_h <= 0.0))
        self.router.set_open(open0)
        self.road_clearable = np.asarray(scenario.road_clearable, bool) & cfg.tree_work
        self.work = WorkLedger(L.n_components, L.n_switches, L.n_fuses, L.n_sections, L.n_roads, cfg.join_factor)
        if cfg.tree_work:
            self.work.clear_left_h[:] = np.where(scenario.needs_clearing, np.nan_to_num(scenario.clear_h), 0.0)
        self.patrolled = np.zeros(L.n_sections, bool)
        # crews
        self.status = np.full(K, OFF, np.int64)
        self.node = self.depot_node[self.depot_of].copy()
        self.at_leg_km = self.depot_leg[self.depot_of].copy()  # off-road leg of where the crew stands
        self.task = np.full(K, TaskKind.NONE, np.int64)
        self.task_clears = np.zeros(K, bool)  # the REPAIR task is clearing the component's tree
        self.target = np.full(K, -1, np.int64)
        self.version = np.zeros(K, np.int64)
        self.trips: list[Trip | None] = [None] * K
        self.on_shift = np.zeros(K, bool)
        self.shift_end_h = np.zeros(K)
        self.shift_over = np.zeros(K, bool)
        self.break_ref_h = np.zeros(K)
        self.held = np.zeros(K, bool)
        self.task_end_h = np.zeros(K)
        self.metrics = EpisodeMetrics(self.feeder, scenario, K)
        self.record = record
        self.log: list[dict] = []
        # events
        for k in range(K):
            if self.fleet.first_shift_h[k] <= cfg.horizon_h:
                self._push(EventKind.SHIFT_START, self.fleet.first_shift_h[k], k)
        for t, c in scenario.tickets():
            if t <= cfg.horizon_h:
                self._push(EventKind.TICKET, t, target=c)
        for e in np.flatnonzero(scenario.road_closed):
            if scenario.road_close_h[e] > 0:
                self._push(EventKind.ROAD_CLOSED, float(scenario.road_close_h[e]), target=int(e))
            if np.isfinite(scenario.road_reopen_h[e]) and scenario.road_reopen_h[e] <= cfg.horizon_h:
                self._push(EventKind.ROAD_REOPENED, float(scenario.road_reopen_h[e]), target=int(e))
        self._push(EventKind.HORIZON, cfg.horizon_h)
        self.pending_tickets = sum(1 for t, _ in scenario.tickets() if t <= cfg.horizon_h)
        self.done = False
        self.terminated = False
        self.truncated = False
        self._due: list[int] = []
        self._accrual = Accrual()
        self._rho_at = None
        self._travel_cache: dict[int, tuple] = {}
        self.metrics.observe_state(0.0, self.net.state()[1])
        self._log_state(self.net.state()[1])
        self._log("reset", feeder=self.feeder.name, family=scenario.family, seed=scenario.seed)
        # what accrues before the first decision point is returned by the first advance() after it
        self._accrual = self.advance()

    def _push(self, kind: EventKind, t: float, crew: int = -1, target: int = -1, version: int | None = None) -> None:
        if version is None:
            version = int(self.version[crew]) if crew >= 0 else 0
        self.queue.push(Event(kind, float(t), crew, target, version))

    def _log_state(self, served: np.ndarray) -> None:
        """Record served load, critical loads served and cumulative travel (replays rebuild metrics)."""
        if self.record:
            crit = self.feeder.topology.load_critical
            extra = {"blown": [int(i) for i in np.flatnonzero(self.net.blown)]} if self.config.fuse_latch else {}
            self._log("state", served_kw=float(self.feeder.topology.load_kw[served].sum()),
                      critical_served=[int(v) for v in served[crit]], travel_km=float(self.metrics.travel_km), **extra)

    def _log(self, kind: str, **kw) -> None:
        if self.record:
            self.log.append({"t_h": round(self.t, 6), "event": kind, **kw})

    # ================================================================== what crews see
    def due_crews(self) -> list[int]:
        """Crews that need a decision at the current time, in deterministic (index) order."""
        return list(self._due)

    def remaining_shift_h(self, k: int) -> float:
        return max(0.0, self.shift_end_h[k] - self.t) if self.on_shift[k] else 0.0

    def rho(self) -> float:
        """Travel-time inflation rho_t now (cached per event time)."""
        if self._rho_at != self.t:
            self._rho_at = self.t
            self._rho = float(self.scenario.rho(self.t))
        return self._rho

    def origin(self, k: int) -> tuple[int, float, float]:
        """Where crew ``k`` starts a new trip from: ``(node, eff_km_to_node, real_km_driven_so_far)``."""
        trip = self.trips[k]
        if trip is not None and self.status[k] in MOVING:
            node, rem, driven, _ = trip.position(self.t)
            return node, rem, driven
        return int(self.node[k]), float(self.at_leg_km[k]), 0.0

    def _h_per_km(self, k: int) -> float:
        return self.rho() / self.fleet.speed_kmph[k]

    def travel_h_to_nodes(self, k: int) -> tuple[np.ndarray, float]:
        """Travel time (h) from crew ``k`` to every road node, and the extra km before its first node.

        Cached per (time, crew task version, road state): masks and observations share it.
        """
        key = (self.t, int(self.version[k]), self.router.version, int(self.status[k]))
        hit = self._travel_cache.get(k)
        if hit is not None and hit[0] == key:
            return hit[1]
        node, pre, _ = self.origin(k)
        d = self.router.distances_km(node)
        out = ((pre + d) * self._h_per_km(k), pre)
        self._travel_cache[k] = (key, out)
        return out

    def _site_travel_h(self, k: int, node: np.ndarray, leg: np.ndarray) -> np.ndarray:
        t_nodes, _ = self.travel_h_to_nodes(k)
        return t_nodes[node] + leg * self._h_per_km(k)

    def component_travel_h(self, k: int) -> np.ndarray:
        return self._site_travel_h(k, self.comp_node, self.comp_leg)

    def switch_travel_h(self, k: int) -> np.ndarray:
        return self._site_travel_h(k, self.switch_node, self.switch_leg)

    def fuse_travel_h(self, k: int) -> np.ndarray:
        return self._site_travel_h(k, self.fuse_node, self.fuse_leg)

    def section_travel_h(self, k: int) -> np.ndarray:
        return self._site_travel_h(k, self.section_node, self.section_leg)

    def road_travel_h(self, k: int) -> np.ndarray:
        """Travel time to the nearer end of every road segment (a closed one is worked from an end)."""
        t_nodes, _ = self.travel_h_to_nodes(k)
        e = self.roads.edges
        return np.minimum(t_nodes[e[:, 0]], t_nodes[e[:, 1]])

    def mask(self, k: int) -> np.ndarray:
        """int8 feasibility mask of crew ``k`` over the action layout (HOLD is always 1)."""
        return crew_mask(self, k)

    def describe(self, a: int) -> str:
        kind, i = self.layout.decode(a)
        topo = self.feeder.topology
        if kind == "repair":
            return f"repair {self.feeder.components.names[i]}"
        if kind == "switch":
            return f"operate switch {topo.switch_names[i]}"
        if kind == "refuse":
            return f"re-fuse {topo.fuse_names[i]}"
        if kind == "patrol":
            return f"patrol section {i}"
        if kind == "clear_road":
            return f"clear road segment {i}"
        return kind.upper()

    # ================================================================== decisions
    def apply(self, k: int, a: int) -> None:
        """Commit crew ``k``'s action ``a`` at the current time.

        A masked or out-of-range action raises ``ValueError`` before any change, or with
        ``illegal_action="hold"`` acts as HOLD and counts a violation.
        """
        if k not in self._due:
            raise ValueError(f"crew_{k} is not due for a decision at t={self.t:.3f} h (due: {self._due})")
        a = int(a)
        L = self.layout
        in_range = 0 <= a < L.n_actions
        m = self.mask(k)
        legal = in_range and bool(m[a])
        if not legal and self.config.illegal_action == "raise":
            if not in_range:
                raise ValueError(f"crew_{k}: action {a} is outside the action space [0, {L.n_actions})")
            raise ValueError(f"crew_{k}: action {a} ({self.describe(a)}) is masked as infeasible at "
                             f"t={self.t:.3f} h; {int(m.sum())} actions are feasible (HOLD={L.hold})")
        self._due.remove(k)
        self.metrics.decisions += 1
        self.metrics.decision_times.add(self.t)
        if not legal:
            self.count_violation(k, a)
            a = L.hold
        kind, i = L.decode(a)
        self._log("decision", crew=k, action=a, meaning=self.describe(a), feasible=int(m.sum()))
        if kind == "hold":
            if self.status[k] == IDLE:
                self.held[k] = True
            return
        self.held[k] = False
        self._release(k)
        if kind == "switch" and self.switch_remote[i]:
            self._remote_switch(k, i)
        elif kind == "repair":
            self.task_clears[k] = bool(self.fleet.can_clear[k] and self.work.clear_left_h[i] > 0)
            self.work.claim("clear" if self.task_clears[k] else "repair", i, k)
            self._start_trip(k, TaskKind.REPAIR, i, int(self.comp_node[i]), float(self.comp_leg[i]))
        elif kind == "switch":
            self.work.claim("switch", i, k)
            self._start_trip(k, TaskKind.SWITCH, i, int(self.switch_node[i]), float(self.switch_leg[i]))
        elif kind == "refuse":
            self.work.claim("refuse", i, k)
            self._start_trip(k, TaskKind.REFUSE, i, int(self.fuse_node[i]), float(self.fuse_leg[i]))
        elif kind == "patrol":
            self.work.claim("patrol", i, k)
            self._start_trip(k, TaskKind.PATROL, i, int(self.section_node[i]), float(self.section_leg[i]))
        elif kind == "clear_road":
            self.work.claim("clear_road", i, k)
            a_, b_ = self.roads.edges[i]
            t_nodes = self.travel_h_to_nodes(k)[0]
            self._start_trip(k, TaskKind.CLEAR_ROAD, i, int(a_ if t_nodes[a_] <= t_nodes[b_] else b_), 0.0)
        else:
            home = self.depot_of[k]
            self._start_trip(k, TaskKind.RETURN, int(home), int(self.depot_node[home]), float(self.depot_leg[home]))

    def count_violation(self, k: int, a: int) -> None:
        """Record a masked action taken by crew ``k`` (it acts as HOLD)."""
        self.metrics.violations += 1
        self._accrual.violations += 1
        self._log("violation", crew=k, action=int(a), meaning=self.describe(a) if 0 <= a < self.layout.n_actions
                  else "out of range")

    def _claim_kind(self, k: int) -> str | None:
        kind = CLAIM.get(int(self.task[k]))
        if kind == "repair" and self.task_clears[k]:
            return "clear"
        return kind

    def _release(self, k: int) -> None:
        """Drop crew ``k``'s claim on the job it was driving to (a diversion)."""
        if self.status[k] == TRAVEL:
            kind = self._claim_kind(k)
            if kind is not None:
                self.work.release(kind, int(self.target[k]), k)

    def _start_trip(self, k: int, kind: TaskKind, target: int, node: int, leg_km: float) -> None:
        o_node, pre, driven = self.origin(k)
        if self.trips[k] is not None and self.status[k] in MOVING:
            self._credit_travel(k, driven)
        nodes = self.router.path(o_node, node)
        if not nodes:  # unreachable (the mask forbids it; a closure since may cause it)
            self.task[k], self.target[k] = kind, target
            self._drop_claim(k)
            self._become_idle(k, o_node, 0.0)
            return
        self.task[k] = kind
        self.target[k] = target
        self.status[k] = RETURNING if kind == TaskKind.RETURN else TRAVEL
        self._drive(k, kind, target, node, nodes, pre, leg_km)

    def _drop_claim(self, k: int) -> None:
        kind = self._claim_kind(k)
        if kind is not None and self.target[k] >= 0:
            self.work.release(kind, int(self.target[k]), k)

    def _remote_switch(self, k: int, s: int) -> None:
        """A SCADA operation: no travel; the crew is busy for ``remote_op_h`` where it is."""
        o_node, pre, driven = self.origin(k)
        if self.trips[k] is not None and self.status[k] in MOVING:
            self._credit_travel(k, driven)
            self.node[k], self.at_leg_km[k] = o_node, 0.0
        self.trips[k] = None
        self.work.claim("switch", s, k)
        self.task[k], self.target[k] = TaskKind.SWITCH, s
        self.status[k] = SWITCHING
        self.version[k] += 1
        self.task_end_h[k] = self.t + self.config.remote_op_h
        self._log("switch_start", crew=k, switch=self.feeder.topology.switch_names[s], remote=True)
        self._push(EventKind.SWITCH_END, self.task_end_h[k], k, s)

    def _drive(self, k: int, kind: TaskKind, target: int, node: int, nodes: list[int], pre_km: float,
               leg_km: float) -> None:
        """Put crew ``k`` on the road path ``nodes`` now and schedule its arrival."""
        eff, real, segs = self.router.path_profile(nodes)
        speed = self.fleet.speed_kmph[k] / self.rho()
        self.trips[k] = Trip(kind, target, node, self.t, nodes, eff, real, segs, pre_km, leg_km, speed)
        self.version[k] += 1
        self.task_end_h[k] = self.t + self.trips[k].duration_h
        self._push(EventKind.TRAVEL_END, self.task_end_h[k], k, target)
        if self.record:  # the route, so that replays can place the crew along it at any time
            self._log("trip", crew=k, task=TaskKind(int(kind)).name.lower(), target=int(target),
                      nodes=[int(n) for n in nodes], pre_km=round(float(pre_km), 6), post_km=round(float(leg_km), 6),
                      t_end_h=round(float(self.task_end_h[k]), 6))

    def _credit_travel(self, k: int, km: float) -> None:
        self.metrics.travel_km += km
        self.metrics.crew_travel_km[k] += km
        self._accrual.travel_km += km

    def _become_idle(self, k: int, node: int, leg_km: float) -> None:
        self.status[k] = IDLE
        self.task[k] = TaskKind.NONE
        self.target[k] = -1
        self.trips[k] = None
        self.node[k] = node
        self.at_leg_km[k] = leg_km
        self.version[k] += 1
        self.held[k] = False
        if self.shift_over[k]:
            self._go_off(k)

    def _go_off(self, k: int) -> None:
        self.status[k] = OFF
        self.on_shift[k] = False
        self.shift_over[k] = False
        self._log("shift_end", crew=k)
        self._push(EventKind.SHIFT_START, self.t + self.config.rest_h, k)

    # ================================================================== time
    def advance(self) -> Accrual:
        """Process events until some crew is due or the episode ends; return the accruals."""
        cfg = self.config
        while not self._due and not self.done:
            t_next = min(self.queue.peek_time(), cfg.horizon_h)
            self._integrate(t_next)
            self.t = t_next
            self._material = self._tickets = False
            while self.queue and self.queue.peek_time() <= self.t + 1e-12:
                ev = self.queue.pop()
                if self._stale(ev):
                    continue  # the crew was diverted (or its break cut by the shift end), or the job moved on
                self._material |= ev.kind in MATERIAL
                self._tickets |= ev.kind == EventKind.TICKET
                self.metrics.events += 1
                self._handle(ev)
                if self.done:
                    break
            served = self.net.state()[1]
            self.metrics.observe_state(self.t, served)
            self._log_state(served)
            self._accrual.crit_restored += self.metrics.pop_new_crit_restored()
            if self.done:
                break
            if self._finished():
                self.done = self.terminated = True
                self._log("terminated")
                break
            self._compute_due(self._material, self._tickets)
        out, self._accrual = self._accrual, Accrual()
        return out

    def _handle(self, ev: Event) -> None:
        """Dispatch one event to its handler (the table built in ``__init__``)."""
        self._handlers[ev.kind](ev)

    def _stale(self, ev: Event) -> bool:
        if ev.kind == EventKind.REPAIR_END:
            return ev.version != self.work.repair_version[ev.target]
        return ev.crew >= 0 and ev.kind in CREW_EVENTS and ev.version != self.version[ev.crew]

    def _finished(self) -> bool:
        # (a ticket still to come is for damage that is either still there or already found and repaired)
        return not self.net.damaged.any() and self.net.served_kw >= self.net.total_kw - 1e-9

    def _integrate(self, t1: float) -> None:
        t0 = self.t
        if t1 <= t0:
            return
        unserved_kw = self.net.total_kw - self.net.served_kw
        ens = unserved_kw * self.metrics.load_integral(t0, t1) / 1000.0
        idle = float(np.sum((self.status == IDLE) & self.on_shift)) * (t1 - t0)
        crit_out = self.metrics.critical_out(self.net.state()[1]) * (t1 - t0)
        self.metrics.ens_mwh += ens
        self.metrics.idle_h += idle
        self.metrics.crit_out_h += crit_out
        self._accrual.ens_mwh += ens
        self._accrual.idle_h += idle
        self._accrual.crit_out_h += crit_out
        self._accrual.dt_h += t1 - t0

    def _compute_due(self, material: bool, tickets: bool) -> None:
        cfg = self.config
        due = []
        for k in range(self.K):
            if not self.on_shift[k]:
                continue
            st = self.status[k]
            break_due = self.t - self.break_ref_h[k] >= cfg.break_every_h - 1e-9 and cfg.break_h > 0
            if st == IDLE:
                if break_due:
                    self._start_break(k)
                    continue
                if self.held[k] and not material:
                    continue
                due.append(k)
            elif st in MOVING and tickets and cfg.replan_on_tickets \
                    and not break_due:  # a crew owing a break finishes its trip, it takes no new task
                due.append(k)
        self._due = due

    def _start_break(self, k: int) -> None:
        self.status[k] = BREAK
        self.version[k] += 1
        self._log("break_start", crew=k)
        self._push(EventKind.BREAK_END, self.t + self.config.break_h, k)
        self.metrics.breaks[k].append((self.t, self.t + self.config.break_h))

    # ================================================================== event handlers
    def _on_horizon(self, ev: Event) -> None:
        self.done = self.truncated = True
        self._log("horizon")

    def _on_ticket(self, ev: Event) -> None:
        self.pending_tickets -= 1
        c = ev.target
        if self.net.damaged[c] and not self.net.known[c]:
            self.net.confirm(c)
            self._log("ticket", component=c, name=self.feeder.components.names[c])
        elif self.config.name == "paper":  # (the 0.2 log kept every ticket)
            self._log("ticket", component=c, name=self.feeder.components.names[c])

    def _confirm_found(self, comps: list[int], how: str) -> None:
        """Damage found by a patrol or by a protective trip: known now (tickets in the log)."""
        for c in comps:
            if self.net.damaged[c] and not self.net.known[c]:
                self.net.confirm(c)
            self._log("ticket", component=int(c), name=self.feeder.components.names[c], found_by=how)
            self._tickets = self._material = True
        self.metrics.found[how] = self.metrics.found.get(how, 0) + len(comps)

    def _after_network_change(self) -> None:
        revealed = self.net.changed()
        if revealed:
            self._confirm_found(revealed, "trip")

    def _on_shift_start(self, ev: Event) -> None:
        k = ev.crew
        cfg = self.config
        self.on_shift[k] = True
        self.status[k] = IDLE
        self.shift_end_h[k] = self.t + cfg.shift_h
        self.break_ref_h[k] = self.t
        self.held[k] = False
        self.metrics.shifts[k].append([self.t, self.t + cfg.shift_h])
        self._log("shift_start", crew=k)
        self._push(EventKind.SHIFT_END, self.shift_end_h[k], k)

    def _on_shift_end(self, ev: Event) -> None:
        k = ev.crew
        st = self.status[k]
        if not self.on_shift[k]:
            return
        if self.config.job_rule == "fit" or st in (SWITCHING, REFUSING):
            if st in BUSY:
                self.shift_over[k] = True  # finish the job in hand first
                return
        elif st in BUSY:
            self._hand_over(k)
            return
        if st == BREAK:
            self.version[k] += 1
        self._go_off(k)

    def _hand_over(self, k: int) -> None:
        """Shift end under ``job_rule="handover"``: leave the job as it stands and go off."""
        st = self.status[k]
        task, i = int(self.task[k]), int(self.target[k])
        if st in MOVING:
            node, rem, driven, _ = self.trips[k].position(self.t)
            self._credit_travel(k, driven)
            self.node[k], self.at_leg_km[k] = node, 0.0
            self._drop_claim(k)
        elif st == REPAIR:
            self.net.end_work(i)
            t_end = self.work.leave_repair(i, k, self.t)
            if t_end is not None:
                self._push(EventKind.REPAIR_END, t_end, target=i, version=int(self.work.repair_version[i]))
            self._log("job_paused", crew=k, component=i, left_h=round(float(self.work.repair_left_h[i]), 6),
                      crews_left=len(self.work.repair_crews[i]))
        elif st == CLEARING:
            if task == TaskKind.REPAIR:  # a span's tree: keep what is left
                self.work.clear_left_h[i] = max(0.0, self.task_end_h[k] - self.t)
            self._drop_claim(k)
        elif st == PATROLLING:
            self._drop_claim(k)
        self.trips[k] = None
        self.task[k], self.target[k] = TaskKind.NONE, -1
        self.version[k] += 1
        self._go_off(k)

    def _on_break_end(self, ev: Event) -> None:
        k = ev.crew
        if self.status[k] == BREAK:
            self.status[k] = IDLE
            self.break_ref_h[k] = self.t
            self._log("break_end", crew=k)

    def _arrive(self, ev: Event) -> None:
        k = ev.crew
        trip = self.trips[k]
        self._credit_travel(k, trip.total_real_km)
        self.node[k] = trip.target_node
        self.at_leg_km[k] = trip.post_km
        self.trips[k] = None
        task, i = int(self.task[k]), int(self.target[k])
        self._log("travel_end", crew=k, task=TaskKind(task).name.lower(), target=i)
        if self.shift_over[k]:  # delayed past the shift end (a re-route): no job starts in overtime
            self._drop_claim(k)
            self._log("job_dropped", crew=k, reason="shift over")
        elif task == TaskKind.REPAIR and not self.task_clears[k]:
            if self.net.damaged[i] and self.net.component_isolated()[i] and self.work.clear_left_h[i] <= 0:
                self._start_repair(k, i)
                return
            self.work.release_repair(i, k)
        elif task == TaskKind.REPAIR:  # a tree crew at a span
            if self.net.damaged[i] and self.work.clear_left_h[i] > 0:
                self._start_work(k, CLEARING, float(self.work.clear_left_h[i]), "clear_start", component=i)
                return
            self.work.release("clear", i, k)
        elif task == TaskKind.SWITCH:
            self.status[k] = SWITCHING
            self._log("switch_start", crew=k, switch=self.feeder.topology.switch_names[i])
            self.version[k] += 1
            self.task_end_h[k] = self.t + self.config.switch_op_h
            self._push(EventKind.SWITCH_END, self.task_end_h[k], k, i)
            return
        elif task == TaskKind.REFUSE:
            if self.net.blown[i]:
                self._start_work(k, REFUSING, self.config.refuse_h, "refuse_start", fuse=self.feeder.topology.fuse_names[i])
                return
            self.work.release("refuse", i, k)
        elif task == TaskKind.PATROL:
            length = float(self.feeder.topology.section_length_km[i])
            self._start_work(k, PATROLLING, length / self.config.patrol_speed_kmph, "patrol_start", section=i)
            return
        elif task == TaskKind.CLEAR_ROAD:
            if not self.router.open[i]:
                self._start_work(k, CLEARING, float(self.scenario.road_clear_h[i]), "road_clear_start", segment=i)
                return
            self.work.release("clear_road", i, k)
        self._become_idle(k, trip.target_node, trip.post_km)

    def _start_repair(self, k: int, c: int) -> None:
        first = not self.work.repair_crews[c]
        self.status[k] = REPAIR
        self.net.start_work(c)
        self.version[k] += 1
        t_end = self.work.start_repair(c, k, self.t, float(self.scenario.repair_h[c]))
        self.task_end_h[k] = t_end
        for j in self.work.repair_crews[c]:
            self.task_end_h[j] = t_end
        if not first:
            self.metrics.joins += 1
        self._log("repair_start", crew=k, component=c, name=self.feeder.components.names[c],
                  crews=len(self.work.repair_crews[c]), left_h=round(float(self.work.repair_left_h[c]), 6))
        self._push(EventKind.REPAIR_END, t_end, target=c, version=int(self.work.repair_version[c]))

    def _start_work(self, k: int, status: int, duration_h: float, log: str, **kw) -> None:
        self.status[k] = status
        self.version[k] += 1
        self.task_end_h[k] = self.t + duration_h
        self._log(log, crew=k, **kw)
        self._push(EventKind.WORK_END, self.task_end_h[k], k, int(self.target[k]))

    def _on_repair_end(self, ev: Event) -> None:
        c = ev.target
        crews, coming = self.work.finish_repair(c)
        for _ in crews:
            self.net.end_work(c)
        self.net.repair(c)
        self._after_network_change()
        self.metrics.repairs.append((crews[0] if crews else -1, c, self.t))
        self._log("repair_end", crew=crews[0] if crews else -1, crews=crews, component=c,
                  name=self.feeder.components.names[c])
        for k in crews:
            self._become_idle(k, int(self.comp_node[c]), float(self.comp_leg[c]))
        for k in coming:  # on their way to join: the dispatcher stops them where they are
            node, _, driven, _ = self.trips[k].position(self.t)
            self._credit_travel(k, driven)
            self._log("job_done_before_arrival", crew=k, component=c)
            self._become_idle(k, node, 0.0)

    def _on_switch_end(self, ev: Event) -> None:
        k = ev.crew
        s = int(self.target[k])
        feasible = bool(self.net.switch_toggle_feasible()[s])
        if feasible:
            self.net.set_switch(s, not self.net.switch_closed[s])
            if not self.feeder.topology.is_radial(self.net.switch_closed,  # defensive: never expected
                                                  self.net.blown if self.config.fuse_latch else None):
                raise RuntimeError("switching produced a non-radial network")
            self._after_network_change()
        self.work.release("switch", s, k)
        self.metrics.switch_ops += int(feasible)
        self._log("switch_end", crew=k, switch=self.feeder.topology.switch_names[s], operated=feasible,
                  closed=bool(self.net.switch_closed[s]))
        if self.switch_remote[s]:
            self._become_idle(k, int(self.node[k]), float(self.at_leg_km[k]))  # SCADA: it stays where it was
        else:
            self._become_idle(k, int(self.switch_node[s]), float(self.switch_leg[s]))

    def _on_work_end(self, ev: Event) -> None:
        k = ev.crew
        task, i = int(self.task[k]), int(self.target[k])
        if task == TaskKind.REPAIR:  # a tree cleared off span i
            self.work.clear_left_h[i] = 0.0
            self.work.release("clear", i, k)
            self.metrics.clearings += 1
            self._log("clear_end", crew=k, component=i)
        elif task == TaskKind.REFUSE:
            # checked again now, as a switch operation is: while the crew worked, another may have
            # closed a tie into the lateral (re-fusing would close a loop) or a fault may have shown
            done = bool(self.net.fuse_refusable()[i])
            if done:
                self.net.refuse(i)
            self.work.release("refuse", i, k)
            self.metrics.refuses += int(done)
            self._log("refuse_end", crew=k, fuse=self.feeder.topology.fuse_names[i], operated=done)
            if done:
                self._after_network_change()
        elif task == TaskKind.PATROL:
            self.patrolled[i] = True
            self.work.release("patrol", i, k)
            self.metrics.patrols += 1
            self._log("patrol_end", crew=k, section=i)
            found = self.net.confirm_section(i)
            if found:
                self._confirm_found(found, "patrol")
        elif task == TaskKind.CLEAR_ROAD:
            self.work.release("clear_road", i, k)
            self.metrics.clearings += 1
            open_ = self.router.open.copy()
            open_[i] = True
            self.router.set_open(open_)
            self._log("road_reopened", segment=i, by_crew=k)
        self._become_idle(k, int(self.node[k]), float(self.at_leg_km[k]))

    def _on_road_closed(self, ev: Event) -> None:
        open_ = self.router.open.copy()
        open_[ev.target] = False
        self._reroute_after(open_)
        self._log("road_closed", segment=ev.target)

    def _on_road_reopened(self, ev: Event) -> None:
        if self.router.open[ev.target]:
            return  # a tree crew reopened it earlier
        open_ = self.router.open.copy()
        open_[ev.target] = True
        self.router.set_open(open_)
        self._log("road_reopened", segment=ev.target)

    def _reroute_after(self, open_: np.ndarray) -> None:
        """Apply a road closure; crews whose remaining path uses a closed segment re-route."""
        closed_now = set(np.flatnonzero(self.router.open & ~open_).tolist())
        affected = []
        for k in range(self.K):
            trip = self.trips[k]
            if trip is not None and self.status[k] in MOVING:
                if closed_now & set(trip.remaining_segments(self.t)):
                    node, rem, driven, _ = trip.position(self.t)
                    affected.append((k, node, rem, driven))
        self.router.set_open(open_)
        for k, node, rem, driven in affected:
            trip = self.trips[k]
            self._credit_travel(k, driven)
            nodes = self.router.path(node, trip.target_node)
            self.metrics.reroutes += 1
            self._log("reroute", crew=k, reachable=bool(nodes))
            if not nodes:
                self._drop_claim(k)
                self._credit_travel(k, rem)
                self._become_idle(k, node, 0.0)
                continue
            self._drive(k, trip.kind, trip.target, trip.target_node, nodes, rem, trip.post_km)
