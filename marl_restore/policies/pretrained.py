"""The policies shipped in the package (``marl_restore/models/pretrained/<feeder>.pt``); imports no torch."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["pretrained_path", "shipped_feeders"]


def _folder():
    return resources.files("marl_restore.models") / "pretrained"


def pretrained_path(feeder: str) -> Path | None:
    """The shipped checkpoint for ``feeder``, or None when the package has none."""
    try:
        p = _folder() / f"{feeder}.pt"
        return Path(str(p)) if p.is_file() else None
    except (ModuleNotFoundError, FileNotFoundError):
        return None


def shipped_feeders() -> tuple[str, ...]:
    """Feeders with a checkpoint in the package."""
    try:
        return tuple(sorted(p.name[:-3] for p in _folder().iterdir() if p.name.endswith(".pt")))
    except (ModuleNotFoundError, FileNotFoundError):
        return ()
