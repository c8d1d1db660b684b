"""Simulator configuration: crews, work rules, replanning and safety limits."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..grid.powerflow import PowerFlowLimits
from ..hazards.scenario import DEFAULT_HORIZON_H, DEFAULT_SHIFT_H

__all__ = ["SimConfig", "MAX_CREWS", "MAX_HORIZON_H"]

#: bounds on sizes derived from configuration (they keep memory and time bounded)
MAX_CREWS = 1000
MAX_HORIZON_H = 8760.0


@dataclass(frozen=True)
class SimConfig:
    """Configuration of the restoration simulator (validated by :meth:`validate`).

    Attributes:
        n_crews: number of crews (agents) K.
        crew_speed_kmph: open-road speed of a crew's trucks (parameters.md section 5: 40 km/h post-storm).
        shift_h: length of a shift (the paper: 12 h; utilities also run 16 h).
        rest_h: rest between shifts (12 h for 12-h shifts; >= 8 h in practice).
        break_every_h: a crew must take a break once it has worked this long since its shift
            start or its last break; it takes it at its next decision point.
        break_h: length of the mandatory break.
        shift_offsets_h: per-crew shift start times (empty: every crew starts at t=0).
        n_switching_crews: the last crews of the fleet only operate switches (no repairs).
        switch_op_h: time to operate a switch on site.
        replan_on_tickets: en-route crews become due again when new tickets arrive (may divert).
        horizon_h: the episode truncates here (default 7 days).
        limits: LinDistFlow voltage/loading limits used by the switching rules.
        illegal_action: ``"raise"`` a ValueError on a masked action, or ``"hold"``: treat it as
            HOLD and count a violation.
    """

    n_crews: int = 3
    crew_speed_kmph: float = 40.0
    shift_h: float = DEFAULT_SHIFT_H
    rest_h: float = 12.0
    break_every_h: float = 6.0
    break_h: float = 0.5
    shift_offsets_h: tuple[float, ...] = ()
    n_switching_crews: int = 0
    switch_op_h: float = 0.25
    replan_on_tickets: bool = True
    horizon_h: float = DEFAULT_HORIZON_H
    limits: PowerFlowLimits = field(default_factory=PowerFlowLimits)
    illegal_action: str = "raise"

    def validate(self) -> "SimConfig":
        def bad(name, why):
            raise ValueError(f"SimConfig.{name} = {getattr(self, name)!r}: {why}")

        def number(v) -> bool:
            return isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)

        if not isinstance(self.n_crews, int) or isinstance(self.n_crews, bool) or self.n_crews < 1:
            bad("n_crews", "must be an integer >= 1")
        if self.n_crews > MAX_CREWS:
            bad("n_crews", f"must be at most {MAX_CREWS}")
        for name in ("crew_speed_kmph", "shift_h", "rest_h", "break_every_h", "horizon_h", "switch_op_h"):
            v = getattr(self, name)
            if not number(v) or not v > 0:
                bad(name, "must be a positive finite number")
        if self.horizon_h > MAX_HORIZON_H:
            bad("horizon_h", f"must be at most {MAX_HORIZON_H:g} h (a year)")
        if not number(self.break_h) or not self.break_h >= 0:
            bad("break_h", "must be a finite number >= 0")
        if not isinstance(self.shift_offsets_h, tuple):
            bad("shift_offsets_h", "must be a tuple of hours")
        if not isinstance(self.replan_on_tickets, bool):
            bad("replan_on_tickets", "must be True or False")
        if self.shift_offsets_h and len(self.shift_offsets_h) != self.n_crews:
            bad("shift_offsets_h", f"needs one entry per crew ({self.n_crews}) or none")
        if any(not number(o) or o < 0 for o in self.shift_offsets_h):
            bad("shift_offsets_h", "offsets must be finite numbers >= 0")
        if not isinstance(self.n_switching_crews, int) or not 0 <= self.n_switching_crews < self.n_crews:
            bad("n_switching_crews", "must be in [0, n_crews); at least one crew must repair")
        if self.illegal_action not in ("raise", "hold"):
            bad("illegal_action", "must be 'raise' or 'hold'")
        if not isinstance(self.limits, PowerFlowLimits):
            bad("limits", "must be a PowerFlowLimits")
        self.limits.validate()
        return self
