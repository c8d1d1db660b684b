"""Feasibility masks: which actions a due crew may take now (the rules of ``DESIGN.md``, Simulator).

Every action needs the crew to be due and to have the skill; a job it drives to must be
reachable on open roads. Per kind:

* ``repair`` component ``c``: a line crew rebuilds confirmed damage on an isolated section (never
  work on an energized one) once any tree on it is cleared; it may join the one crew already on
  it (``max_crews_per_job``). A tree crew clears the tree of a confirmed span nobody else clears.
* ``switch`` ``s``: the switching rules (:meth:`NetworkState.switch_toggle_feasible`) allow it and
  nobody else is on it; a SCADA switch needs no travel and any crew type, a manual one a crew that
  switches.
* ``refuse`` fuse ``f``: blown, and no known fault would blow it again.
* ``patrol`` section ``p``: dark, not patrolled yet, with something to find (lines or components).
* ``clear_road`` segment ``e``: closed by trees, not water (tree crews), reachable at one end.
* ``HOLD`` always; ``RETURN`` when not at or on the way home and home is reachable.

The time rule: with ``job_rule="fit"`` travel plus the repair estimate (or the switch time) must
fit the remaining shift; with ``"handover"`` travel plus ``min_work_h`` must (switching and
re-fusing, short jobs, must fit whole).
"""

from __future__ import annotations

import numpy as np

from .crews import TaskKind

__all__ = ["crew_mask"]

IDLE = 0


def crew_mask(sim, k: int) -> np.ndarray:
    """int8 feasibility mask of crew ``k`` over the action layout (HOLD is always 1)."""
    L = sim.layout
    cfg = sim.config
    fleet = sim.fleet
    m = np.zeros(L.n_actions, np.int8)
    m[L.hold] = 1
    if k not in sim._due:
        return m
    rem = sim.remaining_shift_h(k)
    t_comp = sim.component_travel_h(k)
    net, work = sim.net, sim.work
    handover = cfg.job_rule == "handover"
    reach_c = np.isfinite(t_comp)
    # ---- components: repair / join (line crews), clear a tree off a span (tree crews; line crews of
    # a fleet without tree crews)
    ok = np.zeros(L.n_components, bool)
    if fleet.can_repair[k]:
        n_claims = np.fromiter((len(c) for c in work.repair_claims), np.int64, len(work.repair_claims))
        mine = np.fromiter((k in c for c in work.repair_claims), bool, len(work.repair_claims))
        need = cfg.min_work_h if handover else sim.scenario.repair_estimate_h[sim.feeder.components.cls]
        ok |= (net.known & (n_claims < cfg.max_crews_per_job) & ~mine & sim.can_repair[k] & reach_c
               & (t_comp + need <= rem) & net.component_isolated() & (work.clear_left_h <= 0))
    if fleet.can_clear[k]:
        ok |= (net.known & net.damaged & (work.clear_left_h > 0) & (work.clear_claim < 0) & reach_c
               & (t_comp + cfg.min_work_h <= rem))
    m[L.block("repair")] = ok
    # ---- switches
    if L.n_switches:
        remote = sim.switch_remote
        t_sw = sim.switch_travel_h(k)
        manual_ok = fleet.can_switch[k] & np.isfinite(t_sw) & (t_sw + cfg.switch_op_h <= rem)
        remote_ok = remote & (cfg.remote_op_h <= rem)
        sw_ok = net.switch_toggle_feasible() & work.free("switch") & np.where(remote, remote_ok, manual_ok)
        if sim.task[k] == TaskKind.SWITCH:
            sw_ok[sim.target[k]] = False
        m[L.block("switch")] = sw_ok
    # ---- fuses
    if L.n_fuses and fleet.can_refuse[k]:
        t_f = sim.fuse_travel_h(k)
        m[L.block("refuse")] = (net.fuse_refusable() & work.free("refuse") & np.isfinite(t_f)
                                & (t_f + cfg.refuse_h <= rem))
    # ---- patrols
    if L.n_sections and fleet.can_patrol[k]:
        topo = sim.feeder.topology
        t_p = sim.section_travel_h(k)
        m[L.block("patrol")] = (~net.sections_on() & ~sim.patrolled & work.free("patrol") & np.isfinite(t_p)
                                & ((topo.section_length_km > 0) | (topo.section_n_components > 0))
                                & (t_p + (cfg.min_work_h if handover else 0.0) <= rem))
    # ---- roads
    if L.n_roads and fleet.can_clear[k]:
        t_r = sim.road_travel_h(k)
        m[L.block("clear_road")] = (sim.road_clearable & ~sim.router.open & work.free("clear_road")
                                    & np.isfinite(t_r) & (t_r + cfg.min_work_h <= rem))
    # ---- continuing the current job is HOLD
    if sim.task[k] != TaskKind.NONE and sim.target[k] >= 0:
        kind = {TaskKind.REPAIR: "repair", TaskKind.REFUSE: "refuse", TaskKind.PATROL: "patrol",
                TaskKind.CLEAR_ROAD: "clear_road"}.get(TaskKind(int(sim.task[k])))
        if kind is not None:
            m[L.action(kind, int(sim.target[k]))] = 0
    # ---- return home
    home = fleet.depot[k]
    at_home = sim.status[k] == IDLE and sim.node[k] == sim.depot_node[home]
    going_home = sim.task[k] == TaskKind.RETURN
    t_home = sim.travel_h_to_nodes(k)[0][sim.depot_node[home]]
    m[L.ret] = int(not at_home and not going_home and np.isfinite(t_home))
    return m
