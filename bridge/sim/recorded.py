"""The old flat path of :mod:`bridge.sim.engine._replay_pairs`: a re-export for the modules not yet moved.

Import from :mod:`bridge.sim.engine` instead; this module goes once nothing imports it.
"""

from bridge.sim.engine._replay_pairs import load_recorded_pairs as load_recorded_pairs
from bridge.sim.engine._replay_pairs import recorded_tracks as recorded_tracks
from bridge.sim.engine._replay_pairs import schedule as schedule
