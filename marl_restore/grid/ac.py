"""Full AC power flow of the balanced feeder equivalent with pandapower (a check on LinDistFlow).

:func:`to_pandapower` builds the same balanced positive-sequence equivalent that
:mod:`.powerflow` uses (see the module docstring of :mod:`.feeder`):

* one pandapower bus per feeder bus, ``vn_kv`` = the bus's line-to-line kV, and an
  ``ext_grid`` at the source bus holding ``source_v_pu``;
* lines: ``create_line_from_parameters`` with ``r/x ohm per km = r_pu/x_pu * z_base / length_km``
  (``z_base`` from the from-bus kV on 1000 kVA) and no shunt capacitance. 1- and 2-phase laterals
  are therefore three-phase lines whose impedance is the conductor's self impedance scaled by
  ``3 / n_phases``: their single-phase load is spread over three phases with the same relative
  voltage drop. ``max_i_ka`` is ``rating_kva / (sqrt(3) kV)``;
* switches: bus-bus switches (``et='b'``) with their state; zero impedance;
* transformers: ``create_transformer_from_parameters`` with ``vk_percent = |z|`` and
  ``vkr_percent = r`` on their own kVA (the feeder's pu values rescaled), no magnetising branch;
* regulators: one transformer per collapsed bank, ``vn_hv_kv = vn_lv_kv`` = the bus kV, with a
  ratio tap changer on the LV side set so that the LV voltage is ``tap_pu`` times the HV one
  (``tap_side='lv'``, ``tap_pos = 1``, ``tap_step_percent = 100 (tap_pu - 1)``; a negative boost
  uses ``tap_pos = -1``). ``tap_pu`` is the mean of the published phase taps. Where the
  Newton-Raphson does not converge with the published (tiny) regulator impedances, :func:`run_ac`
  retries with the regulator ``vk_percent`` floored at ``MIN_REGULATOR_VK_PERCENT`` (0.1 %);
* loads: constant PQ ``create_load`` for served loads only; capacitors: ``create_shunt`` with
  ``q_mvar = -kvar / 1000`` (pandapower's shunt ``q_mvar > 0`` consumes; a capacitor injects, and
  being a shunt its output scales with V^2, unlike LinDistFlow's constant Q);
* de-energized buses and every element touching one are set out of service, so pandapower
  solves the energized island only.

:func:`run_ac` returns per-bus voltages and per-branch flows and loading in the same layout as
:class:`~.powerflow.LinDistFlowResult`.
"""

from __future__ import annotations

import copy
import math
import warnings
import weakref

import numpy as np

from .feeder import S_BASE_KVA
from .powerflow import PowerFlowLimits, lindistflow, resolve_state
from .supply_tree import feeder_arrays, supply_tree

__all__ = ["to_pandapower", "run_ac", "MIN_REGULATOR_VK_PERCENT"]

#: Floor on a regulator's short-circuit voltage, used only when pandapower does not converge
#: with the published value. The published regulator impedances are tiny (0.001-0.01 % on the
#: bank kVA); with them and an off-nominal tap the Newton-Raphson of pandapower 3.5 does not
#: converge on intact ieee123 (reg4: 0.01 %, x/r = 1000; 0.05 % converges). The extra reactance
#: (1.7e-4 pu on 1000 kVA for reg4) moves voltages by about 1e-5 pu at reg4's flows.
MIN_REGULATOR_VK_PERCENT = 0.1


def _build(feeder, source_v_pu: float = 1.0):
    import pandapower as pp  # lazy: pandapower is slow to import (AC checks only)

    net = pp.create_empty_network(name=feeder.name, sn_mva=S_BASE_KVA / 1000.0)
    bus_pp = [pp.create_bus(net, vn_kv=b.kv_ll, name=b.name) for b in feeder.buses]
    pp.create_ext_grid(net, bus_pp[feeder.bus_index[feeder.source_bus]], vm_pu=source_v_pu, name="source")
    kinds = []   # per feeder branch: ("line"|"switch"|"trafo"|"impedance", pandapower index)
    for br in feeder.branches:
        i, j = bus_pp[feeder.bus_index[br.from_bus]], bus_pp[feeder.bus_index[br.to_bus]]
        kv = feeder.buses[feeder.bus_index[br.from_bus]].kv_ll
        z_base = kv * kv * 1000.0 / S_BASE_KVA
        if br.kind == "switch" or (br.kind == "line" and br.r_pu == 0.0 and br.x_pu == 0.0):
            kinds.append(("switch", pp.create_switch(net, i, j, et="b", closed=not br.normally_open, name=br.name)))
        elif br.kind == "line":
            max_i = br.rating_kva / (math.sqrt(3.0) * kv) / 1000.0 if math.isfinite(br.rating_kva) else 99.0
            if br.length_km > 0:
                kinds.append(("line", pp.create_line_from_parameters(
                    net, i, j, br.length_km, br.r_pu * z_base / br.length_km, br.x_pu * z_base / br.length_km,
                    0.0, max_i, name=br.name)))
            else:
                kinds.append(("impedance", pp.create_impedance(net, i, j, br.r_pu, br.x_pu,
                                                               sn_mva=S_BASE_KVA / 1000.0, name=br.name)))
        else:
            sn_kva = br.rating_kva if math.isfinite(br.rating_kva) else S_BASE_KVA
            r_own, x_own = br.r_pu * sn_kva / S_BASE_KVA, br.x_pu * sn_kva / S_BASE_KVA
            hv_kv = kv
            lv_kv = feeder.buses[feeder.bus_index[br.to_bus]].kv_ll
            vk = 100.0 * math.hypot(r_own, x_own)
            kw = dict(sn_mva=sn_kva / 1000.0, vn_hv_kv=hv_kv, vn_lv_kv=lv_kv, vkr_percent=100.0 * r_own,
                      vk_percent=vk, pfe_kw=0.0, i0_percent=0.0, name=br.name)
            if br.kind == "regulator" and br.tap_pu != 1.0:
                step = 100.0 * abs(br.tap_pu - 1.0)
                pos = 1 if br.tap_pu > 1.0 else -1
                kw.update(tap_side="lv", tap_neutral=0, tap_min=-1, tap_max=1, tap_step_percent=step,
                          tap_pos=pos, tap_step_degree=0.0, tap_changer_type="Ratio")
            kinds.append(("trafo", pp.create_transformer_from_parameters(net, i, j, **kw)))
    load_pp = [pp.create_load(net, bus_pp[feeder.bus_index[ld.bus]], p_mw=ld.kw / 1000.0, q_mvar=ld.kvar / 1000.0,
                              name=ld.name) for ld in feeder.loads]
    shunt_pp = [pp.create_shunt(net, bus_pp[feeder.bus_index[c.bus]], q_mvar=-c.kvar / 1000.0, name=c.name)
                for c in feeder.capacitors]
    reg_rows = [idx for (kind, idx), br in zip(kinds, feeder.branches) if br.kind == "regulator"]
    meta = dict(bus=np.array(bus_pp), kinds=kinds, reg_rows=reg_rows, load=np.array(load_pp, dtype=np.int64),
                shunt=np.array(shunt_pp, dtype=np.int64),
                load_p=net.load.p_mw.to_numpy().copy(), load_q=net.load.q_mvar.to_numpy().copy(),
                cap_bus=np.array([feeder.bus_index[c.bus] for c in feeder.capacitors], np.int64))
    return net, meta


def _apply_state(feeder, net, meta, sw, on, served, load_scale: float, source_v_pu: float) -> None:
    net.ext_grid.loc[:, "vm_pu"] = source_v_pu
    net.bus.loc[meta["bus"], "in_service"] = on
    ends = feeder.branch_ends
    sw_of = {int(k): s for s, k in enumerate(feeder.topology.switch_branch)}
    for k, (kind, idx) in enumerate(meta["kinds"]):
        both = bool(on[ends[k, 0]] and on[ends[k, 1]])
        closed = bool(sw[sw_of[k]]) if k in sw_of else True  # a load-break switch on a line opens the line
        if kind == "switch":
            net.switch.at[idx, "closed"] = closed and both
        else:
            table = {"line": net.line, "trafo": net.trafo, "impedance": net.impedance}[kind]
            table.at[idx, "in_service"] = both and closed
    net.load.loc[meta["load"], "in_service"] = served
    net.load.loc[meta["load"], "p_mw"] = meta["load_p"] * load_scale
    net.load.loc[meta["load"], "q_mvar"] = meta["load_q"] * load_scale
    if len(meta["shunt"]):
        net.shunt.loc[meta["shunt"], "in_service"] = on[meta["cap_bus"]]


def to_pandapower(feeder, switch_closed=None, load_served=None, *, bus_energized=None, damaged=None,
                  load_scale: float = 1.0, source_v_pu: float | None = None):
    """A pandapower net of the balanced equivalent in one configuration (see the module docstring).

    Arguments as for :func:`~.powerflow.lindistflow`. The net's element order follows the
    feeder: bus ``i`` is pandapower bus ``i``; loads and shunts follow the feeder's loads and
    capacitors. ``net.branch_map`` (an attribute added to the net) gives, per feeder branch,
    ``(table, index)`` with table one of ``line``, ``switch``, ``trafo``, ``impedance``.
    """
    base, meta = _base(feeder)
    net = copy.deepcopy(base)
    source_v_pu = feeder.settings.source_v_pu if source_v_pu is None else source_v_pu
    sw, on, served = resolve_state(feeder, switch_closed, load_served, bus_energized, damaged)
    _apply_state(feeder, net, meta, sw, on, served, load_scale, source_v_pu)
    net["branch_map"] = list(meta["kinds"])
    return net


_NETS: "weakref.WeakKeyDictionary[object, tuple]" = weakref.WeakKeyDictionary()


def _base(feeder):
    hit = _NETS.get(feeder)
    if hit is None:
        hit = _NETS[feeder] = _build(feeder)
    return hit


def _runpp_once(net, init_vm_pu=None) -> None:
    import pandapower as pp  # lazy: pandapower is slow to import (AC checks only)

    init = dict(init="flat") if init_vm_pu is None else dict(init_vm_pu=init_vm_pu, init_va_degree=0.0,
                                                            max_iteration=30)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        try:
            pp.runpp(net, numba=True, calculate_voltage_angles=True, **init)
        except ImportError:  # numba unavailable
            pp.runpp(net, numba=False, calculate_voltage_angles=True, **init)


def _runpp(net, reg_rows, init_vm_pu=None) -> bool:
    """Run the power flow; returns whether the regulator reactance floor was needed.

    From a flat start first; then with the regulator floor; then (``init_vm_pu``, the LinDistFlow
    voltages) from the LinDistFlow point: with several regulators in cascade and their published
    0.1 % impedances (IEEE 8500) the flat start is too far from the solution for Newton-Raphson.
    """
    from pandapower.powerflow import LoadflowNotConverged  # lazy: as above

    try:
        _runpp_once(net)
        return False
    except LoadflowNotConverged:
        if not len(reg_rows) and init_vm_pu is None:
            raise
    if len(reg_rows):
        vk = net.trafo.loc[reg_rows, "vk_percent"].copy()
        net.trafo.loc[reg_rows, "vk_percent"] = np.maximum(vk.to_numpy(), MIN_REGULATOR_VK_PERCENT)
        try:
            _runpp_once(net)
            return True
        except LoadflowNotConverged:
            if init_vm_pu is None:
                raise
        finally:
            net.trafo.loc[reg_rows, "vk_percent"] = vk
    _runpp_once(net, init_vm_pu)
    return False


def run_ac(feeder, switch_closed=None, load_served=None, *, bus_energized=None, damaged=None,
           load_scale: float = 1.0, source_v_pu: float | None = None) -> dict:
    """AC power flow of one configuration with pandapower.

    Returns a dict with
        ``v_pu`` (n_buses,), nan on de-energized buses;
        ``p_kw``, ``q_kvar`` (n_branches,): flow entering the branch at its supply end, in the
            direction of supply (as in LinDistFlow; 0 on unused branches);
        ``loading`` (n_branches,): ``max(|S_from|, |S_to|) / rating_kva`` (0 for unused or infinite ratings);
        ``loss_kw``: total active losses; ``bus_energized``, ``load_served``; ``converged``;
        ``regulator_vk_floored``: whether the retry with ``MIN_REGULATOR_VK_PERCENT`` was needed.

    Raises:
        pandapower.powerflow.LoadflowNotConverged: the Newton-Raphson did not converge.
    """
    net, meta = _base(feeder)
    source_v_pu = feeder.settings.source_v_pu if source_v_pu is None else source_v_pu
    sw, on, served = resolve_state(feeder, switch_closed, load_served, bus_energized, damaged)
    _apply_state(feeder, net, meta, sw, on, served, load_scale, source_v_pu)
    nb, nl = feeder.n_buses, feeder.n_branches
    v = np.full(nb, np.nan)
    pk, qk, loading = np.zeros(nl), np.zeros(nl), np.zeros(nl)
    out = dict(v_pu=v, p_kw=pk, q_kvar=qk, loading=loading, loss_kw=0.0, bus_energized=on, load_served=served,
               converged=False)
    if not on[feeder.bus_index[feeder.source_bus]]:
        return out
    ldf = lindistflow(feeder, sw, served, PowerFlowLimits(source_v_pu=source_v_pu), bus_energized=on,
                      load_scale=load_scale)
    out["regulator_vk_floored"] = _runpp(net, meta["reg_rows"], np.nan_to_num(ldf.v_pu, nan=1.0))
    v[:] = net.res_bus.vm_pu.to_numpy()[meta["bus"]]
    v[~on] = np.nan
    ends = feeder.branch_ends
    direction = supply_tree(feeder, on, sw).direction
    # Switch flows are not reported by pandapower for bus-bus switches; recover them from the
    # tree: flow into a switch = flow out of the switch's downstream side.
    flows = {}
    for k, (kind, idx) in enumerate(meta["kinds"]):
        if kind == "line":
            r = net.res_line
            flows[k] = (r.at[idx, "p_from_mw"], r.at[idx, "q_from_mvar"], r.at[idx, "p_to_mw"], r.at[idx, "q_to_mvar"])
        elif kind == "trafo":
            r = net.res_trafo
            flows[k] = (r.at[idx, "p_hv_mw"], r.at[idx, "q_hv_mvar"], r.at[idx, "p_lv_mw"], r.at[idx, "q_lv_mvar"])
        elif kind == "impedance":
            r = net.res_impedance
            flows[k] = (r.at[idx, "p_from_mw"], r.at[idx, "q_from_mvar"], r.at[idx, "p_to_mw"], r.at[idx, "q_to_mvar"])
    for k, (pf, qf, pt, qt) in flows.items():
        if not (on[ends[k, 0]] and on[ends[k, 1]]) or not np.isfinite(pf):
            continue
        if direction[k] >= 0:      # fed from the from-bus (as walked by the supply tree)
            pk[k], qk[k] = pf * 1000.0, qf * 1000.0
        else:
            pk[k], qk[k] = pt * 1000.0, qt * 1000.0
        rating = feeder.branches[k].rating_kva
        if math.isfinite(rating) and rating > 0:
            loading[k] = max(math.hypot(pf, qf), math.hypot(pt, qt)) * 1000.0 / rating
    _switch_flows(feeder, net, meta, sw, on, served, load_scale, pk, qk, loading)
    out["loss_kw"] = float(net.res_line.pl_mw.sum() + net.res_trafo.pl_mw.sum()
                           + (net.res_impedance.pl_mw.sum() if len(net.impedance) else 0.0)) * 1000.0
    out["converged"] = bool(net.converged)
    return out


def _switch_flows(feeder, net, meta, sw, on, served, load_scale, pk, qk, loading) -> None:
    """Flows through closed switches: power balance of the subtree below each switch."""
    d = feeder_arrays(feeder)
    t = supply_tree(feeder, on, sw)
    sw_cols = [c for c, k in enumerate(t.used) if meta["kinds"][k][0] == "switch"]
    if not sw_cols:
        return
    # net injection at each energized bus from the AC solution: loads + shunts + flows into
    # non-switch branches leaving the bus away from the source, minus flows arriving into it.
    n_on = len(t.on_idx)
    row_of = np.full(feeder.n_buses, -1, np.int64)
    row_of[t.on_idx] = np.arange(n_on)
    p = np.zeros(n_on)
    q = np.zeros(n_on)
    rl = row_of[d.load_bus]
    np.add.at(p, rl[served], meta["load_p"][served] * load_scale * 1000.0)
    np.add.at(q, rl[served], meta["load_q"][served] * load_scale * 1000.0)
    if len(meta["shunt"]):
        qs = net.res_shunt.q_mvar.to_numpy() * 1000.0
        cb = meta["cap_bus"]
        ok = on[cb]
        np.add.at(q, row_of[cb[ok]], qs[ok])
    # losses of non-switch branches below: attribute each branch's loss to its child bus
    for c, k in enumerate(t.used):
        if meta["kinds"][k][0] == "switch":
            continue
        j = row_of[t.child[c]]
        # flow in at the supply end minus the flow delivered at the child end = loss
        p[j] += pk[k] - _delivered(net, meta, k, t.direction[k], "p")
        q[j] += qk[k] - _delivered(net, meta, k, t.direction[k], "q")
    P = t.subtree_sum(p)
    Q = t.subtree_sum(q)
    for c in sw_cols:
        k = t.used[c]
        pk[k], qk[k] = P[c], Q[c]
        rating = feeder.branches[k].rating_kva
        if math.isfinite(rating) and rating > 0:
            loading[k] = math.hypot(P[c], Q[c]) / rating


def _delivered(net, meta, k, direction, which) -> float:
    kind, idx = meta["kinds"][k]
    if kind == "trafo":
        cols = {("p", 1): "p_lv_mw", ("q", 1): "q_lv_mvar", ("p", -1): "p_hv_mw", ("q", -1): "q_hv_mvar"}
        r = net.res_trafo
    else:
        cols = {("p", 1): "p_to_mw", ("q", 1): "q_to_mvar", ("p", -1): "p_from_mw", ("q", -1): "q_from_mvar"}
        r = net.res_line if kind == "line" else net.res_impedance
    return -float(r.at[idx, cols[(which, int(direction))]]) * 1000.0
