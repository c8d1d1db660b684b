"""Protection zones, sections and energization.

The feeder is cut at every *device* branch: the feeder breaker, fuses and reclosers
(protective, they trip on a fault downstream) and switches (manual, operated by crews).
What remains are *sections*: sets of buses joined by plain lines, transformers and
regulators. Devices join sections into a graph that is a tree in the normal state.

Energization, given the damaged components and the switch states:

1. A damaged component is a fault in its section (a component on a device branch belongs
   to the device's downstream section). Service transformers are the exception: each sits
   behind its own fuse and only drops the load of its bus.
2. From the source section, walk through closed switches and (untripped) protective devices.
3. For every faulted section reached, the nearest protective device upstream of it trips,
   de-energizing everything below that device, fault or not, until the fault is either
   repaired or isolated by opening a switch between it and the healthy part.
4. A bus is energized when its section is reached and lies under no tripped device.
   A load is served when its bus is energized and its service transformer is intact.

The model is stateless: energization is a function of (damage, switch states), which makes
"re-energize safely after a repair" automatic and keeps every check cheap.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Iterable, Mapping

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components, shortest_path

__all__ = ["Topology", "EnergizedState", "energized"]

PROTECTIVE = ("breaker", "recloser", "fuse")
#: device kinds a crew (or SCADA) operates open/closed: switch branches and load-break switches on lines
OPERABLE = ("switch",)


@dataclass(frozen=True)
class EnergizedState:
    """Result of :func:`energized`.

    Attributes:
        buses: names of energized buses.
        bus_mask: energized flag per bus (feeder bus order).
        served_kw: load served (energized bus and intact service transformer).
        served_mask: per-load served flag (feeder load order).
    """

    buses: frozenset[str]
    bus_mask: np.ndarray
    served_kw: float
    served_mask: np.ndarray


@dataclass(frozen=True, eq=False)
class _ReachInfo:
    reached: np.ndarray     # bool per section
    trip_of: np.ndarray     # root section tripped by a fault in each section (-1: the whole feeder)
    tin: np.ndarray         # depth-first entry number per reached section (-1 otherwise)
    tout: np.ndarray        # depth-first exit number
    by_tin: np.ndarray      # section at each entry number
    component: np.ndarray   # component of each section over the closed devices


def _components(n: int, a: list[int], b: list[int]) -> np.ndarray:
    """Connected-component label (0..c-1, in order of first appearance) of each of ``n`` nodes over
    the undirected edges ``a[i] - b[i]`` (union-find: a few dozen edges, no sparse matrix to build)."""
    root = list(range(n))

    def find(x: int) -> int:
        while root[x] != x:
            root[x] = root[root[x]]
            x = root[x]
        return x

    for u, v in zip(a, b):
        ru, rv = find(u), find(v)
        if ru != rv:
            root[max(ru, rv)] = min(ru, rv)
    label: dict[int, int] = {}
    return np.array([label.setdefault(find(x), len(label)) for x in range(n)], np.int64)


class Topology:
    """Sections and devices of one feeder; see the module docstring."""

    def __init__(self, feeder):
        self.feeder = feeder
        nb, comps = feeder.n_buses, feeder.components
        prot = {d.branch: d for d in feeder.protection}
        kinds, dev_branch, names, remote, nopen = [], [], [], [], []
        for k, br in enumerate(feeder.branches):
            d = prot.get(br.name)
            if br.kind == "switch":
                dev_branch.append(k)
                kinds.append("switch")
                names.append(br.name)
                remote.append(bool(d.remote) if d is not None else False)
                nopen.append(br.normally_open)
            elif d is not None:
                dev_branch.append(k)
                kinds.append(d.kind)
                names.append(d.name)
                remote.append(bool(d.remote))
                nopen.append(bool(d.normally_open))
        self.device_branch = np.array(dev_branch, dtype=np.int64)
        self.device_kind = tuple(kinds)
        self.device_names = tuple(names)
        self.device_remote = np.array(remote, dtype=bool)
        self.device_protective = np.array([k in PROTECTIVE for k in kinds], dtype=bool)
        is_dev = np.zeros(feeder.n_branches, bool)
        is_dev[self.device_branch] = True
        ends = feeder.branch_ends
        plain = ends[~is_dev]
        adj = sp.csr_matrix((np.ones(len(plain)), (plain[:, 0], plain[:, 1])), shape=(nb, nb))
        n_sec, labels = connected_components(adj, directed=False)
        self.n_sections = int(n_sec)
        self.bus_section = labels.astype(np.int64)
        self.source_section = int(labels[feeder.bus_index[feeder.source_bus]])
        self.device_sections = np.stack([labels[ends[self.device_branch, 0]], labels[ends[self.device_branch, 1]]],
                                        axis=1) if len(dev_branch) else np.zeros((0, 2), np.int64)
        # operable switches (switch branches and load-break switches on lines) in feeder order
        self.switch_device = np.array([d for d, kd in enumerate(kinds) if kd in OPERABLE], np.int64)
        self.switch_branch = self.device_branch[self.switch_device] if len(self.switch_device) else np.zeros(0, np.int64)
        self.switch_names = tuple(names[d] for d in self.switch_device)
        self.switch_remote = self.device_remote[self.switch_device] if len(self.switch_device) else np.zeros(0, bool)
        self.normal_switch_closed = np.array([not nopen[d] for d in self.switch_device], bool)
        # fuses (a blown fuse is an open device until a crew re-fuses it)
        self.fuse_device = np.array([d for d, kd in enumerate(kinds) if kd == "fuse"], np.int64)
        self.fuse_names = tuple(names[d] for d in self.fuse_device)
        self.fuse_branch = self.device_branch[self.fuse_device] if len(self.fuse_device) else np.zeros(0, np.int64)
        # components -> sections
        self.comp_is_service = comps.branch < 0
        sec = labels[comps.bus]
        self.comp_section = np.where(self.comp_is_service, -1, sec).astype(np.int64)
        self.comp_switch = np.full(comps.n, -1, np.int64)
        sw_of_branch = {int(k): s for s, k in enumerate(self.switch_branch)
                        if feeder.branches[int(k)].kind == "switch"}  # a switch branch's own component
        for c in range(comps.n):
            if comps.branch[c] in sw_of_branch:
                self.comp_switch[c] = sw_of_branch[int(comps.branch[c])]
        # the component that stands for a device (where crews go, whose node the model reads): a switch
        # branch's own switch component, else the first component on the device's branch
        first_on_branch: dict[int, int] = {}
        for c in range(comps.n):
            if comps.branch[c] >= 0:
                first_on_branch.setdefault(int(comps.branch[c]), c)
        own = {int(s): c for c, s in enumerate(self.comp_switch) if s >= 0}
        self.switch_comp = np.array([own.get(s, first_on_branch.get(int(b), -1))
                                     for s, b in enumerate(self.switch_branch)], np.int64)
        self.fuse_comp = np.array([first_on_branch.get(int(b), -1) for b in self.fuse_branch], np.int64)
        # loads
        self.load_bus = np.array([feeder.bus_index[ld.bus] for ld in feeder.loads], np.int64)
        self.load_kw = np.array([ld.kw for ld in feeder.loads], float)
        self.load_critical = np.array([ld.critical for ld in feeder.loads], bool)
        svc = {int(comps.bus[c]): c for c in np.flatnonzero(self.comp_is_service)}
        self.load_service_comp = np.array([svc.get(int(b), -1) for b in self.load_bus], np.int64)
        self.section_load_kw = np.bincount(labels[self.load_bus], weights=self.load_kw, minlength=self.n_sections)
        # adjacency of sections through devices: list of (device, other section) per section
        self._sec_adj: list[list[tuple[int, int]]] = [[] for _ in range(self.n_sections)]
        for d, (a, b) in enumerate(self.device_sections):
            self._sec_adj[a].append((d, int(b)))
            self._sec_adj[b].append((d, int(a)))
        self._reach_cache: dict[bytes, tuple[np.ndarray, np.ndarray, list[int]]] = {}
        # per section: its buses' line length (patrols) and a head bus (the one nearest the source)
        length = np.zeros(self.n_sections)
        for k, br in enumerate(feeder.branches):
            if br.kind == "line":  # a device's line belongs to the section below it, as its components do
                length[labels[ends[k, 1]]] += br.length_km
        self.section_length_km = length
        depth = _bus_depths(feeder)
        head = np.full(self.n_sections, -1, np.int64)
        for b in np.argsort(depth, kind="stable"):
            if head[labels[b]] < 0:
                head[labels[b]] = b
        self.section_head_bus = head
        self.section_n_components = np.bincount(np.maximum(self.comp_section, 0)[self.comp_section >= 0],
                                                minlength=self.n_sections)
        self._info_cache: dict[bytes, _ReachInfo] = {}
        self._dev_a = self.device_sections[:, 0].astype(np.int64) if len(dev_branch) else np.zeros(0, np.int64)
        self._dev_b = self.device_sections[:, 1].astype(np.int64) if len(dev_branch) else np.zeros(0, np.int64)

    # ----------------------------------------------------------------- reachability
    def _device_closed(self, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> np.ndarray:
        closed = np.ones(len(self.device_branch), bool)
        closed[self.switch_device] = switch_closed
        if blown is not None and len(self.fuse_device):
            closed[self.fuse_device] = ~np.asarray(blown, bool)
        return closed

    def reach(self, switch_closed: np.ndarray, blown: np.ndarray | None = None
              ) -> tuple[np.ndarray, np.ndarray, list[int]]:
        """Sections reached from the source through closed devices (blown fuses are open).

        Returns ``(reached, parent_device, order)``: a bool per section, the device through which
        each reached section is fed (-1 for the source section and unreached ones) and the BFS order.
        """
        switch_closed = np.asarray(switch_closed, bool)
        key = switch_closed.tobytes() if blown is None else switch_closed.tobytes() + b"|" + np.asarray(
            blown, bool).tobytes()
        hit = self._reach_cache.get(key)
        if hit is not None:
            return hit
        closed = self._device_closed(switch_closed, blown)
        reached = np.zeros(self.n_sections, bool)
        parent = np.full(self.n_sections, -1, np.int64)
        order = [self.source_section]
        reached[self.source_section] = True
        queue = deque(order)
        while queue:
            s = queue.popleft()
            for d, t in self._sec_adj[s]:
                if closed[d] and not reached[t]:
                    reached[t] = True
                    parent[t] = d
                    order.append(t)
                    queue.append(t)
        out = (reached, parent, order)
        if len(self._reach_cache) >= 4096:  # bounded: a long run sees many configurations
            self._reach_cache.clear()
        self._reach_cache[key] = out
        return out

    def subtrees(self, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> dict[int, np.ndarray]:
        """Per reached section: the mask of the sections it feeds (itself included) in this configuration."""
        reached, parent, order = self.reach(switch_closed, blown)
        out = {s: np.zeros(self.n_sections, bool) for s in order}
        for s in order:
            out[s][s] = True
        for s in reversed(order):
            if parent[s] >= 0:
                out[self.parent_section(s, parent)] |= out[s]
        return out

    def child_of(self, d: int, parent: np.ndarray) -> int:
        """The section fed through device ``d`` (the one whose parent device is ``d``)."""
        a, b = self.device_sections[d]
        return int(b) if parent[b] == d else int(a)

    def parent_section(self, s: int, parent: np.ndarray) -> int:
        d = parent[s]
        a, b = self.device_sections[d]
        return int(a if b == s else b)

    def trips(self, faulted_sections: Iterable[int], switch_closed: np.ndarray,
              blown: np.ndarray | None = None) -> dict[int, list[int]]:
        """The protective devices that trip on the reached faults: ``{device: [faulted sections]}``.

        Device ``-1`` stands for a fault in the source section (nothing upstream can clear it:
        the whole feeder is out).
        """
        info = self._info(switch_closed, blown)
        parent = self.reach(switch_closed, blown)[1]
        out: dict[int, list[int]] = {}
        for s in sorted(set(int(x) for x in faulted_sections)):
            if not info.reached[s]:
                continue
            root = int(info.trip_of[s])
            out.setdefault(int(parent[root]) if root >= 0 else -1, []).append(s)
        return out

    def device_down_section(self, d: int, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> int:
        """The section a device feeds in this configuration (its far side from the source)."""
        a, b = self.device_sections[d]
        reached, parent, _ = self.reach(switch_closed, blown)
        if reached[a] and not reached[b]:
            return int(b)
        if reached[b] and not reached[a]:
            return int(a)
        return int(b) if parent[b] == d else int(a)

    def _info(self, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> "_ReachInfo":
        """Per switch state and blown fuses (cached): the supply tree of sections with what step 3
        needs, in arrays.

        ``trip_of[s]``: the section just below the nearest protective device on the path from ``s``
        up to the source (``s`` itself if its feeding device is protective), -1 when the path
        reaches the source section without one (a fault there blacks the whole feeder out).
        ``tin``/``tout``: depth-first entry/exit numbers, so that ``t`` lies below ``r`` exactly when
        ``tin[r] <= tin[t] < tout[r]``. ``component``: connected component of each section over
        the closed devices (two sections in one component: closing a switch between them makes a loop).
        """
        sw = np.asarray(switch_closed, bool)
        key = sw.tobytes() if blown is None else sw.tobytes() + b"|" + np.asarray(blown, bool).tobytes()
        hit = self._info_cache.get(key)
        if hit is not None:
            return hit
        reached, parent, order = self.reach(sw, blown)
        n = self.n_sections
        trip_of = np.full(n, -1, np.int64)
        kids: list[list[int]] = [[] for _ in range(n)]
        for s in order[1:]:
            d = parent[s]
            a, b = self.device_sections[d]
            p = int(a if b == s else b)
            kids[p].append(s)
            trip_of[s] = s if self.device_protective[d] else trip_of[p]
        tin = np.full(n, -1, np.int64)
        tout = np.full(n, -1, np.int64)
        by_tin = np.full(len(order), -1, np.int64)
        clock = 0
        stack = [(self.source_section, 0)]
        while stack:  # iterative depth-first numbering of the reached sections
            x, i = stack.pop()
            if i == 0:
                tin[x] = clock
                by_tin[clock] = x
                clock += 1
            if i < len(kids[x]):
                stack.append((x, i + 1))
                stack.append((kids[x][i], 0))
            else:
                tout[x] = clock
        closed = self._device_closed(sw, blown)
        component = _components(n, self._dev_a[closed].tolist(), self._dev_b[closed].tolist())
        info = _ReachInfo(reached, trip_of, tin, tout, by_tin, component)
        if len(self._info_cache) >= 4096:  # bounded: a long run sees many configurations
            self._info_cache.clear()
        self._info_cache[key] = info
        return info

    def energized_sections(self, faulted_sections: Iterable[int], switch_closed: np.ndarray,
                           blown: np.ndarray | None = None) -> np.ndarray:
        """Energized flag per section given the faulted sections (step 3 of the module docstring).

        Linear in the number of sections: every reached fault trips the root section ``trip_of``
        of its protective device, and a section is dead when it lies below a tripped root.
        """
        info = self._info(switch_closed, blown)
        f = faulted_sections if isinstance(faulted_sections, np.ndarray) else np.fromiter(
            (int(x) for x in faulted_sections), np.int64)
        f = np.asarray(f, np.int64)
        f = f[info.reached[f]] if len(f) else f
        if not len(f):
            return info.reached.copy()
        roots = info.trip_of[f]
        if (roots < 0).any():  # a fault in the source section (or no protective device above it)
            return np.zeros(self.n_sections, bool)
        m = len(info.by_tin)
        diff = np.zeros(m + 1, np.int64)
        np.add.at(diff, info.tin[roots], 1)
        np.add.at(diff, info.tout[roots], -1)
        dead = info.by_tin[np.cumsum(diff[:m]) > 0]
        energ = info.reached.copy()
        energ[dead] = False
        return energ

    def faulted_sections(self, damaged: np.ndarray) -> np.ndarray:
        sec = self.comp_section[np.asarray(damaged, bool) & ~self.comp_is_service]
        mark = np.zeros(self.n_sections, bool)
        mark[sec] = True
        return np.flatnonzero(mark)

    def state(self, damaged: np.ndarray, switch_closed: np.ndarray,
              blown: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(bus_energized, load_served)`` masks for a damage mask over components (blown fuses open)."""
        damaged = np.asarray(damaged, bool)
        sec_on = self.energized_sections(self.faulted_sections(damaged), switch_closed, blown)
        bus_on = sec_on[self.bus_section]
        served = bus_on[self.load_bus].copy()
        has_svc = self.load_service_comp >= 0
        served[has_svc] &= ~damaged[self.load_service_comp[has_svc]]
        return bus_on, served

    def kw_of(self, load_served: np.ndarray) -> float:
        """Total kW of the loads flagged in ``load_served`` (feeder load order)."""
        return float(self.load_kw[load_served].sum())

    def served_kw(self, damaged: np.ndarray, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> float:
        """kW served under ``damaged`` with the given switch states (and blown fuses)."""
        return self.kw_of(self.state(damaged, switch_closed, blown)[1])

    # ----------------------------------------------------------------- switching
    def closing_keeps_radial(self, switch_closed: np.ndarray, s: int, blown: np.ndarray | None = None) -> bool:
        """Whether closing switch ``s`` keeps every closed-device path a tree (no loop)."""
        d = self.switch_device[s]
        a, b = self._dev_a[d], self._dev_b[d]
        if a == b:  # both ends in one section (a tie inside it, as IEEE 8500's WG127): a loop
            return False
        comp = self._info(np.asarray(switch_closed, bool), blown).component
        return bool(comp[a] != comp[b])

    def is_radial(self, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> bool:
        """Whether the closed-device section graph is a forest."""
        closed = self._device_closed(np.asarray(switch_closed, bool), blown)
        n_edges = int(closed.sum())
        if n_edges == 0:
            return True
        component = self._info(switch_closed, blown).component  # cached per configuration
        return n_edges == self.n_sections - (int(component.max()) + 1)

    def switch_states_array(self, states: Mapping[str, bool] | np.ndarray | None) -> np.ndarray:
        if states is None:
            return self.normal_switch_closed.copy()
        if isinstance(states, Mapping):
            out = self.normal_switch_closed.copy()
            for name, closed in states.items():
                if name not in self.switch_names:
                    raise KeyError(f"unknown switch {name!r}; switches are {', '.join(self.switch_names)}")
                out[self.switch_names.index(name)] = bool(closed)
            return out
        arr = np.asarray(states, bool)
        if arr.shape != self.normal_switch_closed.shape:
            raise ValueError(f"switch state array has shape {arr.shape}, expected {self.normal_switch_closed.shape}")
        return arr

    def damage_mask(self, damaged) -> np.ndarray:
        n = self.feeder.components.n
        if damaged is None:
            return np.zeros(n, bool)
        arr = np.asarray(list(damaged) if not isinstance(damaged, np.ndarray) else damaged)
        if arr.dtype == bool:
            if arr.shape != (n,):
                raise ValueError(f"damage mask has shape {arr.shape}, expected ({n},)")
            return arr
        mask = np.zeros(n, bool)
        names = {nm: i for i, nm in enumerate(self.feeder.components.names)}
        for item in arr.tolist():
            if isinstance(item, str):
                if item not in names:
                    raise KeyError(f"unknown component {item!r}")
                mask[names[item]] = True
            else:
                mask[int(item)] = True
        return mask


def _bus_depths(feeder) -> np.ndarray:
    """Hops from the source over all branches (open ones included), per bus."""
    nb = feeder.n_buses
    ends = feeder.branch_ends
    adj = sp.csr_matrix((np.ones(2 * len(ends)), (np.r_[ends[:, 0], ends[:, 1]], np.r_[ends[:, 1], ends[:, 0]])),
                        shape=(nb, nb))
    return shortest_path(adj, unweighted=True, indices=feeder.bus_index[feeder.source_bus])


def energized(feeder, damaged=None, switch_states=None) -> EnergizedState:
    """Energized buses and served load of ``feeder``.

    Args:
        feeder: a :class:`~marl_restore.grid.feeder.Feeder`.
        damaged: damaged components as a bool mask, indices or names (default: none).
        switch_states: switch name -> closed, or a bool array in switch order (default: normal).
    """
    topo = feeder.topology
    dmg = topo.damage_mask(damaged)
    sw = topo.switch_states_array(switch_states)
    bus_on, served = topo.state(dmg, sw)
    names = frozenset(b.name for b, on in zip(feeder.buses, bus_on) if on)
    return EnergizedState(names, bus_on, float(topo.load_kw[served].sum()), served)
