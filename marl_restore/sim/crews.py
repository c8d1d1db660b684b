"""Crew statuses, the action layout and trips along road paths."""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

__all__ = ["CrewStatus", "TaskKind", "ActionLayout", "ACTION_KINDS", "Trip"]


class CrewStatus(IntEnum):
    IDLE = 0
    TRAVEL = 1  # driving to a job
    REPAIR = 2  # rebuilding a component (alone or with a second crew)
    SWITCHING = 3  # operating a switch (on site, or by SCADA)
    BREAK = 4
    OFF = 5  # resting between shifts (or not arrived yet)
    RETURNING = 6  # driving to the home depot
    CLEARING = 7  # a tree crew cutting a tree off a span or a road
    PATROLLING = 8  # driving a section's lines to find its damage
    REFUSING = 9  # replacing a blown fuse


class TaskKind(IntEnum):
    NONE = 0
    REPAIR = 1  # a component: repair (line crews, alone or joining) or clear its tree (tree crews)
    SWITCH = 2
    RETURN = 3
    REFUSE = 4
    PATROL = 5
    CLEAR_ROAD = 6


#: the action kinds of the layout, in order
ACTION_KINDS = ("repair", "switch", "refuse", "patrol", "clear_road", "hold", "return")


@dataclass(frozen=True)
class ActionLayout:
    """The fixed action index layout of a feeder.

    In order: ``repair`` component ``c`` (for a line crew: repair it, or join the crew on it; for a
    tree crew: clear the tree off it), ``switch`` ``s`` (toggle), ``refuse`` fuse ``f``, ``patrol``
    section ``p``, ``clear_road`` segment ``e`` (tree crews), then ``HOLD`` and ``RETURN``. Kinds
    the rules of a run do not use are always masked.
    """

    n_components: int
    n_switches: int
    n_fuses: int = 0
    n_sections: int = 0
    n_roads: int = 0

    @property
    def sizes(self) -> tuple[int, ...]:
        return (self.n_components, self.n_switches, self.n_fuses, self.n_sections, self.n_roads, 1, 1)

    @property
    def offsets(self) -> tuple[int, ...]:
        out, o = [], 0
        for n in self.sizes:
            out.append(o)
            o += n
        return tuple(out)

    def block(self, kind: str) -> slice:
        """The index range of one action kind (``"repair"``, ``"switch"``, ...)."""
        i = ACTION_KINDS.index(kind)
        o = self.offsets[i]
        return slice(o, o + self.sizes[i])

    @property
    def n_actions(self) -> int:
        return sum(self.sizes)

    @property
    def hold(self) -> int:
        return self.offsets[5]

    @property
    def ret(self) -> int:
        return self.hold + 1

    def switch_action(self, s: int) -> int:
        return self.offsets[1] + s

    def action(self, kind: str, i: int = 0) -> int:
        """The index of action ``i`` of ``kind`` (``action("patrol", 3)``)."""
        k = ACTION_KINDS.index(kind)
        if not 0 <= i < self.sizes[k]:
            raise ValueError(f"{kind} {i} is outside [0, {self.sizes[k]})")
        return self.offsets[k] + i

    def decode(self, a: int) -> tuple[str, int]:
        """``(kind, i)``: ``("repair", c)``, ``("switch", s)``, ..., ``("hold", -1)`` or ``("return", -1)``."""
        a = int(a)
        if not 0 <= a < self.n_actions:
            raise ValueError(f"action {a} is outside [0, {self.n_actions})")
        for kind, o, n in zip(ACTION_KINDS, self.offsets, self.sizes):
            if a < o + n:
                return (kind, a - o) if kind not in ("hold", "return") else (kind, -1)
        raise AssertionError("unreachable")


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
