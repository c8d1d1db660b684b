"""MAPPO training: semi-MDP GAE, rollouts in worker processes, the training loop, checkpoints.

``config``, ``gae`` and ``cli`` import no torch; the checkpoint and training names load torch on
first use (so ``marl-restore --help`` stays fast).
"""

from importlib import import_module

from .config import TrainConfig
from .gae import compute_gae

__all__ = ["CheckpointError", "TrainConfig", "compute_gae", "load_checkpoint", "load_model", "save_checkpoint",
           "train"]

_LAZY = {"CheckpointError": "checkpoint", "load_checkpoint": "checkpoint", "load_model": "checkpoint",
         "save_checkpoint": "checkpoint", "train": "mappo"}


def __getattr__(name):
    if name in _LAZY:
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
