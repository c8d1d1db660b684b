"""Network state of an episode: damage, switch and fuse states, energization and switching rules.

Physics uses the *true* damage (an undiscovered fault still trips its protection). Anything a
crew or a policy sees uses the *known* damage only: the marginal restoration value of a repair
and the switching rules (an operator cannot check a fault nobody has reported).

With ``fuse_latch`` a fuse that blows stays open until a crew re-fuses it; breakers and
reclosers are stateless (the dispatcher recloses them by SCADA as soon as their fault is
repaired or isolated). With ``reveal_on_energize``, an operation that should light a section
under the known damage but trips on an unknown fault reports that fault at once (the tickets of
:meth:`NetworkState.changed`).
"""

from __future__ import annotations

import numpy as np

from ..grid.powerflow import limit_excess, within_limits
from ..grid.supply_tree import supply_tree

__all__ = ["NetworkState", "limits_ok"]

_TRUE = ("damaged", "switch_closed", "blown")
_KNOWN = ("known", "switch_closed", "blown")
#: the state each cached view of :class:`NetworkState` is a function of
_DEPENDS = {"sections_on": _TRUE, "isolated": _TRUE, "blocked": _TRUE, "expected_on": _KNOWN, "value": _KNOWN,
            "section_gain": _KNOWN, "fuse_ok": _KNOWN, "fuse_gain": _KNOWN,
            "switch_ok": _KNOWN + ("working",), "switch_gain": _KNOWN + ("working",),
            "switch_restored": _KNOWN + ("working",), "section_gain_restored": _KNOWN,
            "limit_excess": _KNOWN}


def limits_ok(feeder, switch_closed, load_served, bus_energized, limits, open_branches=None) -> bool:
    """LinDistFlow limits of the energized part only (de-energized capacitors inject nothing).

    A network with at most the source bus energized carries no flow: only the source voltage counts
    (``lindistflow`` does not handle a tree without branches).
    """
    if int(np.sum(bus_energized)) <= 1:
        return limits.v_min_pu <= limits.source_for(feeder) <= limits.v_max_pu
    return within_limits(feeder, switch_closed, load_served, limits, bus_energized=bus_energized,
                         open_branches=open_branches)


def excess_of(feeder, switch_closed, load_served, bus_energized, limits, open_branches=None) -> np.ndarray | None:
    """``[over-voltage, under-voltage, overload]`` excess of the energized part beyond the limits
    (:meth:`~marl_restore.grid.powerflow.LinDistFlowResult.excess`; None: non-radial, collapsed or
    phase-starved), with the source-only case of :func:`limits_ok`."""
    if int(np.sum(bus_energized)) <= 1:
        v = limits.source_for(feeder)
        return np.maximum([v - limits.v_max_pu, limits.v_min_pu - v, 0.0], 0.0)
    return limit_excess(feeder, switch_closed, load_served, limits, bus_energized=bus_energized,
                        open_branches=open_branches)


class NetworkState:
    """Damage (true and known), switch states, blown fuses and the crews' work sites of one episode.

    Args:
        feeder: the feeder.
        limits: LinDistFlow limits of the switching rules.
        fuse_latch: blown fuses stay open until re-fused.
        switch_rules: ``"v2"`` or ``"paper"`` (see :class:`~marl_restore.sim.SimConfig`).
        reveal: operations that trip on unknown faults report them.
        limit_rule: ``"no-worse"`` or ``"strict"`` (see :class:`~marl_restore.sim.SimConfig`).
    """

    def __init__(self, feeder, limits, fuse_latch: bool = False, switch_rules: str = "paper", reveal: bool = False,
                 limit_rule: str = "strict"):
        if limit_rule not in ("no-worse", "strict"):
            raise ValueError(f"NetworkState: limit_rule = {limit_rule!r} must be 'no-worse' or 'strict'")
        self.feeder = feeder
        self.topo = feeder.topology
        self.limits = limits
        self.fuse_latch = fuse_latch
        self.switch_rules = switch_rules
        self.reveal = reveal
        self.limit_rule = limit_rule
        n = feeder.components.n
        self.damaged = np.zeros(n, bool)
        self.known = np.zeros(n, bool)
        self.switch_closed = self.topo.normal_switch_closed.copy()
        self.blown = np.zeros(len(self.topo.fuse_device), bool)
        self.working = np.zeros(self.topo.n_sections, np.int64)  # crews working in each section
        self.version = 0
        self._state = None
        self._cache: dict[str, tuple[int, object]] = {}
        self._starve_memo: dict[bytes, bool] = {}
        self.total_kw = float(self.topo.load_kw.sum())

    def reset(self, damaged: np.ndarray, known: np.ndarray) -> None:
        self.damaged = np.asarray(damaged, bool).copy()
        self.known = np.asarray(known, bool) & self.damaged
        self.switch_closed = self.topo.normal_switch_closed.copy()
        self.blown[:] = False
        self.working[:] = 0
        self._touch()
        if self.fuse_latch:
            self._latch()  # the storm blows the fuses upstream of their laterals' faults
        self._commit()

    def _touch(self) -> None:
        self.version += 1
        self._state = None

    def _cached(self, name: str, fn):
        """``fn()``, recomputed only when what it depends on changed (:data:`_DEPENDS`): the network
        version moves with every change, and a value whose inputs are the same again is reused."""
        hit = self._cache.get(name)
        if hit is not None and hit[0] == self.version:
            return hit[2]
        key = b"|".join(getattr(self, a).tobytes() for a in _DEPENDS[name])
        if hit is not None and hit[1] == key:
            self._cache[name] = (self.version, key, hit[2])
            return hit[2]
        out = fn()
        self._cache[name] = (self.version, key, out)
        return out

    @property
    def _blown(self):
        return self.blown if self.fuse_latch else None

    # ------------------------------------------------------------------ true physics
    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """``(bus_energized, load_served)`` under the true damage."""
        if self._state is None:
            self._state = self.topo.state(self.damaged, self.switch_closed, self._blown)
        return self._state

    @property
    def served_kw(self) -> float:
        return self.topo.kw_of(self.state()[1])

    def section_energized(self, sections: np.ndarray) -> np.ndarray:
        return self.sections_on()[sections]

    def sections_on(self) -> np.ndarray:
        """Energized flag per section (true damage)."""
        def f():
            bus_on = self.state()[0]
            sec_on = np.zeros(self.topo.n_sections, bool)
            sec_on[self.topo.bus_section[bus_on]] = True
            return sec_on
        return self._cached("sections_on", f)

    def expected_on(self) -> np.ndarray:
        """Energized flag per section under the *known* damage (what the operator expects lit)."""
        return self._cached("expected_on", lambda: self.topo.energized_sections(
            self.topo.faulted_sections(self.known), self.switch_closed, self._blown))

    def component_isolated(self) -> np.ndarray:
        """Per component: its section is de-energized (service transformers: always isolated).

        Cached per network version: every mask asks for it.
        """
        def f():
            sec = self.topo.comp_section
            out = np.ones(len(sec), bool)
            inner = sec >= 0
            out[inner] = ~self.section_energized(sec[inner])
            return out
        return self._cached("isolated", f)

    def blown_fuse_branches(self) -> np.ndarray:
        """Branch indices of the blown fuses (open for power flow)."""
        return self.topo.fuse_branch[self.blown] if self.fuse_latch else np.zeros(0, np.int64)

    # ------------------------------------------------------------------ changes
    def _latch(self) -> None:
        """Blow every fuse that trips on a reached fault (until none does)."""
        if not len(self.blown):
            return
        topo = self.topo
        fuse_of_device = {int(d): f for f, d in enumerate(topo.fuse_device)}
        while True:
            trips = topo.trips(topo.faulted_sections(self.damaged), self.switch_closed, self.blown)
            new = [fuse_of_device[d] for d in trips if d in fuse_of_device and not self.blown[fuse_of_device[d]]]
            if not new:
                return
            self.blown[new] = True
            self._touch()

    def changed(self) -> list[int]:
        """Settle after an operation (blow fuses onto faults) and return the unknown faults it revealed.

        An unknown fault is revealed when the operation should have lit a section under the known
        damage, but the section stays dark because that fault trips its protection.
        """
        before = self._cache.get("expected_on_committed")
        self._touch()
        if self.fuse_latch:
            trips_before = self.blown.copy()
            self._latch()
            newly_blown = self.blown & ~trips_before
        else:
            newly_blown = np.zeros(len(self.blown), bool)
        revealed: list[int] = []
        if self.reveal and before is not None:
            revealed = self._revealed(before[1], newly_blown)
        self._commit()
        return revealed

    def _commit(self) -> None:
        self._cache["expected_on_committed"] = (self.version, self.expected_on().copy())

    def _revealed(self, expected_before: np.ndarray, newly_blown: np.ndarray) -> list[int]:
        topo = self.topo
        unknown = self.damaged & ~self.known
        if not unknown.any():
            return []
        # what the operator expected lit after the operation, had the fuses that just blew held
        blown_then = self.blown & ~newly_blown if self.fuse_latch else None
        expect = topo.energized_sections(topo.faulted_sections(self.known), self.switch_closed, blown_then)
        surprise = expect & ~expected_before & ~self.sections_on()
        if not surprise.any():
            return []
        trips = topo.trips(topo.faulted_sections(self.damaged), self.switch_closed, blown_then)
        parent = topo.reach(self.switch_closed, blown_then)[1]
        below = topo.subtrees(self.switch_closed, blown_then)
        out = set()
        for d, secs in trips.items():
            region = np.ones(topo.n_sections, bool) if d < 0 else below[topo.child_of(d, parent)]
            if (region & surprise).any():
                for s in secs:
                    out.update(np.flatnonzero(unknown & (topo.comp_section == s)).tolist())
        return sorted(out)

    def confirm(self, c: int) -> None:
        if self.damaged[c] and not self.known[c]:
            self.known[c] = True
            self._touch()
            self._commit()

    def confirm_section(self, sec: int) -> list[int]:
        """A patrol: every damaged component of section ``sec`` becomes known; returns the new ones."""
        new = np.flatnonzero(self.damaged & ~self.known & (self.topo.comp_section == sec))
        if len(new):
            self.known[new] = True
            self._touch()
            self._commit()
        return new.tolist()

    def repair(self, c: int) -> None:
        self.damaged[c] = False
        self.known[c] = False
        self._touch()

    def set_switch(self, s: int, closed: bool) -> None:
        self.switch_closed[s] = closed
        self._touch()

    def refuse(self, f: int) -> None:
        self.blown[f] = False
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
    def _known_state(self, switch_closed: np.ndarray, blown=None) -> tuple[np.ndarray, np.ndarray]:
        return self.topo.state(self.known, switch_closed, self._blown if blown is None else blown)

    def marginal_value_kw(self) -> np.ndarray:
        """kW that repairing each known-damaged component alone would restore now (known damage)."""
        def f():
            topo = self.topo
            out = np.zeros(len(self.known))
            known = self.known
            bus_on, base_served = self._known_state(self.switch_closed)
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
                        out[c] = topo.served_kw(trial, self.switch_closed, self._blown) - base_kw
            return out
        return self._cached("value", f)

    def blocked_kw(self) -> np.ndarray:
        """Per component: the unserved load its section feeds (its own and every section below it in
        the present configuration; service transformers: their bus's load), what stays dark until
        its section's faults are repaired or isolated. A fault in a 0 kW trunk section of the
        breaker zone blocks the whole feeder below it."""
        def f():
            topo = self.topo
            served = self.state()[1]
            dark_kw = np.bincount(topo.bus_section[topo.load_bus], weights=topo.load_kw * ~served,
                                  minlength=topo.n_sections)
            below = topo.subtrees(self.switch_closed, self._blown)
            sec_kw = np.array([float(dark_kw[below[s]].sum()) if s in below else float(dark_kw[s])
                               for s in range(topo.n_sections)])
            sec = topo.comp_section
            load_of_bus = np.bincount(topo.load_bus, weights=topo.load_kw, minlength=self.feeder.n_buses)
            return np.where(sec >= 0, sec_kw[np.maximum(sec, 0)], load_of_bus[self.feeder.components.bus])
        return self._cached("blocked", f)

    def section_gain_kw(self) -> np.ndarray:
        """Per component: kW that repairing every known fault of its section would restore, shared
        among those faults (service transformers: their own value). A fault in a 0 kW section
        of the breaker zone blocks the whole feeder: this ranks it by that, not by the section's
        own load."""
        def f():
            topo = self.topo
            out = self.marginal_value_kw().copy()
            inline = np.flatnonzero(self.known & ~topo.comp_is_service)
            if not len(inline):
                return out
            base = topo.served_kw(self.known, self.switch_closed, self._blown)
            for s in np.unique(topo.comp_section[inline]):
                members = inline[topo.comp_section[inline] == s]
                trial = self.known.copy()
                trial[members] = False
                out[members] = (topo.served_kw(trial, self.switch_closed, self._blown) - base) / len(members)
            return out
        return self._cached("section_gain", f)

    def section_gain_restored_kw(self) -> np.ndarray:
        """Per component: ``section_gain_kw`` with the feeder put back between its section and the
        source: every normally closed switch opened on that path re-closed and every blown fuse on
        it re-fused (the value of repairing a fault that an opened sectionalizer or a blown fuse
        has isolated; ``section_gain_kw`` counts the present configuration only, in which such a
        repair restores nothing). Not below 0; service transformers: their own value."""
        def f():
            topo = self.topo
            out = self.marginal_value_kw().copy()
            inline = np.flatnonzero(self.known & ~topo.comp_is_service)
            if not len(inline):
                return out
            normal = topo.normal_switch_closed
            parent = topo.reach(normal)[1]
            sw_of = {int(d): i for i, d in enumerate(topo.switch_device)}
            fuse_of = {int(d): i for i, d in enumerate(topo.fuse_device)}
            blown = self.blown.copy()
            base = topo.served_kw(self.known, self.switch_closed, self._blown)
            for sec in np.unique(topo.comp_section[inline]):
                closed, fuses = self.switch_closed.copy(), blown.copy()
                t = int(sec)
                while parent[t] >= 0:  # up the normal supply path
                    d = int(parent[t])
                    if d in sw_of:
                        closed[sw_of[d]] = True
                    elif d in fuse_of:
                        fuses[fuse_of[d]] = False
                    t = topo.parent_section(t, parent)
                members = inline[topo.comp_section[inline] == sec]
                trial = self.known.copy()
                trial[members] = False
                kw = topo.served_kw(trial, closed, fuses if self.fuse_latch else None)
                out[members] = max(kw - base, 0.0) / len(members)
            return out
        return self._cached("section_gain_restored", f)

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
        """Per switch: whether operating it (open <-> close) is allowed now (see ``switch_rules``).

        ``paper``: opening a closed switch is always allowed; closing an open one requires that the
        network stays radial, that it energizes no known-damaged or worked-on section, and that
        LinDistFlow stays within limits. ``v2``: opening must not drop load served under the known
        damage; closing must keep the network radial, light something new and darken nothing that
        is lit under the known damage (so energizing up to a blown fuse is fine, closing into a
        fault that would trip a recloser is not), energize no worked-on section, and stay within
        the LinDistFlow limits (with ``limit_rule="no-worse"``: or make no existing violation worse,
        see :meth:`_limits_allow`). A switch known to be damaged cannot be operated.
        """
        return self._cached("switch_ok", self._switch_feasible)

    def _switch_feasible(self) -> np.ndarray:
        n_sw = len(self.switch_closed)
        ok = np.zeros(n_sw, bool)
        known_damaged_sw = self._switch_known_damaged()
        faulted = self._operator_faulted()
        base_kw = self._known_served_kw(self.switch_closed)[0] if self.switch_rules == "v2" else 0.0
        for s in range(n_sw):
            if known_damaged_sw[s]:
                continue
            trial = self.switch_closed.copy()
            trial[s] = not trial[s]
            if self.switch_closed[s]:
                ok[s] = self.switch_rules == "paper" or self._known_served_kw(trial)[0] >= base_kw - 1e-9
                continue
            if not self._closing_ok(self.switch_closed, s, faulted):
                continue  # a loop, a known fault (or a trip) or nothing new would be energized
            bus_on, served = self._known_state(trial)
            ok[s] = self._limits_allow(trial, served, bus_on, self.blown_fuse_branches()) and not self._starves(trial)
        return ok

    def _limits_allow(self, switch_closed, served, bus_on, open_branches) -> bool:
        """Whether an operation that leads to this known state passes the LinDistFlow limits under
        ``limit_rule``: within them, or (``"no-worse"``) the lit part is outside them now and no
        excess (over-voltage, under-voltage, overload) grows. Closing a switch into a dark area
        behind a lightly loaded fixed-tap regulator at 1.08 pu lowers that voltage: a strict rule
        refuses it and leaves the area dark for good."""
        if limits_ok(self.feeder, switch_closed, served, bus_on, self.limits, open_branches):
            return True
        if self.limit_rule != "no-worse":
            return False
        now = self.limit_excess_now()
        if now is None or not now.any():
            return False
        trial = excess_of(self.feeder, switch_closed, served, bus_on, self.limits, open_branches)
        return trial is not None and bool(np.all(trial <= now + 1e-9))

    def limit_excess_now(self) -> np.ndarray | None:
        """``[over-voltage, under-voltage, overload]`` excess of the lit part under the known damage
        now (zeros when within the limits; see :func:`excess_of`). Cached per network version."""
        def f():
            bus_on, served = self._known_state(self.switch_closed)
            return excess_of(self.feeder, self.switch_closed, served, bus_on, self.limits, self.blown_fuse_branches())
        return self._cached("limit_excess", f)

    def _starves(self, switch_closed: np.ndarray, blown: np.ndarray | None = None) -> bool:
        """Whether the configuration (switches, blown fuses: default the current ones) would feed
        some bus it reaches (energized now or once repaired) through fewer phases than the bus has
        (``PowerFlowLimits.phase_check``). Phase coverage depends on the supply paths only, so a
        closing checked on today's energized buses alone would starve buses as soon as a repair
        below it re-energizes them; a re-fusing extends the reach and is checked the same way."""
        if not self.limits.phase_check:
            return False
        blown = self._blown if blown is None else blown
        sw = np.asarray(switch_closed, bool)
        # it depends on the configuration only (not on the damage): memoized per configuration
        key = sw.tobytes() + (b"" if blown is None else b"|" + np.asarray(blown, bool).tobytes())
        hit = self._starve_memo.get(key)
        if hit is not None:
            return hit
        on = self.topo.reach(sw, blown)[0][self.topo.bus_section]
        base = self._starved_buses(sw)
        if int(on.sum()) <= 1:
            out = False
        elif base is not None:  # radial with every fuse in: a bus's supply path is the same in any subtree
            out = bool((base & on).any())
        else:
            open_br = self.topo.fuse_branch[np.asarray(blown, bool)] if blown is not None else None
            out = bool(supply_tree(self.feeder, on, sw, open_br).starved.any())
        if len(self._starve_memo) >= 8192:
            self._starve_memo.clear()
        self._starve_memo[key] = out
        return out

    def _starved_buses(self, sw: np.ndarray) -> np.ndarray | None:
        """Per bus, starved under switch states ``sw`` with every fuse in (None when that
        configuration is not radial). In a radial configuration each reached bus has one supply
        path, the same in every configuration that only opens fuses of it, so one supply tree
        answers the phase check of every re-fusing under these switch states."""
        key = b"base|" + sw.tobytes()
        if key in self._starve_memo:
            return self._starve_memo[key]
        topo = self.topo
        out = None
        if topo.is_radial(sw):
            on = topo.reach(sw)[0][topo.bus_section]
            out = np.zeros(self.feeder.n_buses, bool)
            if int(on.sum()) > 1:
                tree = supply_tree(self.feeder, on, sw)
                out[tree.on_idx] = tree.starved
        self._starve_memo[key] = out
        return out

    def _known_served_kw(self, switch_closed: np.ndarray) -> tuple[float, float]:
        """(all, critical) kW served under the known damage with the given switch states."""
        served = self._known_state(switch_closed)[1]
        kw = self.topo.load_kw[served]
        return float(kw.sum()), float(kw[self.topo.load_critical[served]].sum())

    def _closing_ok(self, switch_closed: np.ndarray, s: int, faulted: set[int]) -> bool:
        """Closing open switch ``s`` keeps the network radial and (paper) energizes no section seen as
        faulted, or (v2) lights something new and darkens nothing lit, under the known damage."""
        topo = self.topo
        if not topo.closing_keeps_radial(switch_closed, s, self._blown):
            return False
        trial = switch_closed.copy()
        trial[s] = True
        if self.switch_rules == "paper":
            reached = topo.reach(trial, self._blown)[0]
            newly = np.flatnonzero(reached & ~topo.reach(switch_closed, self._blown)[0])
            return len(newly) > 0 and not any(int(x) in faulted for x in newly)
        known_f = topo.faulted_sections(self.known)
        before = topo.energized_sections(known_f, switch_closed, self._blown)
        after = topo.energized_sections(known_f, trial, self._blown)
        newly = after & ~before
        worked = np.zeros(topo.n_sections, bool)
        worked[list(faulted - set(known_f.tolist()))] = True
        return bool(newly.any()) and not (before & ~after).any() and not (newly & worked).any()

    def switch_gain_kw(self) -> np.ndarray:
        """Per switch: what operating it would gain under the known damage, shape (n_switches, 3).

        Columns: kW served gained by toggling it now (negative when it drops load), the critical
        part of that gain, and a two-step lookahead for opening a closed switch: the best gain of
        opening it and then closing one open switch (feasible within the limits), less what that
        closing would gain on its own now, which is how a fault is isolated and its downstream
        back-fed. An opening is credited only with what it makes possible: a closing that is
        feasible without it adds nothing to its lookahead (before 0.8.1 it did, so every opening
        that left such a closing feasible showed that closing's gain). Infeasible toggles get 0.
        Cached per network version.
        """
        return self._cached("switch_gain", self._switch_gain)

    def _switch_gain(self) -> np.ndarray:
        n_sw = len(self.switch_closed)
        out = np.zeros((n_sw, 3))
        if not n_sw:
            return out
        ok = self.switch_toggle_feasible()
        base, base_crit = self._known_served_kw(self.switch_closed)
        faulted = self._operator_faulted()
        damaged_sw = self._switch_known_damaged()
        for s in np.flatnonzero(ok):
            trial = self.switch_closed.copy()
            trial[s] = not trial[s]
            kw, crit = self._known_served_kw(trial)
            out[s, 0], out[s, 1] = kw - base, crit - base_crit
        # what each closing gains on its own now: an opening's lookahead is credited only beyond it
        alone = np.where(ok & ~self.switch_closed, np.maximum(out[:, 0], 0.0), 0.0)
        for s in np.flatnonzero(ok & self.switch_closed):
            trial = self.switch_closed.copy()
            trial[s] = False
            best = out[s, 0]
            for t in np.flatnonzero(~trial):
                if t == s or damaged_sw[t] or not self._closing_ok(trial, int(t), faulted):
                    continue
                trial2 = trial.copy()
                trial2[t] = True
                bus_on, served = self._known_state(trial2)
                kw2 = self.topo.kw_of(served) - base - alone[t]
                if kw2 > best and self._limits_allow(trial2, served, bus_on, self.blown_fuse_branches()) \
                        and not self._starves(trial2):
                    best = kw2
            out[s, 2] = best
        return out

    def switch_restored_gain_kw(self) -> np.ndarray:
        """Per switch: the sectionalizing value of opening it, in kW served, once every known fault
        outside the part it would cut off is repaired (and every fuse re-fused). Negative by that
        part's load when the part holds no known fault: the opening costs healthy load as soon as
        power is back, and each such switch must be visited again to re-close it. Positive when it
        isolates a known fault that trips more than the part (a fault in a dark feeder can be
        sectionalized ahead of the upstream repair). 0 for open switches and infeasible openings.
        Cached per network version.
        """
        def f():
            topo = self.topo
            out = np.zeros(len(self.switch_closed))
            cand = np.flatnonzero(self.switch_toggle_feasible() & self.switch_closed)
            if not len(cand):
                return out
            reached = topo.reach(self.switch_closed)[0]
            comp_sec = np.where(topo.comp_section >= 0, topo.comp_section,
                                topo.bus_section[self.feeder.components.bus])
            for s in cand:
                trial = self.switch_closed.copy()
                trial[s] = False
                dmg = self.known & (reached & ~topo.reach(trial)[0])[comp_sec]
                out[s] = topo.served_kw(dmg, trial) - topo.served_kw(dmg, self.switch_closed)
            return out
        return self._cached("switch_restored", f)

    # ------------------------------------------------------------------ fuses
    def fuse_refusable(self) -> np.ndarray:
        """Per fuse: blown, no known unrepaired fault would blow it again, and putting it back keeps
        the network radial (its lateral is not back-fed through a tie), starves no bus and stays
        within the LinDistFlow limits under the known damage (or, with ``limit_rule="no-worse"``,
        makes no existing violation worse)."""
        def f():
            out = np.zeros(len(self.blown), bool)
            if not self.fuse_latch:
                return out
            topo = self.topo
            known_f = topo.faulted_sections(self.known)
            for fz in np.flatnonzero(self.blown):
                trial = self.blown.copy()
                trial[fz] = False
                trips = topo.trips(known_f, self.switch_closed, trial)
                if int(topo.fuse_device[fz]) in trips or -1 in trips:
                    continue  # a known fault below it (or in the source section) would blow it again
                if not topo.is_radial(self.switch_closed, trial) or self._starves(self.switch_closed, trial):
                    continue  # its lateral is back-fed through a tie: re-fusing would close a loop
                bus_on, served = self._known_state(self.switch_closed, trial)
                out[fz] = self._limits_allow(self.switch_closed, served, bus_on, topo.fuse_branch[trial])
            return out
        return self._cached("fuse_ok", f)

    def _refused_chain(self, fz: int) -> np.ndarray:
        """Blown fuses after re-fusing ``fz`` and then every blown fuse below it that no known fault
        would blow again (nested laterals: the storm blows each fuse above its own fault, so a
        re-fusing whose own section holds no load unlocks the laterals below it)."""
        topo = self.topo
        trial = self.blown.copy()
        trial[fz] = False
        sub = topo.subtrees(self.switch_closed)  # with every fuse in: the laterals below this one
        down = topo.device_down_section(int(topo.fuse_device[fz]), self.switch_closed)
        below = sub.get(down)
        if below is None:
            return trial
        cand = [int(g) for g in np.flatnonzero(trial)
                if below[topo.device_sections[topo.fuse_device[g]]].all()]
        if not cand:
            return trial
        trial[cand] = False
        known_f = topo.faulted_sections(self.known)
        for _ in range(len(cand)):  # put back the fuses that a known fault would blow again
            trips = topo.trips(known_f, self.switch_closed, trial)
            again = [g for g in cand if not trial[g] and int(topo.fuse_device[g]) in trips]
            if not again:
                break
            trial[again] = True
        return trial

    def fuse_gain_kw(self) -> np.ndarray:
        """Per fuse: (kW, critical kW) served gained under the known damage by re-fusing it now and
        then the blown fuses below it that would hold (see :meth:`_refused_chain`)."""
        def f():
            out = np.zeros((len(self.blown), 2))
            base, base_crit = self._known_served_kw(self.switch_closed)
            for fz in np.flatnonzero(self.fuse_refusable()):
                trial = self._refused_chain(int(fz))
                served = self._known_state(self.switch_closed, trial)[1]
                kw = self.topo.load_kw[served]
                out[fz] = (float(kw.sum()) - base, float(kw[self.topo.load_critical[served]].sum()) - base_crit)
            return out
        return self._cached("fuse_gain", f)

