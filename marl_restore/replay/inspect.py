"""Reading recorded episodes: summaries, timelines, one crew's decisions, the state at a time,
metrics rebuilt from the log, and a Gantt chart of crews with the served-load curve.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from ..sim.metrics import critical_t95_min, hourly_integral
from .format import check_header, read_episode

__all__ = ["Replay", "load_replay", "crew_intervals"]

STATUS_COLORS = {"travel": "tab:blue", "repair": "tab:red", "switching": "tab:orange", "break": "tab:olive",
                 "off": "0.85", "idle": "0.6"}


@dataclass
class Replay:
    """A recorded episode.

    Attributes:
        header: feeder, family, scenario seed, config, version, ...
        events: one row per simulator event (``t_h``, ``event``, ``crew``, ...).
        decisions: one row per decision (time, crew, status, action, meaning, ETA, value, ...).
        summary: the live run's episode metrics.
    """

    path: Path
    header: dict
    events: pd.DataFrame
    decisions: pd.DataFrame
    summary: dict

    # ------------------------------------------------------------------ metrics from the log
    def served_curve(self) -> pd.DataFrame:
        """Served kW after each event time (from the ``state`` records)."""
        st = self.events[self.events["event"] == "state"]
        return st[["t_h", "served_kw"]].reset_index(drop=True)

    def rebuild_metrics(self) -> dict:
        """ENS, critical t95 and load-hours out, travel and counts recomputed from the log alone."""
        st = self.events[self.events["event"] == "state"].reset_index(drop=True)
        mult = np.asarray(self.header["load_multiplier"], float)
        cum = np.r_[0.0, np.cumsum(mult)]

        def integral(t0, t1):
            return hourly_integral(mult, cum, t0, t1)

        total = float(self.header["total_kw"])
        t_end = float(self.summary.get("hours", st["t_h"].iloc[-1] if len(st) else 0.0))
        ens = 0.0
        times = list(st["t_h"]) + [t_end]
        for i in range(len(st)):
            ens += (total - float(st["served_kw"].iloc[i])) * integral(times[i], times[i + 1]) / 1000.0
        crit = np.array([list(map(bool, v)) for v in st["critical_served"]]) if len(st) else np.zeros((0, 0), bool)
        durations = []
        for j in range(crit.shape[1] if crit.ndim == 2 else 0):
            col = crit[:, j]
            out = np.flatnonzero(~col)
            if not len(out):
                continue
            t_out = float(st["t_h"].iloc[out[0]])
            back = np.flatnonzero(col[out[0]:])
            t_back = float(st["t_h"].iloc[out[0] + back[0]]) if len(back) else t_end
            durations.append(t_back - t_out)
        t95 = critical_t95_min(durations)
        # critical load-hours out: the critical loads not served in each state record x the time to the next
        crit_out = float(((~crit).sum(axis=1) * np.diff(times)).sum()) if len(st) else 0.0
        travel = float(st["travel_km"].iloc[-1]) if len(st) else 0.0
        n_dec = len(self.decisions)
        replans = int(self.decisions["t_h"].nunique()) if n_dec else 0
        return {"ens_mwh": ens, "crit_t95_min": t95, "crit_out_h": crit_out, "travel_km": travel, "decisions": n_dec,
                "replans": replans, "repairs": int((self.events["event"] == "repair_end").sum())}

    # ------------------------------------------------------------------ views
    def timeline(self, kinds: tuple[str, ...] = ("ticket", "repair_start", "repair_end", "switch_end",
                                                  "road_closed", "road_reopened", "shift_start", "shift_end",
                                                  "reroute", "terminated", "horizon")) -> pd.DataFrame:
        ev = self.events[self.events["event"].isin(kinds)]
        return ev.reset_index(drop=True)

    def agent(self, crew: str) -> pd.DataFrame:
        """One crew's decisions, with the greedy alternative and (learned policies) top-k."""
        d = self.decisions
        return d[d["crew"] == crew].reset_index(drop=True)

    def damage_times(self) -> dict[int, tuple[float, float]]:
        """Per damaged component: ``(t_known_h, t_repaired_h)``, 0 if known from the start, inf if never.

        A component counts as known (repaired) at ``t`` when that time is ``<= t``; :meth:`state_at`
        and the viewer both read the damage from this.
        """
        inf = float("inf")
        known0 = set(int(i) for i in self.header.get("known_at_0", []))
        out = {int(i): [0.0 if int(i) in known0 else inf, inf] for i in self.header.get("damaged", [])}
        ev = self.events[self.events["event"].isin(("ticket", "repair_end"))]
        for kind, c, t in zip(ev["event"], ev["component"] if len(ev) else (), ev["t_h"]):
            row = out.setdefault(int(c), [inf, inf])
            j = 0 if kind == "ticket" else 1
            row[j] = min(row[j], float(t))
        return {c: (tk, tr) for c, (tk, tr) in out.items()}

    def state_at(self, t_h: float) -> dict:
        """Damage known and unknown, crews' last status and the energized share at ``t_h``."""
        names = self.header["component_names"]
        tol = round(t_h, 6) + 1e-9  # records keep times to 1e-6 h (as the viewer does, to the microsecond)
        times = self.damage_times()
        damaged = set(int(i) for i in self.header.get("damaged", []))
        known = {c for c, (tk, _) in times.items() if tk <= tol}
        repaired = {c for c, (_, tr) in times.items() if tr <= tol}
        st = self.served_curve()
        st = st[st["t_h"] <= tol]
        served = float(st["served_kw"].iloc[-1]) if len(st) else float("nan")
        crews = {}
        for crew, rows in crew_intervals(self).items():
            cur = [r for r in rows if r[0] <= t_h]
            crews[crew] = cur[-1][2] if cur else "off"
        return {
            "t_h": t_h,
            "known_unrepaired": sorted(names[i] for i in known - repaired),
            "unknown_unrepaired": sorted(names[i] for i in damaged - known - repaired),
            "repaired": sorted(names[i] for i in repaired),
            "energized_share": served / float(self.header["total_kw"]),
            "crews": crews,
        }

    def plot(self, path: str | Path) -> Path:
        """Gantt chart of crews (travel, repair, break, idle, off) plus the served-load curve."""
        import matplotlib  # lazy: matplotlib is slow to import

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt  # lazy: as above
        from matplotlib.patches import Patch  # lazy: as above

        ivs = crew_intervals(self)
        t_end = float(self.summary.get("hours", 0.0)) or max((r[1] for v in ivs.values() for r in v), default=1.0)
        fig, (ax, ax2) = plt.subplots(2, 1, figsize=(11, 2.0 + 0.32 * len(ivs) + 2.5), sharex=True,
                                      gridspec_kw={"height_ratios": [max(2, len(ivs)) * 0.32 + 0.5, 2.2]})
        for row, (crew, rows) in enumerate(sorted(ivs.items(), key=lambda kv: int(kv[0].split("_")[-1]))):
            for t0, t1, status in rows:
                t1 = min(t1, t_end)
                if t1 > t0:
                    ax.barh(row, t1 - t0, left=t0, color=STATUS_COLORS.get(status, "0.6"), height=0.8)
        ax.set_yticks(range(len(ivs)))
        ax.set_yticklabels(sorted(ivs, key=lambda c: int(c.split("_")[-1])))
        ax.invert_yaxis()
        ax.legend(handles=[Patch(color=c, label=s) for s, c in STATUS_COLORS.items()], ncol=6, fontsize=8,
                  loc="upper center", bbox_to_anchor=(0.5, 1.25))
        curve = self.served_curve()
        if len(curve):
            ax2.step(np.r_[curve["t_h"], t_end], np.r_[curve["served_kw"], curve["served_kw"].iloc[-1]] / 1000.0,
                     where="post", color="tab:green")
        ax2.axhline(float(self.header["total_kw"]) / 1000.0, color="k", lw=0.8, ls="--")
        ax2.set_ylabel("served (MW)")
        ax2.set_xlabel("time (h)")
        h = self.header
        fig.suptitle(f"{h['feeder']} · {h['family']} · seed {h['scenario_seed']} · {h.get('label', '')}", y=0.995)
        fig.tight_layout()
        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path, dpi=120)
        plt.close(fig)
        return path


def crew_intervals(rep: Replay) -> dict[str, list[tuple[float, float, str]]]:
    """Per crew, ``(t_start, t_end, status)`` intervals rebuilt from events and decisions."""
    n = int(rep.header.get("n_crews", 0))
    crews = [f"crew_{k}" for k in range(n)]
    cur = {c: (0.0, "off") for c in crews}
    out = {c: [] for c in crews}

    def switch(c, t, status):
        t0, s0 = cur[c]
        if status == s0:
            return
        if t > t0:
            out[c].append((t0, t, s0))
        cur[c] = (t, status)

    recs = []
    for _, e in rep.events.iterrows():
        if e.get("crew") is not None and not (isinstance(e.get("crew"), float) and np.isnan(e.get("crew"))):
            recs.append((float(e["t_h"]), 0, f"crew_{int(e['crew'])}", str(e["event"]), e))
    for _, d in rep.decisions.iterrows():
        recs.append((float(d["t_h"]), 1, str(d["crew"]), "decision", d))
    recs.sort(key=lambda r: (r[0], r[1]))
    trans = {"shift_start": "idle", "shift_end": "off", "break_start": "break", "break_end": "idle",
             "repair_start": "repair", "repair_end": "idle", "switch_end": "idle", "switch_start": "switching"}
    for t, _, c, kind, r in recs:
        if c not in cur:
            continue
        if kind in trans:
            switch(c, t, trans[kind])
        elif kind == "travel_end":
            switch(c, t, "switching" if r.get("task") == "switch" else "idle")
        elif kind == "reroute" and not bool(r.get("reachable", True)):
            switch(c, t, "idle")
        elif kind == "decision" and r.get("kind") in ("repair", "switch", "return"):
            switch(c, t, "travel")
    t_end = float(rep.summary.get("hours", 0.0))
    for c in crews:
        t0, s0 = cur[c]
        out[c].append((t0, max(t_end, t0), s0))
    return out


def load_replay(path: str | Path) -> Replay:
    """Load a recorded episode (raises ``ReplayFormatError`` naming the bad line)."""
    header, records, summary = read_episode(path)
    check_header(path, header)
    ev = pd.DataFrame([r for r in records if r["type"] == "event"])
    dec = pd.DataFrame([r for r in records if r["type"] == "decision"])
    if ev.empty:
        ev = pd.DataFrame(columns=["t_h", "event"])
    if dec.empty:
        dec = pd.DataFrame(columns=["t_h", "crew", "action", "kind", "meaning"])
    return Replay(Path(path), header, ev, dec, summary)
