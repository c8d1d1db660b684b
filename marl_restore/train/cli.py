"""Command-line entry for training (the typer command ``marl-restore train`` calls :func:`train_cli`; loads torch)."""

from __future__ import annotations

from dataclasses import fields as dc_fields, replace
from pathlib import Path

from ..envs.config import RewardWeights
from ..sim.config import MAX_CREWS
from .config import TrainConfig
from .mappo import train

__all__ = ["parse_crews", "parse_feeders", "parse_reward", "format_crews", "train_cli"]


def parse_crews(text: str) -> tuple[int, ...]:
    """``"6"`` -> (6,), ``"3-9"`` -> (3, ..., 9), ``"3,5,7"`` -> (3, 5, 7)."""
    out: set[int] = set()
    try:
        for part in str(text).split(","):
            part = part.strip()
            lo, hi = (int(x) for x in part.split("-", 1)) if "-" in part else (int(part), int(part))
            if lo > hi:
                raise ValueError
            if lo < 1 or hi > MAX_CREWS:
                raise ValueError(f"--crews {text!r}: crew counts must lie in [1, {MAX_CREWS}]")
            out.update(range(lo, hi + 1))
    except ValueError as exc:
        if str(exc).startswith("--crews"):
            raise
        raise ValueError(f"--crews {text!r}: expected a count (6), a range (3-9) or a list (3,5,7)") from None
    return tuple(sorted(out))


def format_crews(crews: tuple[int, ...]) -> str:
    """The inverse of :func:`parse_crews`: ``(3, 4, 5, 6)`` -> ``"3-6"``, ``(3, 5)`` -> ``"3,5"``."""
    ks = sorted(set(crews))
    if len(ks) > 2 and ks == list(range(ks[0], ks[-1] + 1)):
        return f"{ks[0]}-{ks[-1]}"
    return ",".join(str(k) for k in ks)


def parse_feeders(text: str) -> tuple[str, ...]:
    """``"ieee13,ieee123"`` -> ("ieee13", "ieee123")."""
    feeders = tuple(f.strip() for f in str(text).split(",") if f.strip())
    if not feeders:
        raise ValueError(f"--feeder {text!r}: name at least one feeder, e.g. ieee13 or ieee13,ieee123")
    return feeders


def parse_reward(text: str) -> RewardWeights:
    """``"crit_out_per_h=0.5,travel_per_km=0.02"`` -> :class:`RewardWeights` with those weights changed
    (the others keep their defaults); ``""`` -> the defaults."""
    names = [f.name for f in dc_fields(RewardWeights)]
    changes: dict[str, float] = {}
    for part in (p.strip() for p in str(text).split(",")):
        if not part:
            continue
        key, sep, value = (x.strip() for x in part.partition("="))
        if not sep or key not in names:
            raise ValueError(f"--reward {text!r}: {part!r} is not NAME=VALUE with NAME one of {', '.join(names)}")
        try:
            changes[key] = float(value)
        except ValueError:
            raise ValueError(f"--reward {text!r}: {key}={value!r} is not a number") from None
    w = replace(RewardWeights(), **changes)
    try:
        return w.validate()
    except ValueError as exc:
        raise ValueError(f"--reward {text!r}: {exc}") from None


def train_cli(out: str | Path = "runs/mappo", feeder: str | None = None, crews: str | None = None,
              reward: str | None = None, resume: bool = False, progress: bool = True, command: str | None = None,
              init_from: str | None = None, **fields) -> Path:
    """Build a :class:`TrainConfig` from command-line values and train; returns the best checkpoint.

    ``feeder``, ``crews`` and ``reward`` are the command-line strings (``"ieee13,ieee123"``, ``"3-9"``,
    ``"crit_out_per_h=0.5"``); None keeps the :class:`TrainConfig` default. ``fields`` are further
    :class:`TrainConfig` fields.
    """
    if feeder is not None:
        fields["feeders"] = parse_feeders(feeder)
    if crews is not None:
        fields["crews"] = parse_crews(crews)
    if reward is not None:
        fields["reward"] = parse_reward(reward)
    cfg = TrainConfig(**fields).validate()
    return train(cfg, out, resume=resume, progress=progress, command=command, init_from=init_from)
