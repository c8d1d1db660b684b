"""Episode recording and replay (the versioned JSON-lines format)."""

from .format import FORMAT, VERSION, ReplayFormatError, read_episode, write_episode
from .inspect import Replay, crew_intervals, load_replay
from .recorder import RecordingEnv, record_episode

__all__ = ["FORMAT", "VERSION", "RecordingEnv", "Replay", "ReplayFormatError", "crew_intervals", "load_replay",
           "read_episode", "record_episode", "write_episode"]
