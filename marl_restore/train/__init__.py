"""MAPPO training: semi-MDP GAE, batched rollouts in worker processes, the learner's batch, the training loop.

Layer: above ``policies`` (rollouts play episodes with :func:`marl_restore.policies.run_episodes`),
beside ``replay``, below ``eval`` and ``cli``. ``config``, ``gae`` and ``cli`` import no torch; the
training names load torch on first use (so ``marl-restore --help`` stays fast). Checkpoints are
:mod:`marl_restore.models.checkpoint`.
"""

from importlib import import_module

from .config import EXPERTS, TrainConfig
from .gae import compute_gae

__all__ = ["EXPERTS", "TrainConfig", "compute_gae", "train"]

_LAZY = {"train": "mappo"}


def __getattr__(name):
    if name in _LAZY:  # lazy: training loads torch
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
