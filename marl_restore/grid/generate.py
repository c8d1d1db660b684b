"""Procedural radial feeders, written in the library's feeder-folder format.

:func:`generate_feeder` draws one overhead distribution feeder from a seed and writes the files
that :func:`marl_restore.grid.load_feeder` reads (``buses.csv``, ``branches.csv``, ``lines.csv``,
``loads.csv``, ``critical_loads.csv``, ``protection.csv``, ``depots.csv``, ``settings.csv``):

* a **trunk** from the substation (12.47 kV, three-phase) of ``trunk_km`` in 0.3-0.8 km spans
  between buses, wandering at most 35 degrees from its heading;
* **laterals** tapped off trunk buses, 0.4-2.5 km each in 0.2-0.6 km spans, roughly perpendicular
  to the trunk, alternating sides;
* **loads** on every non-source bus: lognormal kW (median 60 kW, the size of a pole-top
  transformer group; clipped to 10-400 kW) at power factor 0.95; one to three critical loads
  (clinic, shelter, water) on random buses;
* **protection**: a breaker on the first trunk span, a recloser at about a third of the trunk,
  a fuse at every lateral tap; sectionalizing switches on the trunk (one per about 2 km, the
  first remote-controlled); **ties**: one or two normally open switches from a lateral end to the
  nearest bus of another lateral (the back-feed paths switching plans use);
* one or two **depots** near the substation and the far end;
* optionally (``regulators=True``) **line voltage regulators** on the trunk: walking down the
  intact LinDistFlow profile, a regulator goes on the trunk span where the voltage would fall
  below 0.98 pu, its tap (5/8 % steps, at most +10 %) set to bring its output to 1.03 pu, up to
  four in series. Long or heavily loaded trunks need them to stay within the 0.95 pu limit (as
  utility feeders such as IEEE 8500 have them); without them such a feeder is infeasible intact
  and every closing that energizes more of it is refused.

Impedances are those of a 336 kcmil ACSR line (0.31 + j0.41 ohm/km on the trunk, 1/0 ACSR on the
laterals: 0.63 + j0.45 ohm/km). The territory is the feeder's extent. Everything is a function of
``seed``: the same seed writes the same files.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np

from .loader import FeederWarning, load_folder
from .powerflow import lindistflow

__all__ = ["generate_feeder", "GENERATOR_DEFAULTS"]

GENERATOR_DEFAULTS = {"trunk_km": (3.0, 8.0), "n_laterals": (4, 12), "base_kv_ll": 12.47, "switch_spacing_km": 2.0}
_FACILITIES = ("clinic", "shelter", "water")
#: regulator placement (``regulators=True``): trigger and set points (pu), tap step and range, count
REGULATOR_RULE = {"trigger_pu": 0.98, "set_pu": 1.03, "tap_step": 0.00625, "max_tap": 1.1, "max_count": 4}


def _check(name: str, lo, hi, v) -> None:
    if not (lo <= v <= hi):
        raise ValueError(f"generate_feeder {name} = {v}: must be in [{lo}, {hi}]")


def generate_feeder(folder: str | Path, seed: int, trunk_km: float | None = None, n_laterals: int | None = None,
                    n_ties: int | None = None, name: str | None = None,
                    switch_spacing_km: float | None = None, regulators: bool = False) -> Path:
    """Write a random radial feeder to ``folder`` (created) and return the folder.

    ``trunk_km``, ``n_laterals`` and ``n_ties`` default to draws from the seed (3-8 km, 4-12
    laterals, 1-2 ties); ``name`` defaults to ``gen<seed>``. ``switch_spacing_km`` (default 2)
    sets the density of the trunk's sectionalizing switches: about one per that many km, at most
    one per trunk bus (a smaller spacing gives a switch-rich feeder, as utility feeders with
    many load-break switches are). ``regulators`` places trunk voltage regulators where the intact
    feeder needs them (:data:`REGULATOR_RULE`; the same feeder otherwise, so ``False`` writes
    exactly the files of earlier versions).
    """
    if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"generate_feeder seed = {seed!r}: must be an integer >= 0")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 0xFEED]))
    trunk_km = float(rng.uniform(*GENERATOR_DEFAULTS["trunk_km"])) if trunk_km is None else float(trunk_km)
    n_laterals = int(rng.integers(GENERATOR_DEFAULTS["n_laterals"][0], GENERATOR_DEFAULTS["n_laterals"][1] + 1)) \
        if n_laterals is None else int(n_laterals)
    n_ties = int(rng.integers(1, 3)) if n_ties is None else int(n_ties)
    spacing = GENERATOR_DEFAULTS["switch_spacing_km"] if switch_spacing_km is None else float(switch_spacing_km)
    _check("trunk_km", 0.5, 50.0, trunk_km)
    _check("switch_spacing_km", 0.3, 50.0, spacing)
    _check("n_laterals", 0, 60, n_laterals)
    _check("n_ties", 0, 10, n_ties)
    name = name or f"gen{int(seed)}"
    kv = GENERATOR_DEFAULTS["base_kv_ll"]

    buses = [("S", 0.0, 0.0)]
    lines = []  # (name, from, to, km, kind) kind: trunk | lateral | switch | tie
    heading = float(rng.uniform(0, 2 * math.pi))
    # trunk
    trunk = ["S"]
    x = y = 0.0
    done = 0.0
    while done < trunk_km - 1e-9:
        span = min(float(rng.uniform(0.3, 0.8)), trunk_km - done) if trunk_km - done > 0.35 else trunk_km - done
        h = heading + float(rng.uniform(-0.6, 0.6))
        x, y = x + span * math.cos(h), y + span * math.sin(h)
        b = f"T{len(trunk)}"
        buses.append((b, x, y))
        lines.append((f"LT{len(trunk)}", trunk[-1], b, span, "trunk"))
        trunk.append(b)
        done += span
    # laterals off trunk buses (not the source), alternating sides
    taps = rng.choice(np.arange(1, len(trunk)), size=min(n_laterals, len(trunk) - 1), replace=False) \
        if len(trunk) > 1 and n_laterals else np.zeros(0, int)
    lateral_ends, lateral_buses = [], []
    for i, t in enumerate(sorted(int(v) for v in taps)):
        side = 1 if i % 2 == 0 else -1
        h0 = heading + side * math.pi / 2 + float(rng.uniform(-0.4, 0.4))
        tb = trunk[t]
        bx, by = next((bx, by) for n, bx, by in buses if n == tb)
        length = float(rng.uniform(0.4, 2.5))
        prev, done_l, k, first = tb, 0.0, 0, True
        members = []
        while done_l < length - 1e-9:
            span = min(float(rng.uniform(0.2, 0.6)), length - done_l)
            bx, by = bx + span * math.cos(h0), by + span * math.sin(h0)
            b = f"L{i}_{k}"
            buses.append((b, bx, by))
            lines.append((f"LL{i}_{k}", prev, b, span, "tap" if first else "lateral"))
            members.append(b)
            prev, done_l, k, first = b, done_l + span, k + 1, False
        lateral_ends.append(prev)
        lateral_buses.append(members)
    xy = {n: (bx, by) for n, bx, by in buses}
    # sectionalizing switches on the trunk: zero-length switch branches in series, about one per
    # ``spacing`` km (2 by default)
    n_sw = max(1, int(round(trunk_km / spacing))) if len(trunk) > 3 else 0
    sw_at = sorted(rng.choice(np.arange(2, len(trunk)), size=min(n_sw, len(trunk) - 2), replace=False).tolist()) \
        if n_sw else []
    switches = []
    for j, t in enumerate(sw_at):  # split trunk bus T<t> into T<t> and T<t>s joined by the switch
        b = trunk[t]
        nb = f"{b}s"
        bx, by = xy[b]
        buses.append((nb, bx, by))
        xy[nb] = (bx, by)
        # every branch leaving b downstream now leaves nb
        lines[:] = [(ln, nb if fr == b else fr, to, km, kind) for ln, fr, to, km, kind in lines]
        switches.append((f"SW{j + 1}", b, nb, j == 0))
    # ties: normally open, from a lateral end to the nearest bus of another lateral
    ties = []
    if len(lateral_buses) >= 2:
        order = rng.permutation(len(lateral_buses))
        for a in order[:n_ties]:
            end = lateral_ends[int(a)]
            ex, ey = xy[end]
            best = min(((math.hypot(xy[b][0] - ex, xy[b][1] - ey), b) for j, mem in enumerate(lateral_buses)
                        if j != int(a) for b in mem), default=None)
            if best is not None and all(t[1] != end for t in ties):
                ties.append((f"TIE{len(ties) + 1}", end, best[1], best[0]))
    # loads
    load_rows, crit = [], []
    for n, _, _ in buses:
        if n == "S" or n.endswith("s"):  # the source and the switches' split buses carry no load
            continue
        kw = float(np.clip(rng.lognormal(math.log(60.0), 0.6), 10.0, 400.0))
        load_rows.append((f"LD_{n}", n, kw, kw * math.tan(math.acos(0.95))))
    n_crit = int(rng.integers(1, 4))
    for j, i in enumerate(rng.choice(len(load_rows), size=min(n_crit, len(load_rows)), replace=False)):
        crit.append((load_rows[int(i)][0], _FACILITIES[j % len(_FACILITIES)]))
    # protection
    prot = [("BRK", lines[0][0], "breaker", "true")]
    trunk_lines = [ln for ln in lines if ln[4] == "trunk"]
    if len(trunk_lines) >= 3:
        prot.append(("REC1", trunk_lines[len(trunk_lines) // 3][0], "recloser", "true"))
    for ln in lines:
        if ln[4] == "tap":
            prot.append((f"F_{ln[0]}", ln[0], "fuse", "false"))
    for sname, _, _, remote in switches:
        prot.append((sname, sname, "switch", "true" if remote else "false"))
    for tname, _, _, _ in ties:
        prot.append((tname, tname, "switch", "false"))
    # depots: near the substation and, for long feeders, near the far end
    xs = np.array([p[0] for p in xy.values()])
    ys = np.array([p[1] for p in xy.values()])
    depots = [("D1", float(rng.uniform(-0.5, 0.5)), float(rng.uniform(-0.5, 0.5)))]
    if trunk_km > 5.0:
        fx, fy = xy[trunk[-1]]
        depots.append(("D2", fx + float(rng.uniform(-0.5, 0.5)), fy + float(rng.uniform(-0.5, 0.5))))
    across = float(max(xs.max() - xs.min(), ys.max() - ys.min(), 1.0))
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)

    def write(regs: list[tuple[str, str, str, float, str]]) -> None:
        """Write the folder with regulators ``(name, from bus, to bus, tap, trunk span)``: each sits
        at the head of its span, from the span's upstream bus to a bus of its own at the same place."""
        span_from = {r[4]: r[2] for r in regs}  # the span now leaves the regulator's output bus
        all_buses = buses + [(to_, *xy[fr_]) for _, fr_, to_, _, _ in regs]
        all_lines = [(ln, span_from.get(ln, fr), to, km, kind) for ln, fr, to, km, kind in lines]
        (folder / "buses.csv").write_text("bus,x,y,base_kv_ll,n_phases,is_source\n" + "".join(
            f"{n},{bx - xs.min():.4f},{by - ys.min():.4f},{kv},3,{'true' if n == 'S' else 'false'}\n" for n, bx, by in all_buses))
        imp = {"trunk": (0.31, 0.41), "tap": (0.63, 0.45), "lateral": (0.63, 0.45)}
        line_rows = [f"{ln},{fr},{to},3,{km:.4f},km,,false,false,{imp[kind][0]},{imp[kind][1]}\n"
                     for ln, fr, to, km, kind in all_lines]
        line_rows += [f"{s},{a},{b},3,0,none,,true,false,,\n" for s, a, b, _ in switches]
        line_rows += [f"{t},{a},{b},3,{km:.4f},km,,true,true,,\n" for t, a, b, km in ties]
        (folder / "lines.csv").write_text("name,from_bus,to_bus,phases,length,length_unit,linecode,is_switch,normally_open,"
                                          "r1_ohm_per_length_unit,x1_ohm_per_length_unit\n" + "".join(line_rows))
        br = [f"Line.{ln},line,{fr},{to},3,false\n" for ln, fr, to, _, _ in all_lines]
        br += [f"Transformer.{rn},regulator,{fr_},{to_},3,false\n" for rn, fr_, to_, _, _ in regs]
        br += [f"Line.{s},switch,{a},{b},3,false\n" for s, a, b, _ in switches]
        br += [f"Line.{t},switch,{a},{b},3,true\n" for t, a, b, _ in ties]
        (folder / "branches.csv").write_text("element,element_type,from_bus,to_bus,phases,normally_open\n" + "".join(br))
        (folder / "loads.csv").write_text("name,bus,kw,kvar\n" + "".join(f"{n},{b},{kw:.1f},{kvar:.1f}\n"
                                                                         for n, b, kw, kvar in load_rows))
        (folder / "critical_loads.csv").write_text("load,facility\n" + "".join(f"{n},{f}\n" for n, f in crit))
        (folder / "protection.csv").write_text("device,branch,kind,remote\n" + "".join(
            f"{d},{b},{k},{r}\n" for d, b, k, r in prot))
        (folder / "depots.csv").write_text("name,x_km,y_km\n" + "".join(
            f"{n},{dx - xs.min():.4f},{dy - ys.min():.4f}\n" for n, dx, dy in depots))
        (folder / "settings.csv").write_text(f"key,value\nname,{name}\nterritory_across_km,{across:.3f}\n")
        for stale in ("transformers.csv", "regulators.csv"):
            (folder / stale).unlink(missing_ok=True)
        if regs:
            (folder / "transformers.csv").write_text(
                "name,is_regulator,bus1,bus2,kv1,kv2,kva1,pct_r1,pct_r2,xhl_pct\n" + "".join(
                    f"{rn},true,{fr_},{to_},{kv},{kv},10000,0.0005,0.0005,0.01\n" for rn, fr_, to_, _, _ in regs))
            (folder / "regulators.csv").write_text("name,transformer,published_tap_pu\n" + "".join(
                f"c{rn},{rn},{tap:.5f}\n" for rn, _, _, tap, _ in regs))

    regs: list = []
    write(regs)
    if regulators:
        regs = _place_regulators(folder, write, trunk, lines)
    return folder


def _place_regulators(folder: Path, write, trunk: list[str], lines: list) -> list:
    """Regulators down the trunk by :data:`REGULATOR_RULE`: solve the intact feeder, put one on
    the first trunk span below the last regulator whose far bus falls below the trigger, repeat.
    Returns ``(name, from bus, to bus, tap, span)`` rows (the folder is rewritten with them)."""
    rule = REGULATOR_RULE
    span_of = {to: (ln, fr) for ln, fr, to, _, kind in lines if kind == "trunk"}
    regs: list = []
    start = 1
    while len(regs) < rule["max_count"]:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FeederWarning)
            f = load_folder(folder)
        v = lindistflow(f).v_pu
        low = next((k for k in range(start, len(trunk)) if v[f.bus_index[trunk[k]]] < rule["trigger_pu"]), None)
        if low is None:
            break
        ln, fr = span_of[trunk[low]]
        v_in = float(v[f.bus_index[fr]])
        steps = math.ceil((rule["set_pu"] / v_in - 1.0) / rule["tap_step"] - 1e-9)
        tap = min(1.0 + max(steps, 1) * rule["tap_step"], rule["max_tap"])
        regs.append((f"REG{len(regs) + 1}", fr, f"REG{len(regs) + 1}", tap, ln))
        write(regs)
        start = low + 1
    return regs
