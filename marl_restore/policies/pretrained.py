"""The policies shipped in the package; imports no torch.

``marl_restore/models/pretrained/<feeder>.pt`` are the ``mappo`` policies,
``marl_restore/models/pretrained/imitation/<feeder>.pt`` the ``imitation`` ones (behaviour clones of
the rolling MILP). ``marl_restore/models/pretrained/multi.pt`` was trained on several feeders and
crew counts: ``mappo`` falls back to it on a feeder without a policy of its own.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["pretrained_path", "shipped_feeders", "shipped_policy", "MULTI"]


#: the name of the many-feeder policy file (``<kind folder>/multi.pt``)
MULTI = "multi"

#: the kinds of shipped policy and their sub-folder
KINDS = {"mappo": "", "imitation": "imitation"}


def _folder(kind: str = "mappo"):
    if kind not in KINDS:
        raise ValueError(f"shipped policy kind {kind!r}: choose one of {', '.join(KINDS)}")
    base = resources.files("marl_restore.models") / "pretrained"
    return base / KINDS[kind] if KINDS[kind] else base


def pretrained_path(feeder: str, kind: str = "mappo") -> Path | None:
    """The shipped checkpoint of ``kind`` for ``feeder``, or None when the package has none."""
    try:
        p = _folder(kind) / f"{feeder}.pt"
        return Path(str(p)) if p.is_file() else None
    except (ModuleNotFoundError, FileNotFoundError):
        return None


def shipped_feeders(kind: str = "mappo") -> tuple[str, ...]:
    """Feeders with a checkpoint of ``kind`` in the package."""
    try:
        return tuple(sorted(p.name[:-3] for p in _folder(kind).iterdir() if p.name.endswith(".pt")
                            and p.name != f"{MULTI}.pt"))
    except (ModuleNotFoundError, FileNotFoundError, NotADirectoryError):
        return ()


def shipped_policy(feeder: str, kind: str = "mappo") -> Path | None:
    """The shipped checkpoint ``kind`` runs on ``feeder``: the feeder's own, else the many-feeder
    ``multi.pt`` of that kind, else None."""
    return pretrained_path(feeder, kind) or pretrained_path(MULTI, kind)
