"""Shared helpers for the simulator tests: hand-built scenarios, policies and an invariant checker."""

from __future__ import annotations

import numpy as np

from marl_restore.grid.components import CLASS_TABLE
from marl_restore.grid.powerflow import within_limits
from marl_restore.hazards import handbuilt_scenario
from marl_restore.sim import CrewStatus, Simulator, TaskKind

EPS = 1e-9


def make_scenario(feeder, damage=None, **kw):
    """A hand-built scenario (:func:`marl_restore.hazards.handbuilt_scenario`)."""
    return handbuilt_scenario(feeder, damage, **kw)


def random_policy(rng, no_hold=False):
    def pick(sim, k, m):
        ok = np.flatnonzero(m)
        if no_hold and len(ok) > 1:
            ok = ok[ok != sim.layout.hold]
        return int(rng.choice(ok))
    return pick


def greedy_policy(rng):
    """Repair when possible (random among feasible repairs), else switch or return at random, else HOLD."""
    def pick(sim, k, m):
        L = sim.layout
        rep = np.flatnonzero(m[:L.n_components])
        if len(rep):
            return int(rng.choice(rep))
        other = np.flatnonzero(m)
        other = other[other != L.hold]
        return int(rng.choice(other)) if len(other) and rng.random() < 0.5 else L.hold
    return pick


def hour_integral(mult, t0, t1):
    """Integral of the hourly piecewise-constant profile over [t0, t1], independent of the simulator.

    Beyond the end of the profile the last value holds."""
    total = 0.0
    k = int(np.floor(t0))
    while k < t1:
        lo, hi = max(t0, k), min(t1, k + 1)
        if hi > lo:
            total += (hi - lo) * mult[min(k, len(mult) - 1)]
        k += 1
    return total


class CheckedSimulator(Simulator):
    """A Simulator that checks the invariants after every event and every decision."""

    def reset(self, scenario, record=True):
        self.ens_log = []  # (t0, t1, unserved_kw)
        self.actions = []  # (t, k, a)
        self.repair_starts = []  # (t, k, c)
        self.executed = []  # (t, k, kind)
        self._lim_cache = {}
        self.checks = 0
        super().reset(scenario, record=record)

    # --------------------------------------------------------------- hooks
    def _integrate(self, t1):
        if t1 > self.t:
            served = self.feeder.topology.state(self.net.damaged, self.net.switch_closed)[1]
            unserved = self.net.total_kw - float(self.feeder.topology.load_kw[served].sum())
            self.ens_log.append((self.t, t1, unserved))
        super()._integrate(t1)

    def _handle(self, ev):
        before = self.status.copy()
        super()._handle(ev)
        for k in np.flatnonzero((self.status == CrewStatus.REPAIR) & (before != CrewStatus.REPAIR)):
            self.repair_starts.append((self.t, int(k), int(self.target[k])))
            # no repair starts outside a shift
            assert self.on_shift[k] and not self.shift_over[k] and self.t <= self.shift_end_h[k] + EPS, \
                f"crew {k} started a repair at t={self.t} outside its shift (ends {self.shift_end_h[k]})"
        self.check()

    def apply(self, k, a):
        m = self.mask(k)
        kind, _ = self.layout.decode(a)
        self.actions.append((self.t, k, int(a)))
        super().apply(k, a)
        if m[a] and kind in ("repair", "switch"):
            self.executed.append((self.t, k, kind))
            assert self.on_shift[k] and self.t < self.shift_end_h[k], f"crew {k} started a task off shift"
            assert self.t - self.break_ref_h[k] < self.config.break_every_h - EPS or self.config.break_h == 0, \
                f"crew {k} started a task with an overdue break at t={self.t}"
        self.check()

    # --------------------------------------------------------------- invariants
    def check(self):
        self.checks += 1
        net, topo, feeder = self.net, self.feeder.topology, self.feeder
        bus_on, served = net.state()
        ref_bus, ref_served = topo.state(net.damaged, net.switch_closed)
        assert np.array_equal(served, ref_served) and np.array_equal(bus_on, ref_bus)
        served_kw = float(topo.load_kw[served].sum())
        assert abs(net.served_kw - served_kw) < 1e-9
        assert abs(served_kw + (net.total_kw - net.served_kw) - feeder.topology.load_kw.sum()) < 1e-6
        assert -1e-9 <= net.served_kw <= net.total_kw + 1e-9
        # no crew works on an energized section
        sec = topo.comp_section
        sec_on = np.zeros(topo.n_sections, bool)
        sec_on[topo.bus_section[bus_on]] = True
        for k in np.flatnonzero(self.status == CrewStatus.REPAIR):
            c = int(self.target[k])
            assert self.task[k] == TaskKind.REPAIR
            assert net.damaged[c], f"crew {k} repairs an intact component {c}"
            if sec[c] >= 0:
                assert not sec_on[sec[c]], f"crew {k} works on energized section {sec[c]} (component {c})"
        # claims
        for c in np.flatnonzero(self.comp_claim >= 0):
            k = int(self.comp_claim[c])
            assert self.task[k] == TaskKind.REPAIR and self.target[k] == c, (c, k, self.task[k], self.target[k])
            assert self.status[k] in (CrewStatus.TRAVEL, CrewStatus.REPAIR)
        for s in np.flatnonzero(self.switch_claim >= 0):
            k = int(self.switch_claim[s])
            assert self.task[k] == TaskKind.SWITCH and self.target[k] == s
            assert self.status[k] in (CrewStatus.TRAVEL, CrewStatus.SWITCHING)
        busy = [(int(self.task[k]), int(self.target[k])) for k in range(self.K)
                if self.status[k] in (CrewStatus.TRAVEL, CrewStatus.REPAIR, CrewStatus.SWITCHING)
                and self.task[k] in (TaskKind.REPAIR, TaskKind.SWITCH)]
        assert len(busy) == len(set(busy)), f"two crews on the same target: {busy}"
        for k in range(self.K):
            if self.status[k] in (CrewStatus.TRAVEL, CrewStatus.REPAIR) and self.task[k] == TaskKind.REPAIR:
                assert self.comp_claim[self.target[k]] == k
            if self.status[k] == CrewStatus.OFF:
                assert not self.on_shift[k]
        # radial and within LinDistFlow limits
        assert topo.is_radial(net.switch_closed)
        key = net.switch_closed.tobytes() + served.tobytes() + bus_on.tobytes()
        if key not in self._lim_cache:
            self._lim_cache[key] = (bus_on.sum() <= 1 or within_limits(
                feeder, net.switch_closed, served, self.config.limits, bus_energized=bus_on))
        assert self._lim_cache[key], f"limits violated at t={self.t}: switches {net.switch_closed}"

    def ens_independent(self):
        mult = np.asarray(self.scenario.load_multiplier, float)
        return sum(u * hour_integral(mult, t0, t1) for t0, t1, u in self.ens_log) / 1000.0


def run_episode(sim, scenario, policy, record=True):
    sim.reset(scenario, record=record)
    while not sim.done:
        for k in sim.due_crews():
            sim.apply(k, policy(sim, k, sim.mask(k)))
        sim.advance()
    return sim


def replay(sim, scenario, actions, record=True):
    """Replay recorded ``(t, k, a)`` decisions in order; checks that the decision points match."""
    sim.reset(scenario, record=record)
    it = iter(actions)
    while not sim.done:
        for k in sim.due_crews():
            t, k0, a = next(it)
            assert (t, k0) == (sim.t, k)
            sim.apply(k, a)
        sim.advance()
    assert next(it, None) is None
    return sim
