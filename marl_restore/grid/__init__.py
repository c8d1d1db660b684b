"""Feeders, components, protection zones, energization, power flow, road graphs and OpenDSS feeders.

Layer: the bottom of the library (with ``hazards`` above it): no import from any other subpackage.
"""

from .components import CLASS_NAMES, CLASS_TABLE, ComponentClass, Components
from .feeder import Branch, Bus, Capacitor, Depot, Feeder, FeederSettings, Load, ProtectiveDevice
from .io import FeederFormatError
from .loader import builtin_feeders, load_feeder
from .opendss.reference import UnbalancedResult, run_opendss
from .roads import RoadGraph
from .topology import EnergizedState, Topology, energized

__all__ = [
    "Branch", "Bus", "Capacitor", "CLASS_NAMES", "CLASS_TABLE", "ComponentClass", "Components", "Depot",
    "EnergizedState", "Feeder", "FeederFormatError", "FeederSettings", "Load", "ProtectiveDevice", "RoadGraph",
    "Topology", "UnbalancedResult", "builtin_feeders", "energized", "load_feeder", "run_opendss",
]
