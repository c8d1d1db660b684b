"""Feeders, components, protection zones, energization, power flow, road graphs and OpenDSS import."""

from .components import CLASS_NAMES, CLASS_TABLE, ComponentClass, Components
from .feeder import (Branch, Bus, Capacitor, Depot, Feeder, FeederSettings, Load, ProtectiveDevice,
                     builtin_feeders, load_feeder)
from .io import FeederFormatError
from .opendss.reference import UnbalancedResult, run_opendss
from .roads import RoadGraph
from .topology import EnergizedState, Topology, energized

__all__ = [
    "Branch", "Bus", "Capacitor", "CLASS_NAMES", "CLASS_TABLE", "ComponentClass", "Components", "Depot",
    "EnergizedState", "Feeder", "FeederFormatError", "FeederSettings", "Load", "ProtectiveDevice", "RoadGraph",
    "Topology", "UnbalancedResult", "builtin_feeders", "energized", "load_feeder", "run_opendss",
]
