"""The event kernel: a heap of ``(t_h, priority, seq, event)`` in the style of SimPy.

The counter ``seq`` breaks ties deterministically (first scheduled, first served) and the
kernel holds no randomness. Events that a crew's later decision makes obsolete (a travel end
after a diversion) are not removed: each carries the crew's task version and is dropped on
pop when the version no longer matches.
"""

from __future__ import annotations

import heapq
import itertools
from dataclasses import dataclass
from enum import IntEnum

__all__ = ["EventKind", "Event", "EventQueue", "PRIORITY"]


class EventKind(IntEnum):
    """Event types; the value is the priority among events at the same time (lower first), except
    where :data:`PRIORITY` says otherwise."""

    ROAD_REOPENED = 0
    ROAD_CLOSED = 1
    REPAIR_END = 2
    SWITCH_END = 3
    TRAVEL_END = 4
    BREAK_END = 5
    SHIFT_START = 6
    SHIFT_END = 7
    BREAK_START = 8
    TICKET = 9
    HORIZON = 10
    WORK_END = 11  # a clearing, patrol or re-fuse finished (ordered after the repairs: PRIORITY)


#: order of events at the same time, lower first (the value of the kind unless listed)
PRIORITY = {EventKind.WORK_END: 2.5}  # after the repairs, before the switch operations


@dataclass(frozen=True)
class Event:
    kind: EventKind
    t_h: float
    crew: int = -1  # -1: not a crew event
    target: int = -1  # component, switch or road segment index
    version: int = 0  # crew task version when scheduled


class EventQueue:
    """Min-heap of events ordered by time, then kind priority, then insertion order."""

    def __init__(self):
        self._heap: list[tuple[float, int, int, Event]] = []
        self._seq = itertools.count()

    def push(self, event: Event) -> None:
        if not event.t_h == event.t_h:  # NaN guard
            raise ValueError(f"event time is NaN: {event}")
        heapq.heappush(self._heap, (event.t_h, PRIORITY.get(event.kind, int(event.kind)), next(self._seq), event))

    def peek_time(self) -> float:
        return self._heap[0][0] if self._heap else float("inf")

    def pop(self) -> Event:
        return heapq.heappop(self._heap)[3]

    def __len__(self) -> int:
        return len(self._heap)

    def __bool__(self) -> bool:
        return bool(self._heap)
