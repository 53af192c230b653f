"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._replay_pairs`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._replay_pairs import load_recorded_pairs as load_recorded_pairs
from bridge.sim.engine._replay_pairs import recorded_tracks as recorded_tracks
from bridge.sim.engine._replay_pairs import schedule as schedule
