"""SUMO scenarios shipped with qlk-sumo and the Lanelet2-to-SUMO converter.

Nothing here looks SUMO or lanelet2 up at import time; they are imported inside functions.

- ``get("dr_chn_merging_zs")`` / ``get("plain_onramp")`` / ``get(FOLDER or NAME)`` of a folder
  written by ``write_scenario`` (``qlk-sumo scenario new``) -> :class:`Scenario` (paths: net,
  routes, vtypes, sumocfg).
- ``list_merges(net_path)`` -> every forced merge of any SUMO network (:class:`Merge`: id, kind
  ``lane_end`` / ``lane_drop`` / ``on_ramp`` / ``zipper``, ending and target lanes).
- ``merge_zone(net_path, merge_id=ID)`` / ``Scenario.merge_zone(merge_id=ID)`` ->
  :class:`MergeZone` with ``to_merge_frame(x, y) -> (s, lat, lane_id)`` and
  ``from_merge_frame(s, lat) -> (x, y, heading)``.
- ``sumo_args(get(), seed=1)`` -> the command line for libsumo/traci; ``write_routes(...)``
  rewrites the background demand.
"""

from sumo_scenarios.demand import (
    CONTROLLED_VTYPE,
    HUMAN_VTYPE,
    scenario_streams,
    sumo_args,
    sumo_binary,
    write_demand,
    write_routes,
    write_scenario_files,
    write_sumocfg,
    write_vtypes,
)
from sumo_scenarios.lanelet2sumo import BuildResult, build_network, build_plain_network
from sumo_scenarios.lanelet_map import LaneletGeom, load_lanelets
from sumo_scenarios.merge_zone import (
    LaneGeometry,
    MergeZone,
    find_lane_drops,
    list_merges,
    merge_zone,
)
from sumo_scenarios.merges import KINDS, Merge, find_merges
from sumo_scenarios.netcheck import NetCheck, check_net
from sumo_scenarios.new_scenario import write_experiment, write_scenario
from sumo_scenarios.plain_onramp import build_plain_onramp
from sumo_scenarios.registry import SCENARIOS, Scenario, get
from sumo_scenarios.runcheck import RunStats, run_scenario

__all__ = [
    "CONTROLLED_VTYPE",
    "HUMAN_VTYPE",
    "KINDS",
    "SCENARIOS",
    "BuildResult",
    "LaneGeometry",
    "LaneletGeom",
    "Merge",
    "MergeZone",
    "NetCheck",
    "RunStats",
    "Scenario",
    "build_network",
    "build_plain_network",
    "build_plain_onramp",
    "check_net",
    "find_lane_drops",
    "find_merges",
    "get",
    "list_merges",
    "load_lanelets",
    "merge_zone",
    "run_scenario",
    "scenario_streams",
    "sumo_args",
    "sumo_binary",
    "write_demand",
    "write_experiment",
    "write_routes",
    "write_scenario",
    "write_scenario_files",
    "write_sumocfg",
    "write_vtypes",
]
