"""Observations, the critic's global state and the static graph of the environment.

Per agent (crew ``k``) the observation is ``{"observation": {...}, "action_mask": int8}`` with
fixed-shape float32 arrays; ``FEATURES`` names every column of every block (``COLUMNS`` indexes
them by name):

* ``bus`` (n_buses, .): energized, nominal load (MW), critical, source.
* ``component`` (n_components, .): the paper's component features -- damage flag as known,
  estimated repair time (h / 12), access-aware travel time from this crew (h / 10; 10 where
  unreachable), reachable, marginal restoration value (MW restored by repairing it alone now),
  critical (its repair can restore a critical load) -- plus claimed by another crew, claimed by
  this crew, the dark load its section feeds (MW: its own and every section below it), the
  section's restorable MW shared among its known faults,
  a tree on it still to clear, crews on it (share of the maximum), whether its true remaining
  work is known (a crew has been on site) and that work (else the estimate; h / 12), the class
  one-hot, and the section's restorable MW with the switches opened and the fuses blown between it
  and the source put back (what repairing a fault isolated by an opened sectionalizer is worth).
* ``road`` (n_road_nodes, .): x, y (/ territory), crews at the node (/ K).
* ``road_edge`` (n_road_segments, .): open, length (km), arterial, closed by trees (a tree crew
  can reopen it), claimed.
* ``switch`` (n_switches, .): closed, operable now, claimed, travel time from this crew (h / 10;
  0 for SCADA), MW served gained by operating it now under the known damage (its critical part),
  the gain of opening it and then closing one open switch, beyond what that closing gains without
  the opening (two-step lookahead, since 0.8.1: isolate, then back-feed through a tie), remote,
  and the gain of opening it once the known damage outside the part it cuts off is repaired (the
  sectionalizing lookahead: negative by the healthy load an opening in a dark feeder will cut).
* ``fuse`` (n_fuses, .): blown, re-fusable now, claimed, travel time, MW (critical MW) re-fusing restores.
* ``section`` (n_sections, .): energized, lit under the known damage, known damage (/ n_components),
  patrolled, line length (km), load (MW), travel time to its head, claimed for a patrol.
* ``crew`` (K, .): x, y (/ territory), status one-hot, repair skills per class, type one-hot
  (line, tree, assess), remaining shift (h / 12), on shift, this crew, time to the end of the
  current task (h / 12), due now, arrived.
* ``crew_node`` (K,): road node index of each crew (for crew-at-road edges).
* ``global`` (.,): t / horizon, unserved share, unserved MW, critical loads out (share),
  known unrepaired damage (/ n_components), tickets confirmed (/ n_components), rho_t,
  sin and cos of the local clock, daylight, crews due (/ K), crews on shift (/ K).

``state()`` (critic only) adds privileged information: true damage, true repair durations and
every crew's features, flattened into one float32 vector.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..grid.components import CLASS_TABLE
from ..sim.crews import CrewStatus
from ..sim.fleet import TYPE_NAMES

__all__ = ["ObservationBuilder", "FEATURES", "COLUMNS", "Columns", "TRAVEL_SCALE_H", "SHIFT_SCALE_H",
           "UNREACHABLE_TRAVEL"]

N_CLS = len(CLASS_TABLE)
FEATURES = {
    "bus": ("energized", "load_mw", "critical", "source"),
    "component": ("known_damaged", "est_repair_12h", "travel_10h", "reachable", "value_mw", "critical",
                  "claimed_other", "claimed_self", "blocked_mw", "section_gain_mw", "needs_clearing", "crews_on",
                  "work_known", "work_left_12h") + tuple(f"cls_{c.name}" for c in CLASS_TABLE)
                 + ("section_gain_restored_mw",),
    "road": ("x", "y", "crews"),
    "road_edge": ("open", "length_km", "arterial", "clearable", "claimed"),
    "switch": ("closed", "operable", "claimed", "travel_10h", "gain_mw", "gain_critical_mw", "gain_two_step_mw",
               "remote", "gain_restored_mw"),
    "fuse": ("blown", "refusable", "claimed", "travel_10h", "gain_mw", "gain_critical_mw"),
    "section": ("energized", "expected_energized", "known_damage", "patrolled", "length_km", "load_mw",
                "travel_10h", "claimed"),
    "crew": ("x", "y") + tuple(f"status_{s.name.lower()}" for s in CrewStatus) + tuple(
        f"skill_{c.name}" for c in CLASS_TABLE) + tuple(f"type_{t}" for t in TYPE_NAMES)
            + ("remaining_shift_12h", "on_shift", "self", "task_left_12h", "due", "arrived"),
    "global": ("t_frac", "unserved_share", "unserved_mw", "crit_out_share", "known_damage_share", "tickets_share",
               "rho", "clock_sin", "clock_cos", "daylight", "due_share", "on_shift_share"),
}
#: travel times are given in units of this many hours (the ``*_10h`` features)
TRAVEL_SCALE_H = 10.0
#: shift-scale durations (repair estimates, remaining shift, task left: the ``*_12h`` features)
SHIFT_SCALE_H = 12.0
#: the travel feature of an unreachable target (in ``TRAVEL_SCALE_H`` units: 100 h)
UNREACHABLE_TRAVEL = 10.0


class Columns:
    """Column index of one observation block by feature name: ``COLUMNS["component"].value_mw``.

    ``prefix("cls_")`` is the slice of a one-hot group (its columns are contiguous).
    """

    def __init__(self, names: tuple[str, ...]):
        self.names = tuple(names)
        self.index = {n: i for i, n in enumerate(self.names)}

    def __getattr__(self, name: str) -> int:
        try:
            return self.__dict__["index"][name]
        except KeyError:
            raise AttributeError(f"no observation feature {name!r}; features: {', '.join(self.names)}") from None

    def prefix(self, prefix: str) -> slice:
        cols = [i for n, i in self.index.items() if n.startswith(prefix)]
        if not cols or cols != list(range(cols[0], cols[-1] + 1)):
            raise KeyError(f"features with prefix {prefix!r} are not one contiguous group")
        return slice(cols[0], cols[-1] + 1)

    def __len__(self) -> int:
        return len(self.names)

    def __reduce__(self):
        return (Columns, (self.names,))


#: per-block column indices (writers and readers of observations use names, not positions)
COLUMNS = {block: Columns(names) for block, names in FEATURES.items()}
BUS, COMP, CREW, SW, GLOB = (COLUMNS[b] for b in ("bus", "component", "crew", "switch", "global"))
ROAD, EDGE, FUSE, SEC = COLUMNS["road"], COLUMNS["road_edge"], COLUMNS["fuse"], COLUMNS["section"]
_CLS, _SKILL, _STATUS, _TYPE = COMP.prefix("cls_"), CREW.prefix("skill_"), CREW.prefix("status_"), CREW.prefix("type_")


class ObservationBuilder:
    """Builds observations for one feeder and crew count from a :class:`~marl_restore.sim.Simulator`."""

    def __init__(self, sim):
        self.sim = sim
        f = sim.feeder
        self.feeder = f
        comps, roads, topo = f.components, f.roads, f.topology
        K, n_c = sim.K, comps.n
        across = f.settings.territory_across_km
        self.across = across
        self.shapes = {
            "bus": (f.n_buses, len(FEATURES["bus"])),
            "component": (n_c, len(FEATURES["component"])),
            "road": (roads.n_nodes, len(FEATURES["road"])),
            "road_edge": (roads.n_edges, len(FEATURES["road_edge"])),
            "switch": (sim.layout.n_switches, len(FEATURES["switch"])),
            "fuse": (sim.layout.n_fuses, len(FEATURES["fuse"])),
            "section": (sim.layout.n_sections, len(FEATURES["section"])),
            "crew": (K, len(FEATURES["crew"])),
            "crew_node": (K,),
            "global": (len(FEATURES["global"]),),
        }
        # static parts
        self.bus_static = np.zeros(self.shapes["bus"], np.float32)
        self.bus_static[:, BUS.load_mw] = f.bus_load_kw / 1000.0
        self.bus_static[:, BUS.critical] = f.bus_critical
        self.bus_static[f.bus_index[f.source_bus], BUS.source] = 1.0
        self.cls_onehot = np.eye(N_CLS, dtype=np.float32)[comps.cls]
        # "critical": the component's section (or service bus) feeds a critical load
        crit_bus = f.bus_critical
        sec_crit = np.zeros(topo.n_sections, bool)
        sec_crit[topo.bus_section[crit_bus]] = True
        self.comp_critical = np.where(topo.comp_section >= 0, sec_crit[np.maximum(topo.comp_section, 0)],
                                      crit_bus[comps.bus]).astype(np.float32)
        self.road_static = np.zeros(self.shapes["road"], np.float32)
        self.road_static[:, [ROAD.x, ROAD.y]] = roads.xy_km / across
        self.edge_static = np.zeros(self.shapes["road_edge"], np.float32)
        self.edge_static[:, EDGE.length_km] = roads.length_km
        self.edge_static[:, EDGE.arterial] = roads.road_class == 0
        self.skills = sim.skills.astype(np.float32)
        self.types = np.eye(len(TYPE_NAMES), dtype=np.float32)[sim.fleet.type_index]
        self.section_static = np.zeros(self.shapes["section"], np.float32)
        self.section_static[:, SEC.length_km] = topo.section_length_km
        self.section_static[:, SEC.load_mw] = topo.section_load_kw / 1000.0
        self.n_crit = max(1, int(f.topology.load_critical.sum()))
        self.n_c = max(1, n_c)

    # ------------------------------------------------------------------ spaces
    def observation_space(self, n_actions: int) -> spaces.Dict:
        inner = {k: spaces.Box(-np.inf, np.inf, shape=s, dtype=np.float32) for k, s in self.shapes.items()}
        return spaces.Dict({"observation": spaces.Dict(inner),
                            "action_mask": spaces.Box(0, 1, shape=(n_actions,), dtype=np.int8)})

    def state_size(self) -> int:
        n_c = self.shapes["component"][0]
        return (int(np.prod(self.shapes["bus"])) + n_c * 4 + int(np.prod(self.shapes["crew"]))
                + self.shapes["switch"][0] * 2 + self.shapes["fuse"][0] + self.shapes["global"][0])

    # ------------------------------------------------------------------ shared pieces
    def crew_nodes(self) -> np.ndarray:
        """Road node of each crew (the next node on its path while driving)."""
        sim = self.sim
        return np.array([sim.origin(k)[0] for k in range(sim.K)], dtype=np.int64)

    def _crew_block(self, k_self: int | None, nodes: np.ndarray | None = None) -> np.ndarray:
        sim = self.sim
        K = sim.K
        out = np.zeros(self.shapes["crew"], np.float32)
        nodes = self.crew_nodes() if nodes is None else nodes
        out[:, [CREW.x, CREW.y]] = sim.roads.xy_km[nodes] / self.across
        out[np.arange(K), _STATUS.start + sim.status] = 1.0
        out[:, _SKILL] = self.skills
        out[:, _TYPE] = self.types
        out[:, CREW.arrived] = sim.fleet.arrival_h <= sim.t
        rem = np.where(sim.on_shift, np.maximum(sim.shift_end_h - sim.t, 0.0), 0.0)
        out[:, CREW.remaining_shift_12h] = rem / SHIFT_SCALE_H
        out[:, CREW.on_shift] = sim.on_shift
        if k_self is not None:
            out[k_self, CREW.self] = 1.0
        busy = (sim.status != CrewStatus.IDLE) & (sim.status != CrewStatus.OFF) & (sim.status != CrewStatus.BREAK)
        out[:, CREW.task_left_12h] = np.where(busy, np.maximum(sim.task_end_h - sim.t, 0.0), 0.0) / SHIFT_SCALE_H
        due = sim.due_crews()
        if due:
            out[due, CREW.due] = 1.0
        return out

    def _global(self) -> np.ndarray:
        sim = self.sim
        net = sim.net
        served = net.state()[1]
        topo = self.feeder.topology
        unserved = net.total_kw - net.served_kw
        crit_out = float(np.sum(topo.load_critical & ~served)) / self.n_crit
        sc = sim.scenario
        n_tickets = int(np.sum(sc.damaged & (sc.confirm_h <= sim.t)))
        clock = (sc.clock_h0 + sim.t) % 24.0
        g = np.empty(len(GLOB), np.float32)
        g[GLOB.t_frac] = sim.t / sim.config.horizon_h
        g[GLOB.unserved_share] = unserved / max(net.total_kw, 1e-9)
        g[GLOB.unserved_mw] = unserved / 1000.0
        g[GLOB.crit_out_share] = crit_out
        g[GLOB.known_damage_share] = float(net.known.sum()) / self.n_c
        g[GLOB.tickets_share] = n_tickets / self.n_c
        g[GLOB.rho] = sim.rho()
        g[GLOB.clock_sin] = np.sin(2 * np.pi * clock / 24.0)
        g[GLOB.clock_cos] = np.cos(2 * np.pi * clock / 24.0)
        g[GLOB.daylight] = float(7.0 <= clock < 19.0)
        g[GLOB.due_share] = len(sim.due_crews()) / sim.K
        g[GLOB.on_shift_share] = float(sim.on_shift.sum()) / sim.K
        return g

    # ------------------------------------------------------------------ observation
    def observe(self, k: int) -> dict:
        sim = self.sim
        net = sim.net
        comps = self.feeder.components
        L = sim.layout
        bus = self.bus_static.copy()
        bus[:, BUS.energized] = net.state()[0]
        t_comp = sim.component_travel_h(k)
        reach = np.isfinite(t_comp)
        comp = np.empty(self.shapes["component"], np.float32)
        comp[:, COMP.known_damaged] = net.known
        comp[:, COMP.est_repair_12h] = sim.scenario.repair_estimate_h[comps.cls] / SHIFT_SCALE_H
        comp[:, COMP.travel_10h] = np.where(reach, t_comp / TRAVEL_SCALE_H, UNREACHABLE_TRAVEL)
        comp[:, COMP.reachable] = reach
        comp[:, COMP.value_mw] = net.marginal_value_kw() / 1000.0
        comp[:, COMP.critical] = self.comp_critical
        work = sim.work
        n_claims = np.fromiter((len(c) for c in work.repair_claims), np.float32, comps.n)
        mine = np.fromiter((k in c for c in work.repair_claims), bool, comps.n)
        comp[:, COMP.claimed_other] = np.minimum(n_claims - mine, 1.0) + (work.clear_claim >= 0) * (work.clear_claim != k)
        comp[:, COMP.claimed_self] = mine | (work.clear_claim == k)
        comp[:, COMP.blocked_mw] = net.blocked_kw() / 1000.0
        comp[:, COMP.section_gain_mw] = net.section_gain_kw() / 1000.0
        comp[:, COMP.section_gain_restored_mw] = net.section_gain_restored_kw() / 1000.0
        comp[:, COMP.needs_clearing] = net.known & (work.clear_left_h > 0)
        comp[:, COMP.crews_on] = np.fromiter((len(c) for c in work.repair_crews), np.float32, comps.n) / max(
            sim.config.max_crews_per_job, 1)
        started = ~np.isnan(work.repair_left_h) & net.damaged
        comp[:, COMP.work_known] = started
        comp[:, COMP.work_left_12h] = np.where(started, np.nan_to_num(work.repair_left_h), comp[:, COMP.est_repair_12h]
                                               * SHIFT_SCALE_H) / SHIFT_SCALE_H
        comp[:, _CLS] = self.cls_onehot
        road = self.road_static.copy()
        nodes = self.crew_nodes()
        np.add.at(road[:, ROAD.crews], nodes, 1.0 / sim.K)
        edge = self.edge_static.copy()
        edge[:, EDGE.open] = sim.router.open
        edge[:, EDGE.clearable] = sim.road_clearable & ~sim.router.open
        edge[:, EDGE.claimed] = ~work.free("clear_road")
        sw = np.zeros(self.shapes["switch"], np.float32)
        if L.n_switches:
            sw[:, SW.closed] = net.switch_closed
            sw[:, SW.operable] = net.switch_toggle_feasible()
            sw[:, SW.claimed] = ~work.free("switch")
            t_sw = np.where(sim.switch_remote, 0.0, sim.switch_travel_h(k))
            sw[:, SW.travel_10h] = np.where(np.isfinite(t_sw), t_sw / TRAVEL_SCALE_H, UNREACHABLE_TRAVEL)
            sw[:, [SW.gain_mw, SW.gain_critical_mw, SW.gain_two_step_mw]] = net.switch_gain_kw() / 1000.0
            sw[:, SW.remote] = sim.switch_remote
            sw[:, SW.gain_restored_mw] = net.switch_restored_gain_kw() / 1000.0
        fuse = np.zeros(self.shapes["fuse"], np.float32)
        if L.n_fuses:
            fuse[:, FUSE.blown] = net.blown
            fuse[:, FUSE.refusable] = net.fuse_refusable()
            fuse[:, FUSE.claimed] = ~work.free("refuse")
            t_f = sim.fuse_travel_h(k)
            fuse[:, FUSE.travel_10h] = np.where(np.isfinite(t_f), t_f / TRAVEL_SCALE_H, UNREACHABLE_TRAVEL)
            fuse[:, [FUSE.gain_mw, FUSE.gain_critical_mw]] = net.fuse_gain_kw() / 1000.0
        sec = self.section_static.copy()
        topo = self.feeder.topology
        sec[:, SEC.energized] = net.sections_on()
        sec[:, SEC.expected_energized] = net.expected_on()
        sec[:, SEC.known_damage] = np.bincount(topo.comp_section[net.known & (topo.comp_section >= 0)],
                                               minlength=topo.n_sections) / self.n_c
        sec[:, SEC.patrolled] = sim.patrolled
        t_p = sim.section_travel_h(k)
        sec[:, SEC.travel_10h] = np.where(np.isfinite(t_p), t_p / TRAVEL_SCALE_H, UNREACHABLE_TRAVEL)
        sec[:, SEC.claimed] = ~work.free("patrol")
        obs = {"bus": bus, "component": comp, "road": road, "road_edge": edge, "switch": sw, "fuse": fuse,
               "section": sec, "crew": self._crew_block(k, nodes), "crew_node": nodes.astype(np.float32),
               "global": self._global()}
        return {"observation": obs, "action_mask": sim.mask(k)}

    def state(self) -> np.ndarray:
        sim = self.sim
        net = sim.net
        bus = self.bus_static.copy()
        bus[:, BUS.energized] = net.state()[0]
        rep = np.nan_to_num(sim.scenario.repair_h, nan=0.0) / SHIFT_SCALE_H
        comp = np.stack([net.damaged, net.known, rep * net.damaged, net.marginal_value_kw() / 1000.0], axis=1)
        sw = np.zeros((sim.layout.n_switches, 2), np.float32)
        if sim.layout.n_switches:
            sw[:, 0] = net.switch_closed
            sw[:, 1] = ~sim.work.free("switch")
        blown = net.blown.astype(np.float32)
        parts = [bus.ravel(), comp.astype(np.float32).ravel(), self._crew_block(None).ravel(), sw.ravel(), blown,
                 self._global()]
        return np.concatenate(parts).astype(np.float32)

    # ------------------------------------------------------------------ static graph
    def graph_edges(self) -> dict[tuple[str, str, str], np.ndarray]:
        """Static edge indices per edge type, each (2, E) int64, both directions where undirected."""
        f = self.feeder
        comps, roads = f.components, f.roads
        ends = f.branch_ends.T
        bb = np.concatenate([ends, ends[::-1]], axis=1)
        # component-on-branch: to both end buses of its branch (service transformers: their bus)
        c_idx, c_bus = [], []
        for c in range(comps.n):
            b = comps.branch[c]
            if b >= 0:
                for bus in f.branch_ends[b]:
                    c_idx.append(c)
                    c_bus.append(int(bus))
            else:
                c_idx.append(c)
                c_bus.append(int(comps.bus[c]))
        cb = np.array([c_idx, c_bus], np.int64)
        cr = np.stack([np.arange(comps.n), roads.component_node]).astype(np.int64)
        e = roads.edges.T
        rr = np.concatenate([e, e[::-1]], axis=1).astype(np.int64)
        topo = f.topology
        sc = np.stack([np.arange(len(topo.switch_comp)), topo.switch_comp]).astype(np.int64)
        fc = np.stack([np.arange(len(topo.fuse_comp)), topo.fuse_comp]).astype(np.int64)
        pb = np.stack([np.arange(topo.n_sections), topo.section_head_bus]).astype(np.int64)
        # the component standing for a section (its first; -1 for a section without any)
        first = np.full(topo.n_sections, -1, np.int64)
        in_sec = np.flatnonzero(topo.comp_section >= 0)
        for c in in_sec[::-1]:
            first[topo.comp_section[c]] = c
        pc = np.stack([np.arange(topo.n_sections), first]).astype(np.int64)
        return {("bus", "feeder", "bus"): bb.astype(np.int64), ("component", "on", "bus"): cb,
                ("component", "at", "road"): cr, ("road", "segment", "road"): rr, ("switch", "is", "component"): sc,
                ("fuse", "is", "component"): fc, ("section", "at", "bus"): pb,
                ("section", "is", "component"): pc}
