"""marl_restore: post-storm distribution restoration with multi-agent reinforcement learning."""

__version__ = "0.2.0"
__all__ = ["__version__"]
