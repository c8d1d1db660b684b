"""PettingZoo adapter over the simulator: the AEC env (one agent per crew) and a parallel view."""

from .config import MIXED_FAMILIES, EnvConfig, RewardWeights
from .observation import FEATURES, ObservationBuilder
from .parallel import RestorationParallelEnv, parallel_env
from .restore_env import RestorationEnv, env, raw_env

__all__ = ["EnvConfig", "FEATURES", "MIXED_FAMILIES", "ObservationBuilder", "RestorationEnv",
           "RestorationParallelEnv", "RewardWeights", "env", "parallel_env", "raw_env"]
