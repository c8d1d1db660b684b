"""Choose among checkpoints on more storms than the in-training validation sees.

Training keeps the weights of every validation in ``RUN/candidates/`` and calls the one with the
best validation reward ``best.pt``; that validation is a few storms per crew count, and on them two
policies a few per cent apart rank at random. :func:`rank_checkpoints` plays every candidate (the
candidates of run folders, or checkpoint files) on the same, larger set of storms and ranks them
with paired tests against the leader. It refuses the test split: a policy chosen on the storms it
is reported on has an optimistic score.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path
from typing import Iterable

import numpy as np
import pandas as pd

from ..models.checkpoint import CANDIDATES, load_checkpoint
from .config import EvalConfig
from .runner import evaluate
from .stats import paired_comparison

__all__ = ["RANK_BY", "candidate_files", "rank_checkpoints"]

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
                     progress: bool = True) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Play every checkpoint as ``mappo`` on the storms of ``cfg`` and rank them.

    Args:
        cfg: the storms and settings (its ``methods`` and ``policy_options`` are replaced); its
            ``split`` must not be ``"test"``.
        by: a key of :data:`RANK_BY`; ties on it are broken by total ENS.

    Returns:
        ``(results, ranking)``: the per-episode rows (``method`` = the candidate's label) and one
        row per candidate, best first: ``candidate``, ``path``, ``update`` (from the checkpoint),
        ``n``, ``total_ens_mwh``, ``median_ens_mwh``, ``median_crit_t95_min``, ``total_crit_out_h``
        (critical load-hours without supply), then against the
        leader (empty on its own row) the two-sided paired Wilcoxon ``p_ens``, ``leader_better``
        and ``leader_worse`` (shares of storms with the leader's ENS lower / higher).

    Raises:
        ValueError: ``by`` unknown, ``cfg.split == "test"``, or a file that is not a checkpoint.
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
    updates = [int(load_checkpoint(f)["update"]) for f in files]  # every file fails here, before any episode
    frames = []
    for i, (f, label) in enumerate(zip(files, labels), 1):
        c = replace(cfg, methods=("mappo",), policy_options={"mappo": {"checkpoint": str(f.resolve())}})
        df = evaluate(c, progress=progress, title=f"{i}/{len(files)} {label}")
        frames.append(df.assign(method=label))
    results = pd.concat(frames, ignore_index=True)
    g = results.groupby("method", sort=False)
    ranking = pd.DataFrame({
        "candidate": labels, "path": [str(f) for f in files], "update": updates,
        "n": [int(g.get_group(x)["ens_mwh"].size) for x in labels],
        "total_ens_mwh": [float(g.get_group(x)["ens_mwh"].sum()) for x in labels],
        "median_ens_mwh": [float(g.get_group(x)["ens_mwh"].median()) for x in labels],
        "median_crit_t95_min": [float(g.get_group(x)["crit_t95_min"].median()) for x in labels],
        "total_crit_out_h": [float(g.get_group(x)["crit_out_h"].sum()) for x in labels],
    })
    ranking = ranking.sort_values([RANK_BY[by], "total_ens_mwh"], kind="stable").reset_index(drop=True)
    leader = ranking["candidate"].iloc[0]
    pc = {row["b"]: row for _, row in paired_comparison(results, "ens_mwh", methods=list(ranking["candidate"])).iterrows()
          if row["a"] == leader}
    ranking["p_ens"] = [pc[c]["p_value"] if c in pc else np.nan for c in ranking["candidate"]]
    ranking["leader_better"] = [pc[c]["a_beats_b"] if c in pc else np.nan for c in ranking["candidate"]]
    ranking["leader_worse"] = [pc[c]["b_beats_a"] if c in pc else np.nan for c in ranking["candidate"]]
    return results, ranking
