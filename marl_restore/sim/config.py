"""Simulator configuration: crews, work rules, replanning and safety limits."""

from __future__ import annotations

from dataclasses import dataclass, field

from ..grid.components import CLASS_NAMES
from ..grid.powerflow import PowerFlowLimits

__all__ = ["SimConfig"]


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
    shift_h: float = 12.0
    rest_h: float = 12.0
    break_every_h: float = 6.0
    break_h: float = 0.5
    shift_offsets_h: tuple[float, ...] = ()
    n_switching_crews: int = 0
    switch_op_h: float = 0.25
    replan_on_tickets: bool = True
    horizon_h: float = 168.0
    limits: PowerFlowLimits = field(default_factory=PowerFlowLimits)
    illegal_action: str = "raise"

    def validate(self) -> "SimConfig":
        def bad(name, why):
            raise ValueError(f"SimConfig.{name} = {getattr(self, name)!r}: {why}")

        if not isinstance(self.n_crews, int) or self.n_crews < 1:
            bad("n_crews", "must be an integer >= 1")
        for name in ("crew_speed_kmph", "shift_h", "rest_h", "break_every_h", "horizon_h", "switch_op_h"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not v > 0:
                bad(name, "must be a positive number")
        if not self.break_h >= 0:
            bad("break_h", "must be >= 0")
        if self.shift_offsets_h and len(self.shift_offsets_h) != self.n_crews:
            bad("shift_offsets_h", f"needs one entry per crew ({self.n_crews}) or none")
        if any(o < 0 for o in self.shift_offsets_h):
            bad("shift_offsets_h", "offsets must be >= 0")
        if not 0 <= self.n_switching_crews < self.n_crews:
            bad("n_switching_crews", "must be in [0, n_crews); at least one crew must repair")
        if self.illegal_action not in ("raise", "hold"):
            bad("illegal_action", "must be 'raise' or 'hold'")
        self.limits.validate()
        return self

    @property
    def repair_classes(self) -> tuple[str, ...]:
        return CLASS_NAMES
