"""The drivers of a controlled pair: ql-k, PR2-MaxEnt, LF-MaxEnt and SUMO's own.

A :class:`Controller` chooses one car's merge-game action from an :class:`Observation`
each step; :class:`QlkController` (ql-k and PR2 levels, online and belief levels with a
:class:`LevelBelief`), :class:`LfController` (LF-MaxEnt leader and follower),
:class:`TimePolicyController`, :class:`ScriptedController` and
:class:`ConstantController` are the kinds; a :class:`LevelChain` makes a ql-k driver of
an assigned level change level during the interaction. :func:`load_driver_model` rebuilds a saved
model's game and solves it once; :func:`make_factory` turns it into the engine's
:data:`~bridge.sim.engine.ControllerFactory` (:func:`sumo_factory`: SUMO drives the pairs).
:func:`record_with_drivers` records SUMO traffic in which known ql-k drivers drive the merge
pairs (ground truth for recovery).
"""

from bridge.sim.drivers._controllers import (
    ACTION_MODES,
    HISTORY_LEVELS,
    LEVEL_MODES,
    LF_FOLLOWERS,
    ConstantController,
    Controller,
    LevelBelief,
    LevelChain,
    Observation,
    QlkController,
    ScriptedController,
    TimePolicyController,
    check_level_switch,
)
from bridge.sim.drivers._driven_recording import (
    controlled_pairs_table,
    controlled_steps_table,
    record_with_drivers,
)
from bridge.sim.drivers._driver_models import (
    DriverModel,
    history_posterior,
    load_driver_model,
    make_factory,
    sumo_factory,
)
from bridge.sim.drivers._lf_closed_loop import LfController

__all__ = [
    "ACTION_MODES",
    "HISTORY_LEVELS",
    "LEVEL_MODES",
    "LF_FOLLOWERS",
    "ConstantController",
    "Controller",
    "DriverModel",
    "LevelBelief",
    "LevelChain",
    "LfController",
    "Observation",
    "QlkController",
    "ScriptedController",
    "TimePolicyController",
    "check_level_switch",
    "controlled_pairs_table",
    "controlled_steps_table",
    "history_posterior",
    "load_driver_model",
    "make_factory",
    "record_with_drivers",
    "sumo_factory",
]
