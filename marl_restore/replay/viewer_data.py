"""The compact arrays a browser viewer draws from, computed once from a replay and its feeder.

Every state the viewer shows at a time ``t`` is a lookup "the last entry at or before ``t``" in
these arrays; they come from the same :class:`~marl_restore.replay.inspect.Replay` methods that
``marl-restore replay FILE --at t`` reads (:meth:`Replay.served_curve`,
:meth:`Replay.damage_times`, :func:`crew_intervals`), so both report the same state.

Encoding (kept small: the HTML of a 7-day IEEE 123 episode with 12 crews stays well under 5 MB):

- times are integers in micro-hours (``us``; the log's times have 6 decimals, so this is exact);
  coordinates are integer metres; other floats are integers at a stated scale;
- monotone arrays (times, crew positions) are delta-encoded (``undelta`` is a running sum);
- repeated strings (action meanings) are indices into one ``strings`` table;
- ``-1`` stands for "never" (a time) or "absent" (a value).
"""

from __future__ import annotations

import math

import numpy as np

from .format import ReplayFormatError
from .inspect import Replay, crew_intervals

__all__ = ["US_PER_H", "STATUSES", "feeder_geometry", "replay_data", "energized_buses", "crew_keyframes",
           "undelta"]

US_PER_H = 1_000_000
#: crew statuses as :func:`crew_intervals` names them, in the order of the codes
STATUSES = ("off", "idle", "travel", "repair", "switching", "break")
KW_SCALE = 100      # served kW in units of 10 W
PROB_SCALE = 1_000_000
VALUE_SCALE = 10_000

_REQUIRED_HEADER = ("feeder", "n_crews", "total_kw", "component_names", "damaged")
_REQUIRED_EVENT = {"state": ("served_kw",), "ticket": ("component",), "repair_end": ("component",),
                   "road_closed": ("segment",), "road_reopened": ("segment",),
                   "switch_end": ("switch", "operated", "closed"),
                   "trip": ("crew", "task", "target", "nodes", "pre_km", "post_km", "t_end_h")}
_REQUIRED_DECISION = ("t_h", "crew", "action", "kind", "meaning", "n_feasible")


def _us(t_h: float) -> int:
    return int(round(float(t_h) * US_PER_H))


def _m(km: float) -> int:
    return int(round(float(km) * 1000.0))


def _delta(values) -> list[int]:
    out, prev = [], 0
    for v in values:
        v = int(v)
        out.append(v - prev)
        prev = v
    return out


def undelta(values) -> list[int]:
    """Inverse of the delta encoding (a running sum)."""
    return [int(v) for v in np.cumsum(np.asarray(values, np.int64))] if len(values) else []


def _flat(xy_km) -> list[int]:
    return [_m(v) for row in np.asarray(xy_km, float).reshape(-1, 2) for v in row]


def _missing(value) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


def _col(frame, name: str) -> list:
    """A column as a list (``None`` for every row when the file has no such field)."""
    return frame[name].tolist() if name in frame.columns else [None] * len(frame)


def _crew_index(crew) -> int:
    """``"crew_3"`` (decisions) or ``3`` (events) -> 3."""
    return int(str(crew).rsplit("_", 1)[-1])


def check_replay(rep: Replay) -> None:
    """Raise :class:`ReplayFormatError` naming the first field the viewer needs and the file lacks."""
    where = str(rep.path)
    for key in _REQUIRED_HEADER:
        if key not in rep.header:
            raise ReplayFormatError(f"{where}, line 1: the header lacks the field {key!r}")
    if "hours" not in rep.summary:
        raise ReplayFormatError(f"{where}: the summary line lacks the field 'hours'")
    ev = rep.events
    for kind, fields in _REQUIRED_EVENT.items():
        rows = ev[ev["event"] == kind]
        for f in fields:
            bad = rows.index if f not in rows.columns else rows.index[[_missing(v) for v in rows[f]]]
            if len(bad):
                t = float(rows.loc[bad[0], "t_h"])
                raise ReplayFormatError(f"{where}: a {kind!r} event at t={t:.6g} h lacks the field {f!r}")
    d = rep.decisions
    if len(d):
        for f in _REQUIRED_DECISION:
            bad = d.index if f not in d.columns else d.index[[_missing(v) for v in d[f]]]
            if len(bad):
                t = d.loc[bad[0], "t_h"] if "t_h" in d.columns else float("nan")
                raise ReplayFormatError(f"{where}: decision {int(bad[0])} (t={float(t):.6g} h) lacks the field {f!r}")


# ---------------------------------------------------------------------------------------- feeder
def feeder_geometry(feeder) -> dict:
    """Static drawing data of a feeder: buses, branches, switches, components, roads, depots."""
    topo, comps, roads = feeder.topology, feeder.components, feeder.roads
    ends = feeder.branch_ends
    bus = {b.name: i for i, b in enumerate(feeder.buses)}
    return {
        "name": feeder.name,
        "bus_xy": _flat(feeder.bus_xy_km), "bus_names": [b.name for b in feeder.buses],
        "source": bus[feeder.source_bus],
        "branches": [int(v) for v in ends.reshape(-1)],
        "switch_branch": [int(k) for k in topo.switch_branch], "switch_names": list(topo.switch_names),
        "switch_closed0": [int(v) for v in topo.normal_switch_closed],
        "comp_xy": _flat(comps.xy_km), "comp_names": list(comps.names),
        "road_xy": _flat(roads.xy_km), "road_edges": [int(v) for v in roads.edges.reshape(-1)],
        "road_class": [int(v) for v in roads.road_class],
        "depot_xy": _flat([[d.x_km, d.y_km] for d in feeder.depots]), "depot_names": [d.name for d in feeder.depots],
        "critical": [[bus[ld.bus], ld.name, ld.facility] for ld in feeder.critical_loads],
    }


# ---------------------------------------------------------------------------------------- energization
def energized_buses(rep: Replay, feeder) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per ``state`` record: its time, the energized buses and the served kW under the true damage.

    The simulator's energization (``feeder.topology.state``) is re-run on the damage and switch
    states rebuilt from the log (repairs and switch operations up to each record, the blown fuses
    each record lists); the served kW it gives matches the record's own ``served_kw``.
    """
    topo = feeder.topology
    damaged = np.zeros(feeder.components.n, bool)
    damaged[np.asarray(rep.header["damaged"], np.int64)] = True
    closed = topo.normal_switch_closed.copy()
    sw_index = {n: s for s, n in enumerate(topo.switch_names)}
    times, rows, served = [], [], []
    cache = None
    ev = rep.events
    cols = [_col(ev, c) for c in ("event", "t_h", "component", "switch", "operated", "closed", "blown")]
    blown = None  # fuses that stay open until re-fused (operations v2): each state record lists them
    for kind, t, c, sw, op, cl, bl in zip(*cols):
        if kind == "repair_end":
            damaged[int(c)] = False
            cache = None
        elif kind == "switch_end" and bool(op):
            closed[sw_index[sw]] = bool(cl)
            cache = None
        elif kind == "state":
            if isinstance(bl, list):
                now = np.zeros(len(topo.fuse_device), bool)
                now[np.asarray(bl, np.int64)] = True
                if blown is None or not np.array_equal(now, blown):
                    blown, cache = now, None
            if cache is None:
                bus_on, load_on = topo.state(damaged, closed, blown)
                cache = (bus_on.copy(), float(topo.load_kw[load_on].sum()))
            times.append(float(t))
            rows.append(cache[0])
            served.append(cache[1])
    nb = feeder.n_buses
    return np.asarray(times), (np.asarray(rows, bool) if rows else np.zeros((0, nb), bool)), np.asarray(served)


# ---------------------------------------------------------------------------------------- positions
def crew_keyframes(rep: Replay, feeder) -> list[list[tuple[int, int, int]]]:
    """Per crew, ``(t_us, x_m, y_m)`` keyframes; the position at ``t`` is linear between them.

    Built from the ``trip`` events: a crew waits where its last trip ended (its depot at first),
    drives its route node by node at the trip's speed, and a new trip, a failed re-route or a
    dispatch that found no road cuts the previous trip where the crew then is. Files without trip
    events (written before they were recorded) get straight lines from each decision's position
    to its target, arriving at the ETA.
    """
    K = int(rep.header["n_crews"])
    comps, roads = feeder.components, feeder.roads
    depots = np.array([[d.x_km, d.y_km] for d in feeder.depots], float)
    depot_of = rep.header.get("crew_depots") or [k % len(depots) for k in range(K)]
    frames: list[list[list[float]]] = [[[0.0, *depots[int(depot_of[k])]]] for k in range(K)]
    eff = roads.effective_length_km
    edge_of = {}
    for j, (a, b) in enumerate(roads.edges):
        edge_of[(int(a), int(b))] = edge_of[(int(b), int(a))] = j

    def cut(k: int, t: float) -> None:
        """Drop keyframes after ``t``, ending the list at the crew's (interpolated) position at ``t``."""
        fr = frames[k]
        if fr[-1][0] <= t:
            if fr[-1][0] < t:
                fr.append([t, fr[-1][1], fr[-1][2]])
            return
        i = max(j for j in range(len(fr)) if fr[j][0] <= t)  # fr[0] is at t=0
        (t0, x0, y0), (t1, x1, y1) = fr[i], fr[i + 1]
        w = (t - t0) / (t1 - t0)
        del fr[i + 1:]
        if t0 < t:
            fr.append([t, x0 + w * (x1 - x0), y0 + w * (y1 - y0)])

    topo = feeder.topology

    def target_xy(task: str, target: int, last_node: int) -> np.ndarray:
        """Where a trip of ``task`` ends: the site, or (a patrol's section head, a road to clear)
        the road node the trip drives to."""
        if task == "repair":
            return comps.xy_km[target]
        if task == "switch":
            return comps.xy_km[topo.switch_comp[target]]
        if task == "refuse":
            return comps.xy_km[topo.fuse_comp[target]]
        if task == "return":
            return depots[target]
        return roads.xy_km[last_node]

    ev, dec = rep.events, rep.decisions
    trips = ev[ev["event"] == "trip"]
    if len(trips):
        started = {(int(c), float(t)) for c, t in zip(trips["crew"], trips["t_h"])}
        # a crew stops where it is: a re-route found no road, or a dispatch found none (no trip event)
        stops = [(float(t), int(c)) for kind, t, c, ok in zip(ev["event"], ev["t_h"], _col(ev, "crew"),
                                                                _col(ev, "reachable"))
                 if kind == "reroute" and not _missing(ok) and not bool(ok)]
        stops += [(float(t), _crew_index(c)) for t, c, kind in zip(dec["t_h"], dec["crew"], dec["kind"])
                  if kind in ("repair", "switch", "return") and (_crew_index(c), float(t)) not in started]
        items = [(float(t), 1, int(c), (task, int(tg), list(nodes), float(pre), float(post), float(te)))
                 for t, c, task, tg, nodes, pre, post, te in zip(*(trips[f] for f in (
                     "t_h", "crew", "task", "target", "nodes", "pre_km", "post_km", "t_end_h")))]
        items += [(t, 0, k, None) for t, k in stops]  # a stop before a new trip at the same time
        for t, _, k, trip in sorted(items, key=lambda r: (r[0], r[1])):
            cut(k, t)
            if trip is None:
                continue
            task, tg, nodes, pre, post, t_end = trip
            cum = np.r_[0.0, np.cumsum([eff[edge_of[(nodes[i], nodes[i + 1])]] for i in range(len(nodes) - 1)])]
            total = pre + float(cum[-1]) + post
            for n, s in zip(nodes, cum):  # time at each node: its share of the trip's effective km
                frac = (pre + float(s)) / total if total > 0 else 1.0
                frames[k].append([t + frac * (t_end - t), *roads.xy_km[n]])
            frames[k].append([t_end, *target_xy(task, tg, nodes[-1] if nodes else -1)])
    elif len(dec):
        for t, c, kind, x, y, eta, loc in zip(dec["t_h"], dec["crew"], dec["kind"], _col(dec, "x_km"),
                                              _col(dec, "y_km"), _col(dec, "eta_h"), _col(dec, "location_km")):
            if kind not in ("repair", "switch") or _missing(eta) or _missing(x) or not isinstance(loc, list):
                continue
            k = _crew_index(c)
            cut(k, float(t))
            frames[k][-1][1:] = [float(x), float(y)]
            frames[k].append([float(eta), float(loc[0]), float(loc[1])])
    return [[(_us(t), _m(x), _m(y)) for t, x, y in fr] for fr in frames]


# ---------------------------------------------------------------------------------------- one replay
class _Strings:
    def __init__(self):
        self.items: list[str] = []
        self._index: dict[str, int] = {}

    def __call__(self, s) -> int:
        if _missing(s):
            return -1
        s = str(s)
        if s not in self._index:
            self._index[s] = len(self.items)
            self.items.append(s)
        return self._index[s]


def _q(v, scale: int) -> int | None:
    return None if _missing(v) else int(round(float(v) * scale))


def replay_data(rep: Replay, feeder) -> dict:
    """The per-time arrays of one replay (see the module docstring for the encoding)."""
    check_replay(rep)
    h = rep.header
    if list(h["component_names"]) != list(feeder.components.names):
        raise ReplayFormatError(f"{rep.path}: the replay's {len(h['component_names'])} components do not match "
                                f"feeder {feeder.name!r} ({feeder.components.n} components): it was recorded on "
                                f"another version of the feeder; pass that feeder's folder")
    K = int(h["n_crews"])
    strings = _Strings()
    curve = rep.served_curve()
    st_t, bus_on, _ = energized_buses(rep, feeder)
    changes, prev = [], np.ones(feeder.n_buses, bool)
    for i, row in enumerate(bus_on):
        flip = np.flatnonzero(row != prev)
        if len(flip):
            changes.append([i, *map(int, flip)])
            prev = row
    ev = rep.events
    roads = [[_us(t), int(s), int(kind == "road_closed")]
             for kind, t, s in zip(ev["event"], ev["t_h"], _col(ev, "segment"))
             if kind in ("road_closed", "road_reopened")]
    sw_index = {n: s for s, n in enumerate(feeder.topology.switch_names)}
    switches = [[_us(t), sw_index[s], int(bool(c))]
                for kind, t, s, op, c in zip(ev["event"], ev["t_h"], _col(ev, "switch"), _col(ev, "operated"),
                                             _col(ev, "closed"))
                if kind == "switch_end" and bool(op)]
    damage = [[c, -1 if math.isinf(tk) else _us(tk), -1 if math.isinf(tr) else _us(tr)]
              for c, (tk, tr) in sorted(rep.damage_times().items())]
    ivs = crew_intervals(rep)
    code = {s: i for i, s in enumerate(STATUSES)}
    crews = []
    for k, frames in enumerate(crew_keyframes(rep, feeder)):
        rows = ivs.get(f"crew_{k}", [])
        crews.append({"iv_t": _delta(_us(r[0]) for r in rows), "iv_s": [code[r[2]] for r in rows],
                      "kt": _delta(f[0] for f in frames), "kx": _delta(f[1] for f in frames),
                      "ky": _delta(f[2] for f in frames)})
    d = rep.decisions
    col = lambda name: _col(d, name)  # noqa: E731
    dec = {"t": _delta(_us(t) for t in col("t_h")),
           "crew": [_crew_index(c) for c in col("crew")],
           "st": [strings(s) for s in col("status")], "nf": [int(v) for v in col("n_feasible")],
           "a": [int(v) for v in col("action")], "m": [strings(s) for s in col("meaning")],
           "g": [strings(s) for s in col("greedy_meaning")],
           "ag": [-1 if _missing(v) else int(bool(v)) for v in col("agrees_with_greedy")],
           "r": [_q(v, VALUE_SCALE) for v in col("reward_since_last")],
           "rem": [_q(v, 100) for v in col("remaining_shift_h")],
           "eta": [-1 if _missing(v) else _us(v) for v in col("eta_h")],
           "erh": [_q(v, 100) for v in col("expected_repair_h")],
           "mv": [_q(v, 10) for v in col("marginal_value_kw")],
           "val": [_q(v, VALUE_SCALE) for v in col("value")]}
    tops = [v if isinstance(v, list) else None for v in col("top_k")]
    dec["top"] = [None if tk is None else [x for a, p, m in tk for x in (int(a), _q(p, PROB_SCALE), strings(m))]
                  for tk in tops]
    for key in ("val", "top", "mv", "erh", "g", "ag"):
        if all(v is None or v == -1 for v in dec[key]):
            del dec[key]  # absent for this policy (e.g. no probabilities from a heuristic)
    s = rep.summary
    return {
        "label": str(h.get("label", "")), "family": str(h.get("family", "")), "seed": h.get("scenario_seed"),
        "fingerprint": h.get("fingerprint"), "n_crews": K, "total_kw": float(h["total_kw"]),
        "version": h.get("library_version"), "file": rep.path.name,
        "summary": {k: s[k] for k in ("ens_mwh", "crit_t95_min", "travel_km", "decisions", "repairs", "hours",
                                      "terminated") if k in s},
        "t_end": _us(s["hours"]),
        "st_t": _delta(_us(t) for t in curve["t_h"]),
        "st_kw": _delta(int(round(float(v) * KW_SCALE)) for v in curve["served_kw"]),
        "bus_changes": changes, "damage": damage,
        "roads_closed0": [int(e) for e in h.get("roads_closed_at_0", [])], "roads": roads, "switches": switches,
        "crews": crews, "decisions": dec, "strings": strings.items,
    }
