"""Text and map renderings of a running episode."""

from __future__ import annotations

import numpy as np

from ..sim.crews import CrewStatus

__all__ = ["render_ansi", "render_rgb"]


def render_ansi(sim) -> str:
    net = sim.net
    f = sim.feeder
    lines = [f"t = {sim.t:7.2f} h | served {net.served_kw:7.0f} / {net.total_kw:.0f} kW "
             f"({100 * net.served_kw / max(net.total_kw, 1e-9):5.1f} %) | known damage {int(net.known.sum())}, "
             f"unrepaired {int(net.damaged.sum())} | ENS {sim.metrics.ens_mwh:8.2f} MWh"]
    for k in range(sim.K):
        st = CrewStatus(int(sim.status[k])).name.lower()
        tgt = ""
        if sim.target[k] >= 0:
            kind = int(sim.task[k])
            if kind == 1:
                tgt = f" -> {f.components.names[sim.target[k]]}"
            elif kind == 2:
                tgt = f" -> switch {f.topology.switch_names[sim.target[k]]}"
            elif kind == 3:
                tgt = f" -> depot {f.depots[sim.target[k]].name}"
        due = " (due)" if k in sim.due_crews() else ""
        lines.append(f"  crew_{k:<2d} {st:9s}{tgt}{due}  shift left {sim.remaining_shift_h(k):5.2f} h")
    return "\n".join(lines)


def render_rgb(sim, width_px: int = 640, height_px: int = 520) -> np.ndarray:
    """A map frame (uint8, H x W x 3): roads, feeder (energized or not), damage and crews."""
    import matplotlib  # lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: as above
    from matplotlib.collections import LineCollection  # lazy: as above
    from matplotlib.figure import Figure  # lazy: as above

    f, roads, net = sim.feeder, sim.roads, sim.net
    fig = Figure(figsize=(width_px / 100, height_px / 100), dpi=100)
    canvas = FigureCanvasAgg(fig)
    ax = fig.add_axes([0.02, 0.02, 0.96, 0.9])
    seg = roads.xy_km[roads.edges]
    open_ = sim.router.open
    ax.add_collection(LineCollection(seg[open_], colors="0.8", linewidths=0.6))
    if (~open_).any():
        ax.add_collection(LineCollection(seg[~open_], colors="tab:red", linewidths=1.0, linestyles="--"))
    bus_on = net.state()[0]
    bxy = f.bus_xy_km
    ends = f.branch_ends
    colors = ["tab:green" if (bus_on[a] and bus_on[b]) else "0.3" for a, b in ends]
    ax.add_collection(LineCollection(bxy[ends], colors=colors, linewidths=1.4))
    cxy = f.components.xy_km
    dmg = net.damaged
    known = net.known
    if (dmg & ~known).any():
        ax.scatter(cxy[dmg & ~known, 0], cxy[dmg & ~known, 1], marker="x", c="0.4", s=20)
    if known.any():
        ax.scatter(cxy[known, 0], cxy[known, 1], marker="X", c="tab:red", s=30)
    dxy = np.array([[d.x_km, d.y_km] for d in f.depots])
    ax.scatter(dxy[:, 0], dxy[:, 1], marker="s", c="tab:purple", s=40)
    crew_xy = roads.xy_km[[sim.origin(k)[0] for k in range(sim.K)]]
    ax.scatter(crew_xy[:, 0], crew_xy[:, 1], marker="o", c="tab:blue", s=36, edgecolors="k")
    lo, hi = roads.xy_km.min(0), roads.xy_km.max(0)
    ax.set_xlim(lo[0] - 0.2, hi[0] + 0.2)
    ax.set_ylim(lo[1] - 0.2, hi[1] + 0.2)
    ax.set_aspect("equal")
    ax.set_axis_off()
    fig.suptitle(f"{f.name}  t={sim.t:.1f} h  served {100 * net.served_kw / max(net.total_kw, 1e-9):.0f}%", fontsize=9)
    canvas.draw()
    img = np.asarray(canvas.buffer_rgba())[..., :3].copy()
    return img.astype(np.uint8)
