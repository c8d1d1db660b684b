"""Choose among checkpoints on more storms than the in-training validation sees.

Training keeps the weights of every validation in ``RUN/candidates/`` and calls the one with the
best validation reward ``best.pt``; that validation is a few storms per crew count, and on them two
policies a few per cent apart rank at random. :func:`rank_checkpoints` plays every candidate (the
candidates of run folders, or checkpoint files) on the same, larger set of storms and ranks them
with paired tests against the leader, optionally beside baseline policies on the same storms. It
refuses the test split: a policy chosen on the storms it is reported on has an optimistic score.
The best of several candidates is flattered by the storms it was chosen on too, so a shortlist is
best confirmed on fresh validation storms (``EvalConfig.seed_offset``).
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Iterable, Sequence

import numpy as np
import pandas as pd

from .._atomic import atomic_open
from ..models.checkpoint import CANDIDATES, load_checkpoint
from .config import EvalConfig
from .runner import evaluate
from .stats import SCENARIO_KEYS, paired_comparison, paired_median_diff_ci

__all__ = ["RANK_BY", "best_checkpoint", "candidate_files", "rank_checkpoints", "ranking_plot"]

#: ranking criteria: name -> (column of the ranking table, lower is better)
RANK_BY = {"total-ens": "total_ens_mwh", "median-ens": "median_ens_mwh", "median-t95": "median_crit_t95_min",
           "crit-out": "total_crit_out_h"}


def candidate_files(paths: Iterable[str | Path]) -> list[Path]:
    """The checkpoints named by ``paths``: a file is itself; a run folder gives its
    ``candidates/*.pt`` in update order (a run of an older version, without them: its ``best.pt``).

    Raises:
        FileNotFoundError: a path that does not exist, or a folder with no checkpoint.
    """
    out: list[Path] = []
    for p in map(Path, paths):
        if p.is_file():
            out.append(p)
        elif p.is_dir():
            found = sorted((p / CANDIDATES).glob("*.pt")) or [f for f in (p / "best.pt",) if f.is_file()]
            if not found:
                raise FileNotFoundError(f"{p}: a folder with no checkpoint (neither {CANDIDATES}/*.pt nor best.pt)")
            out.extend(found)
        else:
            raise FileNotFoundError(f"{p}: no such checkpoint file or run folder")
    if not out:
        raise FileNotFoundError("no checkpoint given")
    return list(dict.fromkeys(out))


def _label(path: Path) -> str:
    """``run/update_0012`` for a candidate, ``run/best`` for a run's file, else the file's stem."""
    parent = path.parent.parent if path.parent.name == CANDIDATES else path.parent
    return f"{parent.name}/{path.stem}" if parent.name else path.stem


def rank_checkpoints(files: Iterable[str | Path], cfg: EvalConfig, by: str = "total-ens",
                     progress: bool = True, baselines: Sequence[str] = ()) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Play every checkpoint as ``mappo`` on the storms of ``cfg`` and rank them.

    Args:
        cfg: the storms and settings (its ``methods`` and ``policy_options`` are replaced); its
            ``split`` must not be ``"test"``.
        by: a key of :data:`RANK_BY`; ties on it are broken by total ENS.
        baselines: policy names (e.g. ``("milp", "greedy-value")``) played on the same storms and
            ranked with the checkpoints, each under its own name, with an empty ``path`` and no
            ``update``: whether a candidate beats the teachers is then read off the same table.

    Returns:
        ``(results, ranking)``: the per-episode rows (``method`` = the candidate's label) and one
        row per candidate, best first: ``candidate``, ``path``, ``update`` (from the checkpoint),
        ``n``, ``total_ens_mwh``, ``median_ens_mwh``, ``median_crit_t95_min``, ``total_crit_out_h``
        (critical load-hours without supply), then against the leader (empty on its own row) the
        two-sided paired Wilcoxon ``p_ens``, ``leader_better`` and ``leader_worse`` (shares of storms
        with the leader's ENS lower / higher), and the candidate's median critical t95 minus the
        leader's, ``t95_diff_min``, with its paired bootstrap 95 % CI ``t95_diff_lo``-``t95_diff_hi``.

    Raises:
        ValueError: ``by`` unknown, ``cfg.split == "test"``, a file that is not a checkpoint, an
            unknown baseline, or one named like a candidate.
    """
    if by not in RANK_BY:
        raise ValueError(f"by = {by!r}: choose one of {', '.join(RANK_BY)}")
    if cfg.split == "test":
        raise ValueError("split = 'test': choose checkpoints on the validation (or train) storms; the test "
                         "storms are for reporting the one chosen")
    files = [Path(f) for f in files]
    labels = [_label(f) for f in files]
    if len(set(labels)) < len(labels):  # two runs with one name: tell them apart by the whole path
        labels = [str(f) for f in files]
    baselines = tuple(dict.fromkeys(baselines))
    if clash := set(baselines) & set(labels):
        raise ValueError(f"baselines: {', '.join(sorted(clash))} is also a candidate's name; rename the file")
    # an unknown name fails here, before any episode
    base_cfg = replace(cfg, methods=baselines, policy_options={}).validate() if baselines else None
    updates = [int(load_checkpoint(f)["update"]) for f in files]  # every file fails here, before any episode
    frames = []
    for i, (f, label) in enumerate(zip(files, labels), 1):
        c = replace(cfg, methods=("mappo",), policy_options={"mappo": {"checkpoint": str(f.resolve())}})
        df = evaluate(c, progress=progress, title=f"{i}/{len(files)} {label}")
        frames.append(df.assign(method=label))
    if base_cfg is not None:
        frames.append(evaluate(base_cfg, progress=progress, title=f"baselines {', '.join(baselines)}"))
    names = labels + list(baselines)
    results = pd.concat(frames, ignore_index=True)
    agg = results.groupby("method").agg(
        n=("ens_mwh", "size"), total_ens_mwh=("ens_mwh", "sum"), median_ens_mwh=("ens_mwh", "median"),
        median_crit_t95_min=("crit_t95_min", "median"), total_crit_out_h=("crit_out_h", "sum")).loc[names]
    ranking = pd.DataFrame({"candidate": names, "path": [str(f) for f in files] + [""] * len(baselines),
                            "update": pd.array(updates + [None] * len(baselines), dtype="Int64"),
                            **{c: agg[c].to_numpy() for c in agg.columns}})
    ranking = ranking.sort_values([RANK_BY[by], "total_ens_mwh"], kind="stable").reset_index(drop=True)
    leader = ranking["candidate"].iloc[0]
    pc = {row["b"]: row for _, row in paired_comparison(results, "ens_mwh", methods=list(ranking["candidate"])).iterrows()
          if row["a"] == leader}
    ranking["p_ens"] = [pc[c]["p_value"] if c in pc else np.nan for c in ranking["candidate"]]
    ranking["leader_better"] = [pc[c]["a_beats_b"] if c in pc else np.nan for c in ranking["candidate"]]
    ranking["leader_worse"] = [pc[c]["b_beats_a"] if c in pc else np.nan for c in ranking["candidate"]]
    t95 = results.pivot_table(index=list(SCENARIO_KEYS), columns="method", values="crit_t95_min", aggfunc="first",
                              dropna=False)
    ci = [paired_median_diff_ci(t95[c], t95[leader]) if c != leader else (np.nan,) * 3 for c in ranking["candidate"]]
    ranking[["t95_diff_min", "t95_diff_lo", "t95_diff_hi"]] = np.array(ci, dtype=float).reshape(-1, 3)
    return results, ranking


def best_checkpoint(ranking: pd.DataFrame) -> Path:
    """The file of the best-ranked checkpoint in :func:`rank_checkpoints`' ranking (baselines have no file)."""
    return Path(ranking.loc[ranking["path"].fillna("") != "", "path"].iloc[0])


def ranking_plot(results: pd.DataFrame, ranking: pd.DataFrame, path: str | Path) -> Path:
    """A PNG of :func:`rank_checkpoints`' outcome, best first: each candidate's total ENS, and its
    storm-by-storm ENS minus the leader's (a box per candidate; above 0, the leader was better)."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg  # lazy: matplotlib is slow to import
    from matplotlib.figure import Figure  # lazy: as above
    import matplotlib  # lazy: as above

    # boxplot's ``vert`` is deprecated from matplotlib 3.10, which has ``orientation`` in its place
    mpl = tuple(int(v) for v in matplotlib.__version__.split(".")[:2])
    horizontal = {"orientation": "horizontal"} if mpl >= (3, 10) else {"vert": False}

    path = Path(path)
    names = list(ranking["candidate"])
    wide = results.pivot_table(index=list(SCENARIO_KEYS), columns="method", values="ens_mwh", aggfunc="first")
    diffs = [(wide[c] - wide[names[0]]).dropna().to_numpy(float) for c in names]
    fig = Figure(figsize=(11.0, max(3.0, 0.35 * len(names) + 1.5)))
    FigureCanvasAgg(fig)
    y = np.arange(len(names))[::-1]
    ax = fig.add_subplot(1, 2, 1)
    ax.plot(ranking["total_ens_mwh"], y, "o", color="tab:blue")  # points: an axis that does not start at 0
    ax.set_yticks(y)
    ax.set_yticklabels(names)
    ax.set_xlabel(f"total ENS (MWh), {int(ranking['n'].iloc[0])} storms")
    ax.grid(True, axis="x", alpha=0.3)
    ax = fig.add_subplot(1, 2, 2)
    ax.boxplot(diffs, positions=y, showfliers=True, **horizontal)
    ax.axvline(0.0, color="grey", lw=0.8)
    ax.set_yticks(y)
    ax.set_yticklabels([])
    ax.set_xlabel(f"ENS minus {names[0]}'s, per storm (MWh)")
    ax.grid(True, axis="x", alpha=0.3)
    fig.tight_layout()
    with atomic_open(path, "wb") as fh:
        fig.savefig(fh, dpi=120, format="png")
    return path
