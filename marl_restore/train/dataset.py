"""Behaviour-cloning datasets on disk: the expert-labelled decisions of one iteration.

An iteration's rollouts (:func:`~marl_restore.train.rollout.sample_tasks` results with their
trajectories) are written as one compressed ``.npz`` of plain arrays (no pickles: it is read with
``allow_pickle=False``): per trajectory ``t{i}/{key}`` for every array of the trajectory and
``t{i}/blocks/{block}`` for its stacked observation blocks (``t{i}/expert_probs`` where the
trajectory has soft targets), plus a JSON header with the
trajectories' feeder, crew count and agent and the episodes' metrics. Reading it back gives the
same results structure, so :func:`~marl_restore.train.batch.build_batch` takes either.

A labelled MILP decision costs a solve: keeping the datasets lets DAgger aggregate the last
iterations (``TrainConfig.bc_aggregate``) and lets a run be inspected or re-fitted later.
"""

from __future__ import annotations

import json
import zipfile
from pathlib import Path

import numpy as np

from .._atomic import atomic_open

__all__ = ["save_dataset", "load_dataset", "DatasetError", "FORMAT"]

#: format tag and version of the header
FORMAT = "marl_restore.bc_dataset/1"
_ARRAYS = ("action", "logp", "value", "h_in", "reward", "dt_h", "done", "active", "expert")
#: arrays a trajectory may carry (``expert_probs``: the soft targets of ``TrainConfig.soft_labels``)
_OPTIONAL = ("expert_probs",)


class DatasetError(ValueError):
    """A dataset file that cannot be read (missing, corrupt, or another format)."""


def save_dataset(results: list[dict], path: str | Path) -> Path:
    """Write the trajectories of ``results`` (and each episode's metrics) to ``path`` (atomically)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays: dict[str, np.ndarray] = {}
    trajs, episodes = [], []
    for e, res in enumerate(results):
        episodes.append({k: v for k, v in res["metrics"].items() if isinstance(v, (int, float, str, bool))})
        for tr in res["trajectories"]:
            i = len(trajs)
            trajs.append({"episode": e, "feeder": str(tr["feeder"]), "n_crews": int(tr["n_crews"]),
                          "agent": int(tr["agent"]), "blocks": sorted(tr["blocks"])})
            for k in _ARRAYS + tuple(k for k in _OPTIONAL if k in tr):
                arrays[f"t{i}/{k}"] = np.asarray(tr[k])
            for b, v in tr["blocks"].items():
                arrays[f"t{i}/blocks/{b}"] = np.asarray(v)
    header = {"format": FORMAT, "trajectories": trajs, "episodes": episodes}
    arrays["header"] = np.frombuffer(json.dumps(header).encode("utf-8"), dtype=np.uint8)
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return path


def load_dataset(path: str | Path) -> list[dict]:
    """The results written by :func:`save_dataset`: ``[{"metrics": ..., "trajectories": [...]}]``."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(f"BC dataset {path}: no such file")
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(bytes(z["header"]).decode("utf-8"))
            if header.get("format") != FORMAT:
                raise DatasetError(f"BC dataset {path}: format {header.get('format')!r}, expected {FORMAT!r}")
            out = [{"metrics": m, "trajectories": []} for m in header["episodes"]]
            for i, t in enumerate(header["trajectories"]):
                tr = {"feeder": t["feeder"], "n_crews": t["n_crews"], "agent": t["agent"],
                      "blocks": {b: z[f"t{i}/blocks/{b}"] for b in t["blocks"]}}
                for k in _ARRAYS:
                    tr[k] = z[f"t{i}/{k}"]
                for k in _OPTIONAL:
                    if f"t{i}/{k}" in z.files:
                        tr[k] = z[f"t{i}/{k}"]
                out[int(t["episode"])]["trajectories"].append(tr)
    except DatasetError:
        raise
    except (OSError, ValueError, KeyError, zipfile.BadZipFile, json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise DatasetError(f"BC dataset {path}: cannot be read ({type(exc).__name__}: {exc})") from None
    return out
