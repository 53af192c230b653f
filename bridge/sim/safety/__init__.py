"""The safety layer: bounds a learned pair's commands by the traffic other than the partner.

:func:`bound_pair` is the entry point: it takes the pair's commanded speeds and the
merger's lateral target (:class:`PairCommand`) and returns them bounded, with the overrides
it made (:func:`log_fields` turns them into the ``steps.csv`` columns). The rules, in
full, are in :func:`bound_pair`'s module; the follow and rear bounds, the drift rules, the
partner's rules, the footprints of the cars around the pair (:class:`FrameCar`) and the
SUMO drivers who lost sight of a pair car (:class:`SightAssist`) are its private modules.
Nothing here imports SUMO; every function receives the connection.
"""

from bridge.sim.safety._frame_cars import (
    CONTROLLED_SPEED_MODE,
    FrameCar,
    SumoNumbers,
    band,
    swept,
    turned,
)
from bridge.sim.safety._override_log import Override, PairCommand, log_fields
from bridge.sim.safety._pair_bounds import bound_pair
from bridge.sim.safety._sight_assist import Assist, SightAssist, blind_assists

__all__ = [
    "CONTROLLED_SPEED_MODE",
    "Assist",
    "FrameCar",
    "Override",
    "PairCommand",
    "SightAssist",
    "SumoNumbers",
    "band",
    "blind_assists",
    "bound_pair",
    "log_fields",
    "swept",
    "turned",
]
