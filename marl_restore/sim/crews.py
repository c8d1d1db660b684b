"""Crew statuses, the action layout and trips along road paths."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["CrewStatus", "TaskKind", "ActionLayout", "Trip"]


class CrewStatus(IntEnum):
    IDLE = 0
    TRAVEL = 1  # driving to a repair or a switch
    REPAIR = 2
    SWITCHING = 3
    BREAK = 4
    OFF = 5  # resting between shifts
    RETURNING = 6  # driving to the home depot


class TaskKind(IntEnum):
    NONE = 0
    REPAIR = 1
    SWITCH = 2
    RETURN = 3


@dataclass(frozen=True)
class ActionLayout:
    """The fixed action index layout of a feeder.

    ``[0, n_components)``: repair component ``c``; ``[n_components, n_components + n_switches)``:
    operate switch ``s`` (toggle); then ``HOLD`` and ``RETURN``.
    """

    n_components: int
    n_switches: int

    @property
    def n_actions(self) -> int:
        return self.n_components + self.n_switches + 2

    @property
    def hold(self) -> int:
        return self.n_components + self.n_switches

    @property
    def ret(self) -> int:
        return self.hold + 1

    def switch_action(self, s: int) -> int:
        return self.n_components + s

    def decode(self, a: int) -> tuple[TaskKind | str, int]:
        """``("repair", c)``, ``("switch", s)``, ``("hold", -1)`` or ``("return", -1)``."""
        a = int(a)
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {a} is outside [0, {self.n_actions})")
        if a < self.n_components:
            return "repair", a
        if a < self.hold:
            return "switch", a - self.n_components
        return ("hold", -1) if a == self.hold else ("return", -1)


@dataclass
class Trip:
    """A drive along a road path, for positions and re-routing mid-way.

    Effective km (locals weighted by the speed factor) set the time; real km are what is driven.
    ``pre_*``: the off-road leg (or the rest of a segment) before the first path node;
    ``post_*``: the off-road leg from the last node to the asset.
    """

    kind: TaskKind
    target: int
    target_node: int
    t_depart_h: float
    nodes: list[int]
    eff_cum_km: np.ndarray
    real_cum_km: np.ndarray
    segments: list[int]
    pre_eff_km: float
    post_km: float
    speed_eff_kmph: float  # effective km per hour = v / rho at departure

    @property
    def total_eff_km(self) -> float:
        return self.pre_eff_km + float(self.eff_cum_km[-1]) + self.post_km

    @property
    def total_real_km(self) -> float:
        return self.pre_eff_km + float(self.real_cum_km[-1]) + self.post_km

    @property
    def duration_h(self) -> float:
        return self.total_eff_km / self.speed_eff_kmph

    def position(self, t_h: float) -> tuple[int, float, float, int]:
        """Where the crew is at ``t_h``: ``(next_node, eff_km_to_it, real_km_driven, path_index)``.

        On the final off-road leg the next node is the target node with distance 0 (the crew
        would finish the leg, so the caller treats it as arrived at the last node).
        """
        s = (t_h - self.t_depart_h) * self.speed_eff_kmph
        if s <= self.pre_eff_km:
            return self.nodes[0], self.pre_eff_km - s, max(s, 0.0), 0
        s_path = s - self.pre_eff_km
        j = int(np.searchsorted(self.eff_cum_km, s_path - 1e-12, side="left"))
        if j >= len(self.nodes):
            return self.nodes[-1], 0.0, self.total_real_km, len(self.nodes) - 1
        rem = float(self.eff_cum_km[j] - s_path)
        # real km: pro-rata on the current segment
        if j == 0:
            real = self.pre_eff_km
        else:
            seg_eff = self.eff_cum_km[j] - self.eff_cum_km[j - 1]
            seg_real = self.real_cum_km[j] - self.real_cum_km[j - 1]
            frac = 1.0 - rem / seg_eff if seg_eff > 0 else 1.0
            real = self.pre_eff_km + float(self.real_cum_km[j - 1] + frac * seg_real)
        return self.nodes[j], rem, real, j

    def remaining_segments(self, t_h: float) -> list[int]:
        """Road segments still ahead at ``t_h`` (including the one being driven; none on the final leg)."""
        if (t_h - self.t_depart_h) * self.speed_eff_kmph >= self.pre_eff_km + float(self.eff_cum_km[-1]):
            return []
        _, _, _, j = self.position(t_h)
        return self.segments[max(j - 1, 0):]
