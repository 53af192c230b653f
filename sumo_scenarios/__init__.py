"""SUMO scenarios shipped with qlk-sumo and the Lanelet2-to-SUMO converter.

Nothing here looks SUMO or lanelet2 up at import time; they are imported inside functions.
"""

from sumo_scenarios.lanelet2sumo import BuildResult, build_network, build_plain_network
from sumo_scenarios.lanelet_map import LaneletGeom, load_lanelets
from sumo_scenarios.netcheck import NetCheck, check_net

__all__ = [
    "BuildResult",
    "LaneletGeom",
    "NetCheck",
    "build_network",
    "build_plain_network",
    "check_net",
    "load_lanelets",
]
