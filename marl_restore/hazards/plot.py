"""Map of a scenario: feeder, roads, depots, hazard field and damage by confirmation time."""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["plot_scenario"]


def plot_scenario(feeder, scenario, path: str | Path, dpi: int = 130) -> Path:
    """Draw ``scenario`` on ``feeder`` and save it as a PNG at ``path``."""
    import matplotlib  # lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above
    from matplotlib.collections import LineCollection  # lazy: as above

    roads, comps = feeder.roads, feeder.components
    fig, ax = plt.subplots(figsize=(8.5, 7.0))
    lo = roads.xy_km.min(0) - 0.3
    hi = roads.xy_km.max(0) + 0.3
    gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 70), np.linspace(lo[1], hi[1], 60))
    grid = np.c_[gx.ravel(), gy.ravel()]
    hz = scenario.hazard
    if hz.track is not None:
        field = hz.peak_gust_mps(grid).reshape(gx.shape)
        im = ax.contourf(gx, gy, field, levels=12, cmap="Blues", alpha=0.55)
        fig.colorbar(im, ax=ax, shrink=0.7, label="peak 3-s gust (m/s)")
    if hz.flood is not None:
        depth = hz.baseline_depth_m(grid).reshape(gx.shape)
        cs = ax.contour(gx, gy, depth, levels=[0.1, 0.3, 0.6, 1.0, 1.5], cmap="PuBu", linewidths=1.0)
        ax.clabel(cs, fmt="%.1f m", fontsize=7)
    # roads: open grey, closed red
    seg = roads.xy_km[roads.edges]
    widths = np.where(roads.road_class == 0, 1.6, 0.7)
    closed = scenario.road_closed
    ax.add_collection(LineCollection(seg[~closed], colors="0.6", linewidths=widths[~closed], zorder=1))
    if closed.any():
        ax.add_collection(LineCollection(seg[closed], colors="tab:red", linewidths=1.8, linestyles="--", zorder=2,
                                         label=f"closed road ({int(closed.sum())})"))
    # feeder
    ends = feeder.branch_ends
    bxy = feeder.bus_xy_km
    lines = [bxy[[a, b]] for (a, b) in ends]
    colors = ["tab:orange" if br.normally_open else "k" for br in feeder.branches]
    ax.add_collection(LineCollection(lines, colors=colors, linewidths=1.3, zorder=3))
    ax.scatter(bxy[:, 0], bxy[:, 1], s=6, c="k", zorder=4)
    crit = feeder.bus_critical
    ax.scatter(bxy[crit, 0], bxy[crit, 1], marker="*", s=140, c="gold", edgecolors="k", zorder=6, label="critical load")
    src = feeder.bus_index[feeder.source_bus]
    ax.scatter(*bxy[src], marker="^", s=120, c="tab:green", edgecolors="k", zorder=6, label="substation")
    dxy = np.array([[d.x_km, d.y_km] for d in feeder.depots])
    ax.scatter(dxy[:, 0], dxy[:, 1], marker="s", s=90, c="tab:purple", edgecolors="k", zorder=6, label="depot")
    # damage coloured by confirmation time
    d = scenario.damaged_indices
    if len(d):
        t = np.minimum(scenario.confirm_h[d], scenario.horizon_h)
        sc = ax.scatter(comps.xy_km[d, 0], comps.xy_km[d, 1], c=t, cmap="plasma_r", s=34, marker="X",
                        edgecolors="k", linewidths=0.4, zorder=7, vmin=0, vmax=max(1.0, float(t.max())))
        fig.colorbar(sc, ax=ax, shrink=0.7, label="confirmation time (h)")
    title = f"{feeder.name} · {scenario.family} · seed {scenario.seed} · {len(d)} damaged"
    if hz.category:
        title += f" · Cat {hz.category}"
    ax.set_title(title)
    ax.set_xlim(lo[0], hi[0])
    ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xlabel("x (km)")
    ax.set_ylabel("y (km)")
    ax.legend(loc="upper right", fontsize=7, framealpha=0.85)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
