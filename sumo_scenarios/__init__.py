"""SUMO scenarios shipped with qlk-sumo and the Lanelet2-to-SUMO converter.

Nothing here looks SUMO or lanelet2 up at import time; they are imported inside functions.

- ``get("dr_chn_merging_zs")`` -> :class:`Scenario` (paths: net, routes, vtypes, sumocfg).
- ``merge_zone(net_path)`` / ``Scenario.merge_zone()`` -> :class:`MergeZone` with
  ``to_merge_frame(x, y) -> (s, lat, lane_id)`` and ``from_merge_frame(s, lat) -> (x, y, heading)``.
- ``sumo_args(get(), seed=1)`` -> the command line for libsumo/traci; ``write_routes(...)``
  rewrites the background demand.
"""

from sumo_scenarios.demand import (
    CONTROLLED_VTYPE,
    HUMAN_VTYPE,
    sumo_args,
    sumo_binary,
    write_routes,
    write_scenario_files,
    write_sumocfg,
    write_vtypes,
)
from sumo_scenarios.lanelet2sumo import BuildResult, build_network, build_plain_network
from sumo_scenarios.lanelet_map import LaneletGeom, load_lanelets
from sumo_scenarios.merge_zone import LaneGeometry, MergeZone, find_lane_drops, merge_zone
from sumo_scenarios.netcheck import NetCheck, check_net
from sumo_scenarios.registry import SCENARIOS, Scenario, get
from sumo_scenarios.runcheck import RunStats, run_scenario

__all__ = [
    "CONTROLLED_VTYPE",
    "HUMAN_VTYPE",
    "SCENARIOS",
    "BuildResult",
    "LaneGeometry",
    "LaneletGeom",
    "MergeZone",
    "NetCheck",
    "RunStats",
    "Scenario",
    "build_network",
    "build_plain_network",
    "check_net",
    "find_lane_drops",
    "get",
    "load_lanelets",
    "merge_zone",
    "run_scenario",
    "sumo_args",
    "sumo_binary",
    "write_routes",
    "write_scenario_files",
    "write_sumocfg",
    "write_vtypes",
]
