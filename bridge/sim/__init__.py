"""Co-simulation bridge: learned ql-k drivers take over merge pairs in SUMO (libsumo/traci).

Entry points: :func:`run_simulation` (one ``qlk-sumo simulate`` job),
:class:`LearnedDrivers` (a step listener for the user's own simulation) and
:func:`analyse_run` / :func:`table_one` (``qlk-sumo analyse``). Nothing here imports SUMO
at import time; :func:`open_sumo` is the one place libsumo or traci is started.
"""

from typing import Any

from bridge.sim.analysis import analyse_run, table_one, write_table_one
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
from bridge.sim.cosim import run_cosim
from bridge.sim.drivers import DriverModel, load_driver_model, make_factory
from bridge.sim.jobs import SimulationJob, run_simulation, simulate
from bridge.sim.lf import LfController
from bridge.sim.pairs import CarState, PairSpec, RecordedTrack
from bridge.sim.runinfo import CoSimResult, CoSimSettings, PairControl

__all__ = [
    "CarState",
    "CoSimResult",
    "CoSimSettings",
    "ConstantController",
    "Controller",
    "DriverModel",
    "LearnedDrivers",
    "LevelBelief",
    "LfController",
    "Observation",
    "Outline",
    "PairControl",
    "PairSpec",
    "QlkController",
    "RecordedTrack",
    "ScriptedController",
    "SimulationJob",
    "SumoConnection",
    "SumoError",
    "TimePolicyController",
    "analyse_run",
    "colliding_pairs",
    "load_driver_model",
    "make_factory",
    "open_sumo",
    "outlines_overlap",
    "run_cosim",
    "run_simulation",
    "simulate",
    "table_one",
    "write_table_one",
]


def __getattr__(name: str) -> Any:
    if name == "LearnedDrivers":  # lazy: it subclasses traci's StepListener
        from bridge.sim.listener import LearnedDrivers

        return LearnedDrivers
    raise AttributeError(f"module 'bridge.sim' has no attribute {name!r}")
