"""Policies, baselines and evaluation."""

from .episode import run_episode
from .policy import HoldPolicy, Policy, RandomPolicy, available_policies, env_info, make_policy, register

__all__ = ["HoldPolicy", "Policy", "RandomPolicy", "available_policies", "env_info", "make_policy", "register",
           "run_episode"]
