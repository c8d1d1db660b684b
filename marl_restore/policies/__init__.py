"""Policies: the Policy protocol and registry, the one episode loop, heuristics, the learned-policy adapter.

Layer: above ``envs`` and ``models``, below ``train``, ``eval`` and ``replay``. Every method
(heuristic or learned) implements :class:`Policy` and is constructed by name with
:func:`make_policy`; :func:`run_episodes` is the only loop that plays episodes (several in lockstep,
with one batched call for :class:`BatchPolicy` policies; :func:`run_episode` plays one).

``LearnedPolicy`` (``make_policy("mappo")``) loads torch, so it is imported on first use.
"""

from importlib import import_module

from .episode import (METRIC, METRICS, TIMING_METRICS, EpisodeJob, Metric, reveal_truth, run_episode, run_episodes,
                      timing_summary)
from .heuristics import GreedyValuePolicy, SwitchGreedyPolicy, TravelAwarePolicy, switch_rate, value_rate
from .hindsight import HindsightPolicy
from .pretrained import pretrained_path, shipped_feeders, shipped_policy
from .protocol import (BatchPolicy, HoldPolicy, Policy, RandomPolicy, available_policies, env_info, make_policy,
                       policy_class, policy_module, register)

__all__ = ["BatchPolicy", "EpisodeJob", "GreedyValuePolicy", "HindsightPolicy", "HoldPolicy", "LearnedPolicy", "METRIC", "METRICS", "Metric", "Policy", "RandomPolicy", "reveal_truth",
           "SwitchGreedyPolicy", "TIMING_METRICS", "TravelAwarePolicy", "available_policies", "env_info", "make_policy",
           "policy_class", "policy_module", "pretrained_path", "register", "run_episode", "run_episodes", "shipped_feeders", "shipped_policy", "switch_rate", "timing_summary", "value_rate"]

_LAZY = {"LearnedPolicy": "learned"}


def __getattr__(name):
    if name in _LAZY:  # lazy: the learned policy loads torch
        return getattr(import_module(f".{_LAZY[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
