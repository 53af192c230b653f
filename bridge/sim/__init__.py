"""Co-simulation bridge: learned ql-k drivers take over merge pairs in SUMO (libsumo/traci)."""

from bridge.sim.collision import Outline, colliding_pairs, outlines_overlap
from bridge.sim.connection import SumoConnection, SumoError, open_sumo
from bridge.sim.controller import (
    ConstantController,
    Controller,
    LevelBelief,
    Observation,
    QlkController,
    ScriptedController,
    TimePolicyController,
)
from bridge.sim.cosim import CoSimResult, CoSimSettings, PairControl, run_cosim
from bridge.sim.pairs import CarState, PairSpec, RecordedTrack

__all__ = [
    "CarState",
    "CoSimResult",
    "CoSimSettings",
    "ConstantController",
    "Controller",
    "LevelBelief",
    "Observation",
    "Outline",
    "PairControl",
    "PairSpec",
    "QlkController",
    "RecordedTrack",
    "ScriptedController",
    "SumoConnection",
    "SumoError",
    "TimePolicyController",
    "colliding_pairs",
    "open_sumo",
    "outlines_overlap",
    "run_cosim",
]
