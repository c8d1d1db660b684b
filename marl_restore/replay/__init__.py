"""Episode recording and replay (the versioned JSON-lines format)."""

from .format import FORMAT, VERSION, ReplayFormatError, read_episode, write_episode

__all__ = ["FORMAT", "VERSION", "ReplayFormatError", "read_episode", "write_episode"]
