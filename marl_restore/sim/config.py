"""Simulator configuration: the crew fleet, work rules, operations rules and safety limits.

Two presets (:meth:`SimConfig.preset`):

* ``"v2"`` (the default): utility operations. Staggered 16 h on / 8 h off rotations (parameters.md
  section 7), job handover at shift end, crew types (line, tree, assessor) with their skills and
  speeds, up to two crews on one job (0.6x the time, parameters.md section 9), patrols,
  re-energization that reveals downstream faults, blown fuses that stay open until re-fused,
  and switching rules that never drop served load and allow energizing up to a blown fuse.
* ``"paper"``: the paper's setting (and the library's 0.2 rules): 12 h shifts for every crew from
  t=0, every crew a line crew, travel plus the repair estimate must fit the remaining shift,
  stateless protection, no patrols, closing refused into any newly reached known fault, opening
  always allowed, and no phase check (0.2 served a bus fed through fewer phases than it has).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace

from ..grid.powerflow import PowerFlowLimits
from ..hazards.scenario import DEFAULT_HORIZON_H

__all__ = ["SimConfig", "MAX_CREWS", "MAX_HORIZON_H", "CREW_TYPES", "CrewType", "PRESETS", "default_fleet",
           "parse_fleet"]

#: bounds on sizes derived from configuration (they keep memory and time bounded)
MAX_CREWS = 1000
MAX_HORIZON_H = 8760.0
PRESETS = ("v2", "paper")


@dataclass(frozen=True)
class CrewType:
    """What one kind of crew does, and how fast it drives.

    Attributes:
        repair: rebuilds damaged components (poles, spans, transformers, switches, ...).
        clear: cuts trees off spans before the rebuild, and reopens tree-blocked roads.
        patrol: drives a section to find its damage.
        switch: operates manual switches on site (any crew can operate a SCADA switch).
        refuse: replaces a blown fuse.
        speed_factor: times ``SimConfig.crew_speed_kmph``.
    """

    repair: bool
    clear: bool
    patrol: bool
    switch: bool
    refuse: bool
    speed_factor: float


#: parameters.md section 9 (Duke Energy's roles): climbing line crews with large trucks rebuild; tree
#: crews clear (their chippers and bucket trucks are slower on the road, A); damage assessors and
#: troubleshooters patrol, switch and re-fuse in pickups (faster, A) but do not rebuild
CREW_TYPES: dict[str, CrewType] = {
    "line": CrewType(repair=True, clear=False, patrol=True, switch=True, refuse=True, speed_factor=1.0),
    "tree": CrewType(repair=False, clear=True, patrol=False, switch=False, refuse=False, speed_factor=0.9),
    "assess": CrewType(repair=False, clear=False, patrol=True, switch=True, refuse=True, speed_factor=1.25),
}


def default_fleet(n_crews: int) -> tuple[tuple[str, int], ...]:
    """The default mix for ``n_crews``: one tree crew and one assessor per six crews, the rest line
    crews (a fleet without a tree crew has its line crews clear their own trees)."""
    extra = n_crews // 6
    return tuple((t, c) for t, c in (("line", n_crews - 2 * extra), ("tree", extra), ("assess", extra)) if c)


def parse_fleet(text: str) -> tuple[tuple[str, int], ...]:
    """``"line=4,tree=1,assess=1"`` -> ``(("line", 4), ("tree", 1), ("assess", 1))``."""
    out = []
    for part in str(text).split(","):
        name, _, count = part.strip().partition("=")
        name = name.strip()
        if name not in CREW_TYPES or not count.strip().isdigit() or int(count) < 1:
            raise ValueError(f"--fleet {text!r}: expected type=count pairs with types {', '.join(CREW_TYPES)}, "
                             "e.g. line=4,tree=1,assess=1")
        out.append((name, int(count)))
    if len({n for n, _ in out}) != len(out):
        raise ValueError(f"--fleet {text!r}: a crew type is listed twice")
    return tuple(out)


@dataclass(frozen=True)
class SimConfig:
    """Configuration of the restoration simulator (validated by :meth:`validate`).

    Attributes:
        n_crews: number of crews (agents) K, mutual-aid crews included.
        fleet: ``(type, count)`` of the crews there from the start, in agent order (empty: the
            mix of ``crew_mix`` for the local crews); types in :data:`CREW_TYPES`.
        crew_mix: with an empty ``fleet``: ``"default"`` (:func:`default_fleet`) or ``"line"``
            (every crew a line crew, the paper's fleet).
        mutual_aid: ``(arrival_h, type, count)`` of crews arriving later (agents after the local
            ones); before arriving a crew is never due and its mask allows only HOLD.
        crew_speed_kmph: open-road speed of a line crew's trucks (parameters.md section 5: 40 km/h
            post-storm); each type drives at its ``speed_factor`` of it.
        shift_h: length of a shift (parameters.md section 7: 16 h; the paper: 12 h).
        rest_h: rest between shifts (8 h for 16-h shifts; the paper 12 h).
        shift_starts_h: start of the first shift of each rotation group (crew ``k`` of the local
            crews is in group ``k % len``); empty: every crew starts at t=0. Mutual-aid crews start
            when they arrive.
        break_every_h: a crew must take a break once it has worked this long since its shift
            start or its last break; it takes it at its next decision point.
        break_h: length of the mandatory break.
        shift_offsets_h: per-crew start of the first shift (overrides ``shift_starts_h``).
        n_switching_crews: ``paper`` only: the last crews of the fleet only operate switches.
        switch_op_h: time to operate a manual switch on site.
        remote_op_h: time for a SCADA (remote) switch operation, from any crew, with no travel.
        refuse_h: time to replace a blown fuse on site (parameters.md section 9: 0.5 h, A).
        patrol_speed_kmph: speed of a patrol along a section's lines (parameters.md section 9: 10-15).
        join_factor: two crews on one job take this share of one crew's time (parameters.md section 9).
        max_crews_per_job: crews that may work one repair at once.
        job_rule: ``"handover"``: a job may start when the crew can reach it and work at least
            ``min_work_h`` before its shift ends; at the shift end the job pauses with its remaining
            time kept and any on-shift crew may take it over. ``"fit"`` (paper): travel plus the
            repair estimate must fit the remaining shift, and a crew finishes the job in hand.
        min_work_h: see ``job_rule``.
        fuse_latch: a fuse that blows stays open until a crew re-fuses it (else protection is
            stateless: a section comes back by itself once its fault is repaired or isolated).
        switch_rules: ``"v2"``: opening a switch must not drop served load, closing must not trip
            anything that is lit (energizing up to a blown fuse is allowed); ``"paper"``: opening is
            always allowed, closing is refused when a newly reached section holds a known fault.
        limit_rule: how the switching and re-fusing rules use the LinDistFlow ``limits``.
            ``"no-worse"``: an operation that adds supply must leave the energized part within the
            limits, or, when that part is already outside them (a lightly loaded part behind a
            fixed-tap regulator above ``v_max_pu``), make no violation worse (over-voltage,
            under-voltage and overload excess each no larger) and add none. ``"strict"`` (0.7 and
            earlier, the paper): the result must be within the limits, so no closing is possible
            while the lit part is outside them, even one that brings it back.
        reveal_on_energize: re-energizing a section with an unknown fault trips its protection
            again, which reports the fault at once.
        patrols: crews may patrol a dark section to find its damage.
        tree_work: spans with a tree on them need a tree crew before the rebuild; tree crews reopen
            tree-blocked roads.
        replan_on_tickets: en-route crews become due again when new tickets arrive (may divert).
        horizon_h: the episode truncates here (default 7 days).
        limits: LinDistFlow voltage/loading limits used by the switching rules.
        illegal_action: ``"raise"`` a ValueError on a masked action, or ``"hold"``: treat it as
            HOLD and count a violation.
    """

    n_crews: int = 3
    fleet: tuple[tuple[str, int], ...] = ()
    crew_mix: str = "default"
    mutual_aid: tuple[tuple[float, str, int], ...] = ()
    crew_speed_kmph: float = 40.0
    shift_h: float = 16.0
    rest_h: float = 8.0
    shift_starts_h: tuple[float, ...] = (0.0, 8.0, 16.0)
    break_every_h: float = 6.0
    break_h: float = 0.5
    shift_offsets_h: tuple[float, ...] = ()
    n_switching_crews: int = 0
    switch_op_h: float = 0.25
    remote_op_h: float = 5.0 / 60.0
    refuse_h: float = 0.5
    patrol_speed_kmph: float = 12.0
    join_factor: float = 0.6
    max_crews_per_job: int = 2
    job_rule: str = "handover"
    min_work_h: float = 1.0
    fuse_latch: bool = True
    switch_rules: str = "v2"
    limit_rule: str = "no-worse"
    reveal_on_energize: bool = True
    patrols: bool = True
    tree_work: bool = True
    replan_on_tickets: bool = True
    horizon_h: float = DEFAULT_HORIZON_H
    limits: PowerFlowLimits = field(default_factory=PowerFlowLimits)
    illegal_action: str = "raise"

    @classmethod
    def preset(cls, name: str, **overrides) -> "SimConfig":
        """``SimConfig.preset("v2")`` (the default rules) or ``SimConfig.preset("paper")``; keyword
        arguments override fields."""
        if name not in PRESETS:
            raise ValueError(f"SimConfig.preset({name!r}): choose one of {', '.join(PRESETS)}")
        base = cls()
        if name == "paper":
            base = replace(base, crew_mix="line", shift_h=12.0, rest_h=12.0, shift_starts_h=(), job_rule="fit",
                           max_crews_per_job=1, fuse_latch=False, switch_rules="paper", limit_rule="strict",
                           reveal_on_energize=False,
                           patrols=False, tree_work=False,
                           limits=replace(base.limits, phase_check=False))  # 0.2 had no phase check
        return replace(base, **overrides)

    @property
    def name(self) -> str:
        """``"paper"`` when every rule is the paper's, else ``"v2"`` (with possible overrides)."""
        return "paper" if (self.switch_rules, self.job_rule) == ("paper", "fit") else "v2"

    def crew_types(self) -> tuple[str, ...]:
        """The type of every agent, local crews first, then mutual aid in arrival order."""
        local = self.n_crews - sum(c for _, _, c in self.mutual_aid)
        fleet = self.fleet or (default_fleet(local) if self.crew_mix == "default" else (("line", local),))
        types = [t for t, c in fleet for _ in range(c)]
        for _, t, c in sorted(self.mutual_aid, key=lambda x: x[0]):
            types.extend([t] * c)
        return tuple(types)

    def arrival_h(self) -> tuple[float, ...]:
        """When each agent is first available (0 for local crews)."""
        local = self.n_crews - sum(c for _, _, c in self.mutual_aid)
        out = [0.0] * local
        for h, _, c in sorted(self.mutual_aid, key=lambda x: x[0]):
            out.extend([float(h)] * c)
        return tuple(out)

    def first_shift_h(self) -> tuple[float, ...]:
        """Start of each agent's first shift (rotation groups for local crews, arrival for mutual aid)."""
        if self.shift_offsets_h:
            return tuple(float(o) for o in self.shift_offsets_h)
        arrival = self.arrival_h()
        local = self.n_crews - sum(c for _, _, c in self.mutual_aid)
        starts = self.shift_starts_h or (0.0,)
        return tuple(float(starts[k % len(starts)]) if k < local else arrival[k] for k in range(self.n_crews))

    def validate(self) -> "SimConfig":
        def bad(name, why):
            raise ValueError(f"SimConfig.{name} = {getattr(self, name)!r}: {why}")

        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        def integer(v) -> bool:
            return isinstance(v, int) and not isinstance(v, bool)

        if not integer(self.n_crews) or self.n_crews < 1:
            bad("n_crews", "must be an integer >= 1")
        if self.n_crews > MAX_CREWS:
            bad("n_crews", f"must be at most {MAX_CREWS}")
        for name in ("crew_speed_kmph", "shift_h", "rest_h", "break_every_h", "horizon_h", "switch_op_h",
                     "remote_op_h", "refuse_h", "patrol_speed_kmph", "min_work_h"):
            v = getattr(self, name)
            if not number(v) or not v > 0:
                bad(name, "must be a positive finite number")
        if self.horizon_h > MAX_HORIZON_H:
            bad("horizon_h", f"must be at most {MAX_HORIZON_H:g} h (a year)")
        if not number(self.break_h) or not self.break_h >= 0:
            bad("break_h", "must be a finite number >= 0")
        if not number(self.join_factor) or not 0.5 <= self.join_factor <= 1.0:
            bad("join_factor", "must be in [0.5, 1] (two crews can at best halve a job)")
        if not integer(self.max_crews_per_job) or not 1 <= self.max_crews_per_job <= 2:
            bad("max_crews_per_job", "must be 1 or 2")
        for name in ("shift_offsets_h", "shift_starts_h", "fleet", "mutual_aid"):
            if not isinstance(getattr(self, name), tuple):
                bad(name, "must be a tuple")
        for name in ("replan_on_tickets", "fuse_latch", "reveal_on_energize", "patrols", "tree_work"):
            if not isinstance(getattr(self, name), bool):
                bad(name, "must be True or False")
        if self.shift_offsets_h and len(self.shift_offsets_h) != self.n_crews:
            bad("shift_offsets_h", f"needs one entry per crew ({self.n_crews}) or none")
        for name in ("shift_offsets_h", "shift_starts_h"):
            if any(not number(o) or o < 0 for o in getattr(self, name)):
                bad(name, "must hold finite numbers >= 0")
        for t, c in self.fleet:
            if t not in CREW_TYPES or not integer(c) or c < 0:
                bad("fleet", f"needs (type, count) pairs with types in {', '.join(CREW_TYPES)}")
        for item in self.mutual_aid:
            if len(item) != 3 or not number(item[0]) or item[0] < 0 or item[1] not in CREW_TYPES \
                    or not integer(item[2]) or item[2] < 1:
                bad("mutual_aid", "needs (arrival_h >= 0, type, count >= 1) triples")
        local = self.n_crews - sum(c for _, _, c in self.mutual_aid)
        if local < 1:
            bad("mutual_aid", f"leaves {local} local crews of n_crews = {self.n_crews}; at least one crew starts at t=0")
        if self.fleet and sum(c for _, c in self.fleet) != local:
            bad("fleet", f"counts sum to {sum(c for _, c in self.fleet)}, but n_crews = {self.n_crews} "
                         f"minus the mutual aid leaves {local} local crews")
        if not integer(self.n_switching_crews) or not 0 <= self.n_switching_crews < self.n_crews:
            bad("n_switching_crews", "must be in [0, n_crews); at least one crew must repair")
        if not any(CREW_TYPES[t].repair for t in self.crew_types()):
            bad("fleet", "needs at least one line crew (only line crews rebuild)")
        if self.crew_mix not in ("default", "line"):
            bad("crew_mix", "must be 'default' or 'line'")
        if self.job_rule not in ("handover", "fit"):
            bad("job_rule", "must be 'handover' or 'fit'")
        if self.switch_rules not in ("v2", "paper"):
            bad("switch_rules", "must be 'v2' or 'paper'")
        if self.limit_rule not in ("no-worse", "strict"):
            bad("limit_rule", "must be 'no-worse' or 'strict'")
        if self.illegal_action not in ("raise", "hold"):
            bad("illegal_action", "must be 'raise' or 'hold'")
        if not isinstance(self.limits, PowerFlowLimits):
            bad("limits", "must be a PowerFlowLimits")
        self.limits.validate()
        return self


# the field names, for error messages that list them
SIM_FIELDS = tuple(f.name for f in fields(SimConfig))
