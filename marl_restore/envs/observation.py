"""Observations, the critic's global state and the static graph of the environment.

Per agent (crew ``k``) the observation is ``{"observation": {...}, "action_mask": int8}`` with
fixed-shape float32 arrays (feature order in ``FEATURES``):

* ``bus`` (n_buses, 4): energized, nominal load (MW), critical, source.
* ``component`` (n_components, 9 + n_classes): the paper's component features -- damage flag
  as known, estimated repair time (h / 12), access-aware travel time from this crew (h / 10;
  10 where unreachable), reachable, marginal restoration value (MW restored by repairing it
  alone now), critical (its repair can restore a critical load) -- plus claimed by another
  crew, claimed by this crew, load blocked behind it (MW) and the class one-hot.
* ``road`` (n_road_nodes, 3): x, y (/ territory), crews at the node (/ K).
* ``road_edge`` (n_road_segments, 3): open, length (km), arterial.
* ``switch`` (n_switches, 7): closed, operable now, claimed, travel time from this crew (h / 10),
  MW served gained by operating it now under the known damage (its critical part), and the gain
  of opening it and then closing a tie into the isolated part (two-step lookahead).
* ``crew`` (K, 21): x, y (/ territory), status one-hot (7), repair skills per class, remaining
  shift (h / 12), on shift, this crew, time to the end of the current task (h / 12), due now.
* ``crew_node`` (K,): road node index of each crew (for crew-at-road edges).
* ``global`` (11,): t / horizon, unserved share, unserved MW, critical loads out (share),
  known unrepaired damage (/ n_components), tickets confirmed (/ n_components), rho_t,
  sin and cos of the local clock, daylight, crews due (/ K).

``state()`` (critic only) adds privileged information: true damage, true repair durations and
every crew's features, flattened into one float32 vector.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

from ..grid.components import CLASS_TABLE
from ..sim.crews import CrewStatus

__all__ = ["ObservationBuilder", "FEATURES", "COLUMNS", "Columns", "TRAVEL_SCALE_H", "SHIFT_SCALE_H",
           "UNREACHABLE_TRAVEL"]

N_CLS = len(CLASS_TABLE)
FEATURES = {
    "bus": ("energized", "load_mw", "critical", "source"),
    "component": ("known_damaged", "est_repair_12h", "travel_10h", "reachable", "value_mw", "critical",
                  "claimed_other", "claimed_self", "blocked_mw") + tuple(f"cls_{c.name}" for c in CLASS_TABLE),
    "road": ("x", "y", "crews"),
    "road_edge": ("open", "length_km", "arterial"),
    "switch": ("closed", "operable", "claimed", "travel_10h", "gain_mw", "gain_critical_mw", "gain_two_step_mw"),
    "crew": ("x", "y") + tuple(f"status_{s.name.lower()}" for s in CrewStatus) + tuple(
        f"skill_{c.name}" for c in CLASS_TABLE) + ("remaining_shift_12h", "on_shift", "self", "task_left_12h", "due"),
    "global": ("t_frac", "unserved_share", "unserved_mw", "crit_out_share", "known_damage_share", "tickets_share",
               "rho", "clock_sin", "clock_cos", "daylight", "due_share"),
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
ROAD, EDGE = COLUMNS["road"], COLUMNS["road_edge"]
_CLS, _SKILL, _STATUS = COMP.prefix("cls_"), CREW.prefix("skill_"), CREW.prefix("status_")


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
        self.n_crit = max(1, int(f.topology.load_critical.sum()))
        self.n_c = max(1, n_c)
        self._blocked_mw = None

    # ------------------------------------------------------------------ spaces
    def observation_space(self, n_actions: int) -> spaces.Dict:
        inner = {k: spaces.Box(-np.inf, np.inf, shape=s, dtype=np.float32) for k, s in self.shapes.items()}
        return spaces.Dict({"observation": spaces.Dict(inner),
                            "action_mask": spaces.Box(0, 1, shape=(n_actions,), dtype=np.int8)})

    def state_size(self) -> int:
        n_c = self.shapes["component"][0]
        return (int(np.prod(self.shapes["bus"])) + n_c * 4 + int(np.prod(self.shapes["crew"]))
                + self.shapes["switch"][0] * 2 + self.shapes["global"][0])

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
        rem = np.where(sim.on_shift, np.maximum(sim.shift_end_h - sim.t, 0.0), 0.0)
        out[:, CREW.remaining_shift_12h] = rem / SHIFT_SCALE_H
        out[:, CREW.on_shift] = sim.on_shift
        if k_self is not None:
            out[k_self, CREW.self] = 1.0
        busy = np.isin(sim.status, (CrewStatus.TRAVEL, CrewStatus.REPAIR, CrewStatus.SWITCHING, CrewStatus.RETURNING))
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
        claim = sim.comp_claim
        comp[:, COMP.claimed_other] = (claim >= 0) & (claim != k)
        comp[:, COMP.claimed_self] = claim == k
        if self._blocked_mw is None:
            self._blocked_mw = net.blocked_kw() / 1000.0
        comp[:, COMP.blocked_mw] = self._blocked_mw
        comp[:, _CLS] = self.cls_onehot
        road = self.road_static.copy()
        nodes = self.crew_nodes()
        np.add.at(road[:, ROAD.crews], nodes, 1.0 / sim.K)
        edge = self.edge_static.copy()
        edge[:, EDGE.open] = sim.router.open
        sw = np.zeros(self.shapes["switch"], np.float32)
        if L.n_switches:
            sw[:, SW.closed] = net.switch_closed
            sw[:, SW.operable] = net.switch_toggle_feasible()
            sw[:, SW.claimed] = sim.switch_claim >= 0
            t_sw = t_comp[sim.switch_comp]
            sw[:, SW.travel_10h] = np.where(np.isfinite(t_sw), t_sw / TRAVEL_SCALE_H, UNREACHABLE_TRAVEL)
            sw[:, [SW.gain_mw, SW.gain_critical_mw, SW.gain_two_step_mw]] = net.switch_gain_kw() / 1000.0
        obs = {"bus": bus, "component": comp, "road": road, "road_edge": edge, "switch": sw,
               "crew": self._crew_block(k, nodes), "crew_node": nodes.astype(np.float32), "global": self._global()}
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
            sw[:, 1] = sim.switch_claim >= 0
        parts = [bus.ravel(), comp.astype(np.float32).ravel(), self._crew_block(None).ravel(), sw.ravel(),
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
        sw_comp = self.sim.switch_comp
        sc = np.stack([np.arange(len(sw_comp)), sw_comp]).astype(np.int64)
        return {("bus", "feeder", "bus"): bb.astype(np.int64), ("component", "on", "bus"): cb,
                ("component", "at", "road"): cr, ("road", "segment", "road"): rr, ("switch", "is", "component"): sc}
