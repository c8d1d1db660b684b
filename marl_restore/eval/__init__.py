"""Policies, baselines and evaluation."""

from .episode import run_episode
from .heuristics import GreedyValuePolicy, TravelAwarePolicy
from .policy import HoldPolicy, Policy, RandomPolicy, available_policies, env_info, make_policy, register

__all__ = ["GreedyValuePolicy", "HoldPolicy", "TravelAwarePolicy", "Policy", "RandomPolicy", "available_policies", "env_info", "make_policy", "register",
           "run_episode"]
