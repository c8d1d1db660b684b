"""Learning curves read back from a run's TensorBoard scalars (``tb/``), as tables and a PNG.

The training loop logs ``eval/ens_mwh`` (mean ENS of the greedy policy on the validation seeds)
at update 0 (the behaviour clone, or the ``--init-from`` weights) and every ``eval_every`` updates,
and ``bc/accuracy`` per cloning iteration. Each event carries its wall-clock time, so a curve is
drawn against updates and against the minutes since the run started.
"""

from __future__ import annotations

from pathlib import Path
from typing import Mapping, Sequence

from .._atomic import atomic_open

__all__ = ["read_scalars", "learning_curve", "plot_learning_curves", "CURVE_TAG"]

#: the validation metric the curves show
CURVE_TAG = "eval/ens_mwh"


def _accumulator(run: str | Path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator  # lazy: tensorboard is slow to import

    tb = Path(run) / "tb" if (Path(run) / "tb").is_dir() else Path(run)
    if not tb.is_dir() or not any(tb.glob("events.out.tfevents.*")):
        raise FileNotFoundError(f"{run}: no TensorBoard event files (expected a run folder with tb/)")
    ea = EventAccumulator(str(tb), size_guidance={"scalars": 0})
    ea.Reload()
    return ea


def read_scalars(run: str | Path, tags: Sequence[str] | None = None) -> dict[str, list[tuple[int, float, float]]]:
    """``{tag: [(step, wall_time_s, value), ...]}`` of a run folder's (or ``tb/`` folder's) scalars,
    each list sorted by step; the latest event wins where a resumed run logged a step twice."""
    return _scalars(_accumulator(run), tags)


def _scalars(ea, tags: Sequence[str] | None) -> dict[str, list[tuple[int, float, float]]]:
    have = ea.Tags()["scalars"]
    out = {}
    for tag in (have if tags is None else [t for t in tags if t in have]):
        by_step = {}
        for e in ea.Scalars(tag):
            by_step[int(e.step)] = (int(e.step), float(e.wall_time), float(e.value))
        out[tag] = [by_step[k] for k in sorted(by_step)]
    return out


def learning_curve(run: str | Path, tag: str = CURVE_TAG) -> list[dict]:
    """The rows ``{"update", "minutes", "value"}`` of ``tag`` (minutes since the run's first event)."""
    ea = _accumulator(run)
    if tag not in ea.Tags()["scalars"]:
        raise ValueError(f"{run}: no {tag!r} scalars (was the run trained with eval_every > 0?)")
    t0 = ea.FirstEventTimestamp()
    return [{"update": s, "minutes": (w - t0) / 60.0, "value": v} for s, w, v in _scalars(ea, [tag])[tag]]


def plot_learning_curves(runs: Mapping[str, str | Path], out: str | Path, references: Mapping[str, float] | None = None,
                         title: str = "", tag: str = CURVE_TAG, ylabel: str = "validation ENS (MWh, mean)") -> Path:
    """One PNG with two panels, ``tag`` against updates and against wall-clock minutes, a line per
    run (``{label: run folder}``) and a dashed level per reference (``{label: value}``, e.g. the
    teachers' ENS on the same validation seeds)."""
    import matplotlib  # lazy: matplotlib is slow to import

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: as above

    curves = {label: learning_curve(run, tag) for label, run in runs.items()}
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for label, rows in curves.items():
        for ax, x in zip(axes, ("update", "minutes")):
            ax.plot([r[x] for r in rows], [r["value"] for r in rows], marker="o", ms=3, label=label)
    for i, (label, value) in enumerate((references or {}).items()):
        for ax in axes:
            ax.axhline(value, ls="--", lw=1, color=f"C{(i + len(curves)) % 10}", label=label)
    axes[0].set_xlabel("PPO update (0: the starting policy)")
    axes[1].set_xlabel("wall time (min)")
    axes[0].set_ylabel(ylabel)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=8, loc="best")
    if title:
        fig.suptitle(title)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with atomic_open(out, "wb") as fh:
        fig.savefig(fh, format="png", dpi=110)
    plt.close(fig)
    return out
