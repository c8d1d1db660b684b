"""Event-driven restoration simulator: crews, switching rules, masks and accounting.

Imports numpy, scipy and networkx only; never pettingzoo or torch.
"""

from .config import SimConfig
from .crews import ActionLayout, CrewStatus, TaskKind
from .events import Event, EventKind, EventQueue
from .metrics import Accrual, EpisodeMetrics
from .simulator import Simulator

__all__ = ["Accrual", "ActionLayout", "CrewStatus", "EpisodeMetrics", "Event", "EventKind", "EventQueue",
           "SimConfig", "Simulator", "TaskKind"]
