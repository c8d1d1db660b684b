"""The event-driven restoration simulator (the paper's Algorithm 1), free of any RL library.

Protocol::

    sim = Simulator(feeder, config)
    sim.reset(scenario)
    while not sim.done:
        for k in sim.due_crews():          # crews that need a decision now, in crew order
            a = policy(sim.mask(k), ...)    # int8 feasibility mask over the action layout
            sim.apply(k, a)                 # commits immediately (claims, dispatch)
        acc = sim.advance()                 # runs events until a crew is due; returns accruals

``apply`` takes decisions for due crews one by one; a component claimed by an earlier crew is
masked for the later ones. ``advance`` integrates ENS exactly between events and returns what
accrued since the previous call (ENS, travel, idle crew-hours, critical loads restored).
"""

from __future__ import annotations

import numpy as np

from ..grid.components import CLASS_TABLE
from .config import SimConfig
from .crews import ActionLayout, CrewStatus, TaskKind, Trip
from .events import Event, EventKind, EventQueue
from .metrics import Accrual, EpisodeMetrics
from .network import NetworkState
from .routing import Router

__all__ = ["Simulator"]

#: events after which crews that chose HOLD while idle are asked again
MATERIAL = {EventKind.TICKET, EventKind.REPAIR_END, EventKind.SWITCH_END, EventKind.ROAD_REOPENED,
            EventKind.ROAD_CLOSED}
# plain ints for the hot path (IntEnum attribute lookups cost ~1 us each)
IDLE, TRAVEL, REPAIR, SWITCHING, BREAK, OFF, RETURNING = (int(s) for s in (
    CrewStatus.IDLE, CrewStatus.TRAVEL, CrewStatus.REPAIR, CrewStatus.SWITCHING, CrewStatus.BREAK, CrewStatus.OFF,
    CrewStatus.RETURNING))
MOVING = (TRAVEL, RETURNING)
BUSY = (TRAVEL, REPAIR, SWITCHING, RETURNING)


class Simulator:
    """One feeder, one crew fleet; :meth:`reset` loads a scenario."""

    def __init__(self, feeder, config: SimConfig | None = None):
        self.feeder = feeder
        self.config = (config or SimConfig()).validate()
        cfg = self.config
        comps = feeder.components
        self.layout = ActionLayout(comps.n, len(feeder.topology.switch_names))
        self.K = cfg.n_crews
        self.roads = feeder.roads
        self.depot_of = np.arange(self.K) % len(feeder.depots)
        self.skills = np.ones((self.K, len(CLASS_TABLE)), bool)
        if cfg.n_switching_crews:
            self.skills[self.K - cfg.n_switching_crews:] = False
        self.can_repair = self.skills[:, comps.cls] if comps.n else np.zeros((self.K, 0), bool)
        self.comp_node = self.roads.component_node
        self.comp_leg = self.roads.component_leg_km
        sw_comp = {int(s): c for c, s in enumerate(feeder.topology.comp_switch) if s >= 0}
        self.switch_comp = np.array([sw_comp[s] for s in range(self.layout.n_switches)], np.int64)
        self.depot_node = self.roads.depot_node
        self.depot_leg = self.roads.depot_leg_km
        self.scenario = None
        self.done = True

    # ================================================================== reset
    def reset(self, scenario, record: bool = False) -> None:
        if scenario.feeder_name != self.feeder.name or len(scenario.damaged) != self.layout.n_components:
            raise ValueError(f"scenario is for feeder {scenario.feeder_name!r} with {len(scenario.damaged)} components; "
                             f"this simulator runs {self.feeder.name!r} with {self.layout.n_components}")
        cfg, K = self.config, self.K
        self.scenario = scenario
        self.t = 0.0
        self.queue = EventQueue()
        self.net = NetworkState(self.feeder, cfg.limits)
        known0 = scenario.damaged & (scenario.confirm_h <= 0.0)
        self.net.reset(scenario.damaged, known0)
        self.router = Router(self.roads)
        open0 = ~(scenario.road_closed & (scenario.road_close_h <= 0.0))
        self.router.set_open(open0)
        n_c, n_s = self.layout.n_components, self.layout.n_switches
        self.comp_claim = np.full(n_c, -1, np.int64)
        self.switch_claim = np.full(n_s, -1, np.int64)
        # crews
        self.status = np.full(K, OFF, np.int64)
        self.node = self.depot_node[self.depot_of].copy()
        self.at_leg_km = self.depot_leg[self.depot_of].copy()  # off-road leg of where the crew stands
        self.task = np.full(K, TaskKind.NONE, np.int64)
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
        offsets = cfg.shift_offsets_h or (0.0,) * K
        for k in range(K):
            self._push(EventKind.SHIFT_START, offsets[k], k)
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

    def _push(self, kind: EventKind, t: float, crew: int = -1, target: int = -1) -> None:
        version = int(self.version[crew]) if crew >= 0 else 0
        self.queue.push(Event(kind, float(t), crew, target, version))

    def _log_state(self, served: np.ndarray) -> None:
        """Record served load, critical loads served and cumulative travel (replays rebuild metrics)."""
        if self.record:
            crit = self.feeder.topology.load_critical
            self._log("state", served_kw=float(self.feeder.topology.load_kw[served].sum()),
                      critical_served=[int(v) for v in served[crit]], travel_km=float(self.metrics.travel_km))

    def _log(self, kind: str, **kw) -> None:
        if self.record:
            self.log.append({"t_h": round(self.t, 6), "event": kind, **kw})

    # ================================================================== decisions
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
        out = ((pre + d) * (self.rho() / self.config.crew_speed_kmph), pre)
        self._travel_cache[k] = (key, out)
        return out

    def component_travel_h(self, k: int) -> np.ndarray:
        t_nodes, _ = self.travel_h_to_nodes(k)
        return t_nodes[self.comp_node] + self.comp_leg * (self.rho() / self.config.crew_speed_kmph)

    def mask(self, k: int) -> np.ndarray:
        """int8 feasibility mask of crew ``k`` over the action layout (HOLD is always 1)."""
        L = self.layout
        m = np.zeros(L.n_actions, np.int8)
        m[L.hold] = 1
        if k not in self._due:
            return m
        rem = self.remaining_shift_h(k)
        t_comp = self.component_travel_h(k)
        net = self.net
        est = self.scenario.repair_estimate_h[self.feeder.components.cls]
        ok = (net.known & (self.comp_claim < 0) & self.can_repair[k] & np.isfinite(t_comp)
              & (t_comp + est <= rem) & net.component_isolated())
        if self.task[k] == TaskKind.REPAIR:
            ok[self.target[k]] = False  # continuing the current job is HOLD
        m[:L.n_components] = ok
        if L.n_switches:
            t_sw = t_comp[self.switch_comp]
            sw_ok = (net.switch_toggle_feasible() & (self.switch_claim < 0) & np.isfinite(t_sw)
                     & (t_sw + self.config.switch_op_h <= rem))
            if self.task[k] == TaskKind.SWITCH:
                sw_ok[self.target[k]] = False
            m[L.n_components:L.hold] = sw_ok
        home = self.depot_of[k]
        at_home = self.status[k] == IDLE and self.node[k] == self.depot_node[home]
        going_home = self.task[k] == TaskKind.RETURN
        t_home = self.travel_h_to_nodes(k)[0][self.depot_node[home]]
        m[L.ret] = int(not at_home and not going_home and np.isfinite(t_home))
        return m

    def describe(self, a: int) -> str:
        kind, i = self.layout.decode(a)
        if kind == "repair":
            return f"repair {self.feeder.components.names[i]}"
        if kind == "switch":
            return f"operate switch {self.feeder.topology.switch_names[i]}"
        return kind.upper()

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
        if kind == "repair":
            self.comp_claim[i] = k
            self._start_trip(k, TaskKind.REPAIR, i, int(self.comp_node[i]), float(self.comp_leg[i]))
        elif kind == "switch":
            self.switch_claim[i] = k
            c = self.switch_comp[i]
            self._start_trip(k, TaskKind.SWITCH, i, int(self.comp_node[c]), float(self.comp_leg[c]))
        else:
            home = self.depot_of[k]
            self._start_trip(k, TaskKind.RETURN, int(home), int(self.depot_node[home]), float(self.depot_leg[home]))

    def count_violation(self, k: int, a: int) -> None:
        """Record a masked action taken by crew ``k`` (it acts as HOLD)."""
        self.metrics.violations += 1
        self._accrual.violations += 1
        self._log("violation", crew=k, action=int(a), meaning=self.describe(a) if 0 <= a < self.layout.n_actions
                  else "out of range")

    def _release(self, k: int) -> None:
        """Drop crew ``k``'s current claim (a diverted trip) and credit the km already driven."""
        if self.task[k] == TaskKind.REPAIR and self.status[k] == TRAVEL:
            self.comp_claim[self.target[k]] = -1
        elif self.task[k] == TaskKind.SWITCH and self.status[k] == TRAVEL:
            self.switch_claim[self.target[k]] = -1

    def _start_trip(self, k: int, kind: TaskKind, target: int, node: int, leg_km: float) -> None:
        o_node, pre, driven = self.origin(k)
        if self.trips[k] is not None and self.status[k] in MOVING:
            self._credit_travel(k, driven)
        nodes = self.router.path(o_node, node)
        if not nodes:  # unreachable (the mask forbids it; a closure since may cause it)
            if kind == TaskKind.REPAIR:
                self.comp_claim[target] = -1
            elif kind == TaskKind.SWITCH:
                self.switch_claim[target] = -1
            self._become_idle(k, o_node, 0.0)
            return
        self.task[k] = kind
        self.target[k] = target
        self.status[k] = RETURNING if kind == TaskKind.RETURN else TRAVEL
        self._drive(k, kind, target, node, nodes, pre, leg_km)

    def _drive(self, k: int, kind: TaskKind, target: int, node: int, nodes: list[int], pre_km: float,
               leg_km: float) -> None:
        """Put crew ``k`` on the road path ``nodes`` now and schedule its arrival."""
        eff, real, segs = self.router.path_profile(nodes)
        speed = self.config.crew_speed_kmph / self.rho()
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
            material = tickets = False
            while self.queue and self.queue.peek_time() <= self.t + 1e-12:
                ev = self.queue.pop()
                if ev.crew >= 0 and ev.kind in (EventKind.TRAVEL_END, EventKind.REPAIR_END, EventKind.SWITCH_END, EventKind.BREAK_END) \
                        and ev.version != self.version[ev.crew]:
                    continue  # stale: the crew was diverted (or its break cut by the shift end)
                material |= ev.kind in MATERIAL
                tickets |= ev.kind == EventKind.TICKET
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
            self._compute_due(material, tickets)
        out, self._accrual = self._accrual, Accrual()
        return out

    def _finished(self) -> bool:
        return (self.pending_tickets == 0 and not self.net.damaged.any()
                and self.net.served_kw >= self.net.total_kw - 1e-9)

    def _integrate(self, t1: float) -> None:
        t0 = self.t
        if t1 <= t0:
            return
        unserved_kw = self.net.total_kw - self.net.served_kw
        ens = unserved_kw * self.metrics.load_integral(t0, t1) / 1000.0
        idle = float(np.sum((self.status == IDLE) & self.on_shift)) * (t1 - t0)
        self.metrics.ens_mwh += ens
        self.metrics.idle_h += idle
        self._accrual.ens_mwh += ens
        self._accrual.idle_h += idle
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

    def _handle(self, ev: Event) -> None:
        k, kind = ev.crew, ev.kind
        cfg = self.config
        if kind == EventKind.HORIZON:
            self.done = self.truncated = True
            self._log("horizon")
        elif kind == EventKind.TICKET:
            self.pending_tickets -= 1
            self.net.confirm(ev.target)
            self._log("ticket", component=ev.target, name=self.feeder.components.names[ev.target])
        elif kind == EventKind.SHIFT_START:
            self.on_shift[k] = True
            self.status[k] = IDLE
            self.shift_end_h[k] = self.t + cfg.shift_h
            self.break_ref_h[k] = self.t
            self.held[k] = False
            self.metrics.shifts[k].append([self.t, self.t + cfg.shift_h])
            self._log("shift_start", crew=k)
            self._push(EventKind.SHIFT_END, self.shift_end_h[k], k)
        elif kind == EventKind.SHIFT_END:
            if self.status[k] in BUSY:
                self.shift_over[k] = True  # finish the job in hand first
            elif self.on_shift[k]:
                if self.status[k] == BREAK:
                    self.version[k] += 1
                self._go_off(k)
        elif kind == EventKind.BREAK_END:
            if self.status[k] == BREAK:
                self.status[k] = IDLE
                self.break_ref_h[k] = self.t
                self._log("break_end", crew=k)
        elif kind == EventKind.TRAVEL_END:
            self._arrive(k)
        elif kind == EventKind.REPAIR_END:
            c = int(self.target[k])
            self.net.end_work(c)
            self.net.repair(c)
            self.comp_claim[c] = -1
            self.metrics.repairs.append((k, c, self.t))
            self._log("repair_end", crew=k, component=c, name=self.feeder.components.names[c])
            self._become_idle(k, int(self.comp_node[c]), float(self.comp_leg[c]))
        elif kind == EventKind.SWITCH_END:
            s = int(self.target[k])
            feasible = bool(self.net.switch_toggle_feasible()[s])
            if feasible:
                self.net.set_switch(s, not self.net.switch_closed[s])
                if not self.feeder.topology.is_radial(self.net.switch_closed):  # defensive: never expected
                    raise RuntimeError("switching produced a non-radial network")
            self.switch_claim[s] = -1
            self.metrics.switch_ops += int(feasible)
            self._log("switch_end", crew=k, switch=self.feeder.topology.switch_names[s], operated=feasible,
                      closed=bool(self.net.switch_closed[s]))
            c = self.switch_comp[s]
            self._become_idle(k, int(self.comp_node[c]), float(self.comp_leg[c]))
        elif kind == EventKind.ROAD_CLOSED:
            open_ = self.router.open.copy()
            open_[ev.target] = False
            self._reroute_after(open_)
            self._log("road_closed", segment=ev.target)
        elif kind == EventKind.ROAD_REOPENED:
            open_ = self.router.open.copy()
            open_[ev.target] = True
            self.router.set_open(open_)
            self._log("road_reopened", segment=ev.target)

    def _arrive(self, k: int) -> None:
        trip = self.trips[k]
        self._credit_travel(k, trip.total_real_km)
        self.node[k] = trip.target_node
        self.at_leg_km[k] = trip.post_km
        self.trips[k] = None
        task, i = self.task[k], int(self.target[k])
        self._log("travel_end", crew=k, task=TaskKind(task).name.lower(), target=i)
        if self.shift_over[k]:  # delayed past the shift end (a re-route): no job starts in overtime
            if task == TaskKind.REPAIR:
                self.comp_claim[i] = -1
            elif task == TaskKind.SWITCH:
                self.switch_claim[i] = -1
            self._log("job_dropped", crew=k, reason="shift over")
        elif task == TaskKind.REPAIR:
            if self.net.damaged[i] and self.net.component_isolated()[i]:
                self.status[k] = REPAIR
                self.net.start_work(i)
                self.version[k] += 1
                self.task_end_h[k] = self.t + float(self.scenario.repair_h[i])
                self._log("repair_start", crew=k, component=i, name=self.feeder.components.names[i])
                self._push(EventKind.REPAIR_END, self.task_end_h[k], k, i)
                return
            self.comp_claim[i] = -1
        elif task == TaskKind.SWITCH:
            self.status[k] = SWITCHING
            self._log("switch_start", crew=k, switch=self.feeder.topology.switch_names[i])
            self.version[k] += 1
            self.task_end_h[k] = self.t + self.config.switch_op_h
            self._push(EventKind.SWITCH_END, self.task_end_h[k], k, i)
            return
        self._become_idle(k, trip.target_node, trip.post_km)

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
                if trip.kind == TaskKind.REPAIR:
                    self.comp_claim[trip.target] = -1
                elif trip.kind == TaskKind.SWITCH:
                    self.switch_claim[trip.target] = -1
                self._credit_travel(k, rem)
                self._become_idle(k, node, 0.0)
                continue
            self._drive(k, trip.kind, trip.target, trip.target_node, nodes, rem, trip.post_km)
