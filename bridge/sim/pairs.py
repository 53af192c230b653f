"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._merge_pairs`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._merge_pairs import CarState as CarState
from bridge.sim.engine._merge_pairs import MergeFrame as MergeFrame
from bridge.sim.engine._merge_pairs import PairSpec as PairSpec
from bridge.sim.engine._merge_pairs import RecordedTrack as RecordedTrack
from bridge.sim.engine._merge_pairs import find_live_pairs as find_live_pairs
from bridge.sim.engine._merge_pairs import grid_box as grid_box
from bridge.sim.engine._merge_pairs import insert_car as insert_car
from bridge.sim.engine._merge_pairs import lane_end_s as lane_end_s
from bridge.sim.engine._merge_pairs import live_pairs_by_lane as live_pairs_by_lane
from bridge.sim.engine._merge_pairs import pair_spec as pair_spec
from bridge.sim.engine._merge_pairs import target_on_centre as target_on_centre
