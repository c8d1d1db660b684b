"""Command-line entry for training (the typer command ``marl-restore train`` calls :func:`train_cli`)."""

from __future__ import annotations

from pathlib import Path

from .config import TrainConfig

__all__ = ["parse_crews", "parse_feeders", "train_cli"]


def parse_crews(text: str) -> tuple[int, ...]:
    """``"6"`` -> (6,), ``"3-9"`` -> (3, ..., 9), ``"3,5,7"`` -> (3, 5, 7)."""
    out: list[int] = []
    try:
        for part in str(text).split(","):
            part = part.strip()
            if "-" in part:
                lo, hi = (int(x) for x in part.split("-", 1))
                if lo > hi:
                    raise ValueError
                out.extend(range(lo, hi + 1))
            else:
                out.append(int(part))
    except ValueError:
        raise ValueError(f"--crews {text!r}: expected a count (6), a range (3-9) or a list (3,5,7)") from None
    if not out or min(out) < 1:
        raise ValueError(f"--crews {text!r}: crew counts must be >= 1")
    return tuple(sorted(set(out)))


def parse_feeders(text: str) -> tuple[str, ...]:
    """``"ieee13,ieee123"`` -> ("ieee13", "ieee123")."""
    feeders = tuple(f.strip() for f in str(text).split(",") if f.strip())
    if not feeders:
        raise ValueError(f"--feeder {text!r}: name at least one feeder, e.g. ieee13 or ieee13,ieee123")
    return feeders


def train_cli(feeder: str = "ieee13", crews: str = "3", family: str = "mixed", updates: int = 100,
              out: str | Path = "runs/mappo", resume: bool = False, workers: int = 2,
              episodes_per_update: int = 8, seed: int = 0, bc_warmstart_updates: int = 0, curriculum: bool = False,
              eval_every: int = 10, eval_scenarios: int = 8, horizon_h: float = 168.0, progress: bool = True,
              command: str | None = None, init_from: str | None = None, **overrides) -> Path:
    """Build a :class:`TrainConfig` from command-line strings and train; returns the best checkpoint.

    ``overrides`` are further :class:`TrainConfig` fields (``lr=1e-4``, ``hidden=128``, ...).
    """
    cfg = TrainConfig(feeders=parse_feeders(feeder), crews=parse_crews(crews), family=family, updates=updates,
                      workers=workers, episodes_per_update=episodes_per_update, seed=seed,
                      bc_warmstart_updates=bc_warmstart_updates, curriculum=curriculum, eval_every=eval_every,
                      eval_scenarios=eval_scenarios, horizon_h=horizon_h, **overrides).validate()
    from .mappo import train  # keeps `marl-restore --help` free of torch imports

    return train(cfg, out, resume=resume, progress=progress, command=command, init_from=init_from)
