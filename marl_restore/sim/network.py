"""Network state of an episode: damage, switch states, energization and switching rules.

Physics uses the *true* damage (an undiscovered fault still trips its protection). Anything a
crew or a policy sees uses the *known* damage only: the marginal restoration value of a repair
and the switching rules (an operator cannot check a fault nobody has reported; closing into
one simply trips protection again, which the stateless energization model captures).
"""

from __future__ import annotations

import numpy as np

from ..grid.powerflow import within_limits

__all__ = ["NetworkState", "limits_ok"]


def limits_ok(feeder, switch_closed, load_served, bus_energized, limits) -> bool:
    """LinDistFlow limits of the energized part only (de-energized capacitors inject nothing).

    A network with at most the source bus energized carries no flow: only the source voltage counts
    (``lindistflow`` does not handle a tree without branches).
    """
    if int(np.sum(bus_energized)) <= 1:
        return limits.v_min_pu <= limits.source_for(feeder) <= limits.v_max_pu
    return within_limits(feeder, switch_closed, load_served, limits, bus_energized=bus_energized)


class NetworkState:
    def __init__(self, feeder, limits):
        self.feeder = feeder
        self.topo = feeder.topology
        self.limits = limits
        n = feeder.components.n
        self.damaged = np.zeros(n, bool)
        self.known = np.zeros(n, bool)
        self.switch_closed = self.topo.normal_switch_closed.copy()
        self.working = np.zeros(self.topo.n_sections, np.int64)  # crews repairing in each section
        self.version = 0
        self._state = None
        self._value_cache: tuple[int, np.ndarray] | None = None
        self._switch_cache: tuple[int, np.ndarray] | None = None
        self._isolated_cache: tuple[int, np.ndarray] | None = None
        self._gain_cache: tuple[int, np.ndarray] | None = None
        self.total_kw = float(self.topo.load_kw.sum())

    def reset(self, damaged: np.ndarray, known: np.ndarray) -> None:
        self.damaged = np.asarray(damaged, bool).copy()
        self.known = np.asarray(known, bool) & self.damaged
        self.switch_closed = self.topo.normal_switch_closed.copy()
        self.working[:] = 0
        self._touch()

    def _touch(self) -> None:
        self.version += 1
        self._state = None

    # ------------------------------------------------------------------ true physics
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(bus_energized, load_served)`` under the true damage."""
        if self._state is None:
            self._state = self.topo.state(self.damaged, self.switch_closed)
        return self._state

    @property
    def served_kw(self) -> float:
        return self.topo.kw_of(self.state()[1])

    def section_energized(self, sections: np.ndarray) -> np.ndarray:
        bus_on = self.state()[0]
        sec_on = np.zeros(self.topo.n_sections, bool)
        sec_on[self.topo.bus_section[bus_on]] = True
        return sec_on[sections]

    def component_isolated(self) -> np.ndarray:
        """Per component: its section is de-energized (service transformers: always isolated).

        Cached per network version: every mask asks for it.
        """
        if self._isolated_cache is not None and self._isolated_cache[0] == self.version:
            return self._isolated_cache[1]
        sec = self.topo.comp_section
        out = np.ones(len(sec), bool)
        inner = sec >= 0
        out[inner] = ~self.section_energized(sec[inner])
        self._isolated_cache = (self.version, out)
        return out

    # ------------------------------------------------------------------ changes
    def confirm(self, c: int) -> None:
        if self.damaged[c] and not self.known[c]:
            self.known[c] = True
            self._touch()

    def repair(self, c: int) -> None:
        self.damaged[c] = False
        self.known[c] = False
        self._touch()

    def set_switch(self, s: int, closed: bool) -> None:
        self.switch_closed[s] = closed
        self._touch()

    def start_work(self, c: int) -> None:
        sec = self.topo.comp_section[c]
        if sec >= 0:
            self.working[sec] += 1
            self._touch()

    def end_work(self, c: int) -> None:
        sec = self.topo.comp_section[c]
        if sec >= 0:
            self.working[sec] -= 1
            self._touch()

    # ------------------------------------------------------------------ what crews see
    def marginal_value_kw(self) -> np.ndarray:
        """kW that repairing each known-damaged component alone would restore now (known damage)."""
        if self._value_cache is not None and self._value_cache[0] == self.version:
            return self._value_cache[1]
        topo = self.topo
        n = len(self.known)
        out = np.zeros(n)
        known = self.known
        bus_on, base_served = topo.state(known, self.switch_closed)
        base_kw = topo.kw_of(base_served)
        svc = topo.comp_is_service
        # service transformers: their bus's load, if the bus is energized under the known damage
        idx_svc = np.flatnonzero(known & svc)
        if len(idx_svc):
            load_of_bus = np.bincount(topo.load_bus, weights=topo.load_kw, minlength=self.feeder.n_buses)
            buses = self.feeder.components.bus[idx_svc]
            out[idx_svc] = np.where(bus_on[buses], load_of_bus[buses], 0.0)
        # in-line components: only the sole known fault of a section can restore anything alone
        inline = np.flatnonzero(known & ~svc)
        if len(inline):
            secs = topo.comp_section[inline]
            uniq, counts = np.unique(secs, return_counts=True)
            single = set(uniq[counts == 1].tolist())
            for c in inline:
                if topo.comp_section[c] in single:
                    trial = known.copy()
                    trial[c] = False
                    out[c] = topo.served_kw(trial, self.switch_closed) - base_kw
        self._value_cache = (self.version, out)
        return out

    def blocked_kw(self) -> np.ndarray:
        """Per component: nominal load of its section (service transformers: their bus)."""
        topo = self.topo
        sec = topo.comp_section
        load_of_bus = np.bincount(topo.load_bus, weights=topo.load_kw, minlength=self.feeder.n_buses)
        return np.where(sec >= 0, topo.section_load_kw[np.maximum(sec, 0)], load_of_bus[self.feeder.components.bus])

    def _operator_faulted(self) -> set[int]:
        """Sections seen as faulted by the operator: known damage plus sections being worked on."""
        return set(self.topo.faulted_sections(self.known).tolist()) | set(np.flatnonzero(self.working > 0).tolist())

    def _switch_known_damaged(self) -> np.ndarray:
        topo = self.topo
        sw_comp = np.flatnonzero(topo.comp_switch >= 0)
        out = np.zeros(len(self.switch_closed), bool)
        out[topo.comp_switch[sw_comp]] = self.known[sw_comp]
        return out

    def switch_toggle_feasible(self) -> np.ndarray:
        """Per switch: whether operating it (open <-> close) is allowed now.

        Opening a closed switch is always allowed (it isolates). Closing an open one requires that
        the network stays radial, that it energizes no known-damaged or worked-on section, and that
        LinDistFlow of the resulting configuration stays within the limits. A switch known to be
        damaged cannot be operated.
        """
        if self._switch_cache is not None and self._switch_cache[0] == self.version:
            return self._switch_cache[1]
        topo = self.topo
        n_sw = len(self.switch_closed)
        ok = np.zeros(n_sw, bool)
        known_damaged_sw = self._switch_known_damaged()
        faulted = self._operator_faulted()
        for s in range(n_sw):
            if known_damaged_sw[s]:
                continue
            if self.switch_closed[s]:
                ok[s] = True
                continue
            if not self._closing_ok(self.switch_closed, s, faulted):
                continue  # a loop, a known fault or nothing new would be energized
            trial = self.switch_closed.copy()
            trial[s] = True
            bus_on, served = topo.state(self.known, trial)
            ok[s] = limits_ok(self.feeder, trial, served, bus_on, self.limits)
        self._switch_cache = (self.version, ok)
        return ok

    def _known_served_kw(self, switch_closed: np.ndarray) -> tuple[float, float]:
        """(all, critical) kW served under the known damage with the given switch states."""
        served = self.topo.state(self.known, switch_closed)[1]
        kw = self.topo.load_kw[served]
        return float(kw.sum()), float(kw[self.topo.load_critical[served]].sum())

    def _closing_ok(self, switch_closed: np.ndarray, s: int, faulted: set[int]) -> bool:
        """Closing open switch ``s`` keeps the network radial and energizes no section seen as faulted."""
        topo = self.topo
        if not topo.closing_keeps_radial(switch_closed, s):
            return False
        trial = switch_closed.copy()
        trial[s] = True
        reached = topo.reach(trial)[0]
        newly = np.flatnonzero(reached & ~topo.reach(switch_closed)[0])
        return len(newly) > 0 and not any(int(x) in faulted for x in newly)

    def switch_gain_kw(self) -> np.ndarray:
        """Per switch: what operating it would gain under the known damage, shape (n_switches, 3).

        Columns: kW served gained by toggling it now (negative when it drops load), the critical
        part of that gain, and a two-step lookahead for opening a closed switch: the best gain of
        opening it and then closing one normally-open tie into the isolated part (feasible within
        the limits), which is how a fault is isolated and its downstream back-fed. Infeasible
        toggles get 0. Cached per network version.
        """
        if self._gain_cache is not None and self._gain_cache[0] == self.version:
            return self._gain_cache[1]
        n_sw = len(self.switch_closed)
        out = np.zeros((n_sw, 3))
        if n_sw:
            ok = self.switch_toggle_feasible()
            base, base_crit = self._known_served_kw(self.switch_closed)
            faulted = self._operator_faulted()
            damaged_sw = self._switch_known_damaged()
            for s in np.flatnonzero(ok):
                trial = self.switch_closed.copy()
                trial[s] = not trial[s]
                kw, crit = self._known_served_kw(trial)
                out[s, 0], out[s, 1] = kw - base, crit - base_crit
                if not self.switch_closed[s]:
                    continue
                best = out[s, 0]
                for t in np.flatnonzero(~trial):
                    if t == s or damaged_sw[t] or not self._closing_ok(trial, int(t), faulted):
                        continue
                    trial2 = trial.copy()
                    trial2[t] = True
                    bus_on, served = self.topo.state(self.known, trial2)
                    kw2 = self.topo.kw_of(served) - base
                    if kw2 > best and limits_ok(self.feeder, trial2, served, bus_on, self.limits):
                        best = kw2
                out[s, 2] = best
        self._gain_cache = (self.version, out)
        return out

