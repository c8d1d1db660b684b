"""How far the balanced models are from the unbalanced OpenDSS solution of the same configuration.

:func:`compare` solves one configuration with LinDistFlow (:mod:`..powerflow`), optionally
pandapower's balanced AC (:mod:`..ac`) and OpenDSS (:mod:`.reference`) and returns, per
balanced model, the figures quoted in the README and printed by ``benchmarks/bench_opendss.py``:

* ``dv_max``, ``dv_mean``: per energized bus, the largest ``|V_phase - V_balanced|`` over its
  phases (pu), then the maximum and the mean over buses;
* ``dv_mean_phase_max``: the same against the mean of the bus's phase voltages (the part a
  balanced model could get right; the rest is the phase spread);
* ``v_min_err``: the balanced minimum voltage minus OpenDSS's lowest phase voltage (pu);
* ``loading_err``: on branches carrying at least 10 % of the head flow, the largest
  ``|loading_balanced - loading_worst_phase|`` (loading as a fraction of the rating);
* ``loading_max`` and ``dss_loading_max``: the highest branch loading of each;
* ``served_err``: ``(served_kw_balanced - served_kw_opendss) / served_kw_opendss``; OpenDSS's
  served power follows its load models (constant Z and I loads, ``vminpu``);
* ``dead_phase_buses``: buses energized in the balanced model with a phase below 0.5 pu (or no
  voltage) in OpenDSS: fed through fewer phases than they have;
* ``feasible`` and ``dss_feasible``: the verdict of the limits (:class:`PowerFlowLimits`) on the
  balanced solution and on every phase of the OpenDSS solution.
"""

from __future__ import annotations

import warnings

import numpy as np

from ..ac import run_ac
from ..powerflow import DEFAULT_LIMITS, PowerFlowLimits, lindistflow
from .reference import run_opendss

__all__ = ["compare", "balanced_errors", "transfer_pairs"]


def transfer_pairs(feeder) -> list[tuple[str, str]]:
    """``(opened, closed)`` switch pairs that move load to a tie: closing the normally-open tie
    ``closed`` and opening a switch ``opened`` on the loop it makes keeps the feeder radial, every
    bus energized. One pair per tie (the switch on the loop nearest the tie's far side)."""
    topo = feeder.topology
    sw = topo.normal_switch_closed
    closed_dev = topo._device_closed(sw)
    adj: dict[int, list[tuple[int, int]]] = {}
    for d, (a, b) in enumerate(topo.device_sections):
        if closed_dev[d]:
            adj.setdefault(int(a), []).append((d, int(b)))
            adj.setdefault(int(b), []).append((d, int(a)))
    dev_switch = {int(d): s for s, d in enumerate(topo.switch_device)}
    out = []
    for t in np.flatnonzero(~sw):
        a, b = (int(x) for x in topo.device_sections[topo.switch_device[t]])
        prev = {a: (None, None)}
        queue = [a]
        while queue and b not in prev:  # BFS over closed devices from one side of the tie to the other
            x = queue.pop(0)
            for d, y in adj.get(x, ()):
                if y not in prev:
                    prev[y] = (x, d)
                    queue.append(y)
        if b not in prev:
            continue
        x = b
        while prev[x][0] is not None:
            x, d = prev[x]
            if d in dev_switch:
                trial = sw.copy()
                trial[t], trial[dev_switch[d]] = True, False
                if topo.is_radial(trial) and topo.state(np.zeros(feeder.components.n, bool), trial)[0].all():
                    out.append((topo.switch_names[dev_switch[d]], topo.switch_names[t]))
                    break
    return out


def balanced_errors(v_pu, loading, served_kw, ref, limits: PowerFlowLimits = DEFAULT_LIMITS,
                    bus_energized=None, phase_starved=None) -> dict:
    """Error figures of one balanced solution against an :class:`~.reference.UnbalancedResult`."""
    on = ref.bus_energized if bus_energized is None else bus_energized
    vp = ref.v_phase_pu[on]
    vb = np.asarray(v_pu, float)[on]
    with np.errstate(all="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # buses dead on every phase in OpenDSS: all-nan rows
        per_bus = np.nanmax(np.abs(np.nan_to_num(vp, nan=np.nan) - vb[:, None]), axis=1)
        mean_phase = np.nanmean(vp, axis=1)
        dead = np.nanmin(np.where(np.isnan(vp), np.inf, vp), axis=1) < 0.5
    head = np.abs(ref.p_kw)
    big = head >= 0.1 * head.max() if head.size and head.max() > 0 else np.zeros(len(head), bool)
    lb = np.asarray(loading, float)
    ok = np.isfinite(vb) & np.isfinite(per_bus)
    feasible = bool(np.all(vb[ok] >= limits.v_min_pu) and np.all(vb[ok] <= limits.v_max_pu)
                    and np.all(lb <= limits.max_loading))
    if phase_starved is not None and limits.phase_check:
        feasible = feasible and not bool(np.any(phase_starved))
    return {
        "dv_max": float(np.max(per_bus[ok])) if ok.any() else np.nan,
        "dv_mean": float(np.mean(per_bus[ok])) if ok.any() else np.nan,
        "dv_mean_phase_max": float(np.max(np.abs(mean_phase[ok] - vb[ok]))) if ok.any() else np.nan,
        "v_min_err": float(np.min(vb[ok]) - np.nanmin(ref.v_min_phase_pu[on])) if ok.any() else np.nan,
        "loading_err": float(np.max(np.abs(lb[big] - ref.loading[big]))) if big.any() else 0.0,
        "loading_max": float(lb.max()) if lb.size else 0.0,
        "dss_loading_max": float(ref.loading.max()) if ref.loading.size else 0.0,
        "served_err": float((served_kw - ref.served_kw) / ref.served_kw) if ref.served_kw > 0 else 0.0,
        "feasible": feasible,
        "dss_feasible": ref.feasible(limits),
        "dead_phase_buses": int(np.sum(dead | ~np.isfinite(per_bus))),
    }


def compare(feeder, *, switch_closed=None, damaged=None, load_scale: float = 1.0, ac: bool = True,
            limits: PowerFlowLimits = DEFAULT_LIMITS) -> dict:
    """``{"lindistflow": {...}, "pandapower": {...}, "opendss": UnbalancedResult}`` for one configuration."""
    ref = run_opendss(feeder, switch_closed, damaged=damaged, load_scale=load_scale)
    ldf = lindistflow(feeder, switch_closed, limits=limits, damaged=damaged, load_scale=load_scale)
    # the nominal kW of the served loads, scaled: what the balanced models serve
    served = float(np.sum(np.array([ld.kw for ld in feeder.loads])[ldf.load_served])) * load_scale
    out = {"opendss": ref, "lindistflow": balanced_errors(ldf.v_pu, ldf.loading, served, ref, limits,
                                                          phase_starved=ldf.phase_starved)}
    if ac:
        from pandapower.powerflow import LoadflowNotConverged  # lazy: pandapower is slow to import (as in ac.py)

        try:
            res = run_ac(feeder, switch_closed, damaged=damaged, load_scale=load_scale,
                         source_v_pu=limits.source_for(feeder))
            out["pandapower"] = balanced_errors(res["v_pu"], res["loading"], served, ref, limits)
            out["pandapower"]["converged"] = bool(res["converged"])
        except LoadflowNotConverged:
            out["pandapower"] = {"converged": False}
    return out
