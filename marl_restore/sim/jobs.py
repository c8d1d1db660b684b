"""Who works on what: repairs (several crews, paused and taken over), tree clearing, and one-crew claims.

A repair keeps its remaining work in *single-crew hours*. One crew on site works at rate 1, two at
``1 / join_factor`` (0.6x the time for two crews: parameters.md section 9). When a crew joins or
leaves, the remaining work is brought up to date and the job's completion is rescheduled (its
version changes, so the old completion event is dropped). A job whose last crew leaves at its
shift end is paused with its remaining work kept; the next crew to take it resumes it.
"""

from __future__ import annotations

import numpy as np

__all__ = ["WorkLedger"]


class WorkLedger:
    """Claims and work of one episode.

    Args:
        n_components, n_switches, n_fuses, n_sections, n_roads: sizes of the action layout.
        join_factor: two crews take this share of one crew's time.
    """

    def __init__(self, n_components: int, n_switches: int, n_fuses: int, n_sections: int, n_roads: int,
                 join_factor: float):
        self.join_factor = float(join_factor)
        n = n_components
        self.repair_left_h = np.full(n, np.nan)  # remaining single-crew hours (nan: not started)
        self.repair_crews: list[list[int]] = [[] for _ in range(n)]  # on site, working
        self.repair_claims: list[list[int]] = [[] for _ in range(n)]  # on their way or on site
        self.repair_since_h = np.zeros(n)
        self.repair_version = np.zeros(n, np.int64)
        self.clear_left_h = np.zeros(n)  # remaining tree clearing (0: none or done)
        self.clear_claim = np.full(n, -1, np.int64)
        self.single = {"switch": np.full(n_switches, -1, np.int64), "refuse": np.full(n_fuses, -1, np.int64),
                       "patrol": np.full(n_sections, -1, np.int64), "clear_road": np.full(n_roads, -1, np.int64)}

    # ------------------------------------------------------------------ repairs
    def rate(self, n_crews: int) -> float:
        """Single-crew hours of work done per hour by ``n_crews`` crews on site."""
        return 0.0 if n_crews <= 0 else (1.0 if n_crews == 1 else 1.0 / self.join_factor)

    def claimed_by_other(self, c: int, k: int) -> bool:
        return any(j != k for j in self.repair_claims[c])

    def _bring_up_to_date(self, c: int, t_h: float) -> None:
        if self.repair_crews[c]:
            self.repair_left_h[c] = max(0.0, self.repair_left_h[c]
                                        - self.rate(len(self.repair_crews[c])) * (t_h - self.repair_since_h[c]))
        self.repair_since_h[c] = t_h

    def start_repair(self, c: int, k: int, t_h: float, true_h: float) -> float:
        """Crew ``k`` starts (or joins, or resumes) repair ``c`` at ``t_h``; returns the completion time."""
        if np.isnan(self.repair_left_h[c]):
            self.repair_left_h[c] = float(true_h)  # the true duration is known once a crew is on site
        self._bring_up_to_date(c, t_h)
        self.repair_crews[c].append(k)
        self.repair_version[c] += 1
        return self.end_time(c, t_h)

    def leave_repair(self, c: int, k: int, t_h: float) -> float | None:
        """Crew ``k`` stops working on ``c``; the completion time with the crews left, or None (paused)."""
        self._bring_up_to_date(c, t_h)
        self.repair_crews[c].remove(k)
        self.release_repair(c, k)
        self.repair_version[c] += 1
        return self.end_time(c, t_h) if self.repair_crews[c] else None

    def end_time(self, c: int, t_h: float) -> float:
        return t_h + self.repair_left_h[c] / self.rate(len(self.repair_crews[c]))

    def claim_repair(self, c: int, k: int) -> None:
        self.repair_claims[c].append(k)

    def release_repair(self, c: int, k: int) -> None:
        if k in self.repair_claims[c]:
            self.repair_claims[c].remove(k)

    def finish_repair(self, c: int) -> tuple[list[int], list[int]]:
        """The repair is done: its crews on site and those still on their way (both now free) are
        returned, and every claim dropped."""
        crews = list(self.repair_crews[c])
        coming = [k for k in self.repair_claims[c] if k not in crews]
        self.repair_crews[c].clear()
        self.repair_claims[c].clear()
        self.repair_left_h[c] = 0.0
        self.repair_version[c] += 1
        return crews, coming

    def started(self, c: int) -> bool:
        """The repair's true duration is known (a crew has been on site)."""
        return not np.isnan(self.repair_left_h[c])

    # ------------------------------------------------------------------ one-crew claims
    def claim(self, kind: str, i: int, k: int) -> None:
        if kind == "repair":
            self.claim_repair(i, k)
        elif kind == "clear":
            self.clear_claim[i] = k
        else:
            self.single[kind][i] = k

    def release(self, kind: str, i: int, k: int) -> None:
        if kind == "repair":
            self.release_repair(i, k)
        elif kind == "clear":
            if self.clear_claim[i] == k:
                self.clear_claim[i] = -1
        elif self.single[kind][i] == k:
            self.single[kind][i] = -1

    def free(self, kind: str) -> np.ndarray:
        """Per target of a one-crew kind: nobody has claimed it."""
        return self.single[kind] < 0
