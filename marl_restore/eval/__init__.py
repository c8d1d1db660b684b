"""Evaluation: every method on the same scenarios (the runner), statistics, tables and plots.

Layer: the top of the library (below only ``cli``); it runs :mod:`marl_restore.policies` on the
envs and records replays with :mod:`marl_restore.replay`.
"""

from .config import EvalConfig, scenario_list
from .results import save_results
from .runner import KEY_COLUMNS, METRIC_COLUMNS, TIMING_COLUMNS, TaskError, deterministic_columns, evaluate

__all__ = ["EvalConfig", "KEY_COLUMNS", "METRIC_COLUMNS", "TIMING_COLUMNS", "TaskError", "deterministic_columns",
           "evaluate", "save_results", "scenario_list"]
