"""Optimisation models solved with HiGHS (highspy): the hindsight bound.

``opt`` sits beside ``envs`` above ``sim``: it reads feeders, scenarios and the simulator's
configuration, and imports no RL library.
"""

from .hindsight import HindsightResult, hindsight_bound

__all__ = ["HindsightResult", "hindsight_bound"]
