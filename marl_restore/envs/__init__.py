"""PettingZoo adapter over the simulator: the AEC env (one agent per crew) and a parallel view.

Layer: above ``sim`` (a thin adapter over it), below ``models`` and ``policies``.
"""

from .config import MIXED_FAMILIES, EnvConfig, RewardWeights
from .observation import (COLUMNS, FEATURES, SHIFT_SCALE_H, TRAVEL_SCALE_H, UNREACHABLE_TRAVEL, Columns,
                          ObservationBuilder)
from .parallel import RestorationParallelEnv, parallel_env
from .restore_env import RESET_OPTIONS, RestorationEnv, as_int, env, make_config, raw_env
from .wrappers import SeedOffset

__all__ = ["COLUMNS", "Columns", "RESET_OPTIONS", "SeedOffset", "as_int", "EnvConfig", "FEATURES", "MIXED_FAMILIES", "ObservationBuilder", "RestorationEnv",
           "RestorationParallelEnv", "RewardWeights", "SHIFT_SCALE_H", "TRAVEL_SCALE_H", "UNREACHABLE_TRAVEL", "env",
           "make_config", "parallel_env", "raw_env"]
