"""The co-simulation engine: SUMO's connection, the step loop and what it reads and writes.

:class:`CoSimEngine` steps the controlled pairs once per SUMO step (insert the replay pairs
due, take over the live pairs that formed, observe, decide, bound, apply and log each pair,
release the pairs whose interaction ended); :func:`run_cosim` is the loop over it on an
open connection, :class:`LearnedDrivers` runs it from a step listener of a simulation the
user owns. :func:`open_sumo` is the one place libsumo or traci is started. The run's
settings, a pair's controllers and the result are :class:`CoSimSettings`,
:class:`PairControl` and :class:`CoSimResult`; :func:`write_run` writes ``steps.csv``,
``interactions.csv`` and ``run.json``; :func:`ssm_args`, :func:`read_ssm_log`,
:func:`ssm_rows` and :func:`pair_measures` give SUMO's surrogate safety measures of a run
(``ssm.csv``, ``ssm_pairs.csv``). The modules with a leading underscore are private
to :mod:`bridge.sim`.
"""

from typing import Any

from bridge.sim.engine._cosim_engine import CoSimEngine, run_cosim
from bridge.sim.engine._gui_paint import paint
from bridge.sim.engine._merge_pairs import CarState, MergeFrame, PairSpec, RecordedTrack
from bridge.sim.engine._outlines import Outline, colliding_pairs, outlines_overlap
from bridge.sim.engine._replay_pairs import load_recorded_pairs, recorded_tracks
from bridge.sim.engine._run_logs import (
    RUN_FILES,
    log_csv,
    portable_path,
    read_run_json,
    write_run,
)
from bridge.sim.engine._ssm import (
    PAIR_COLUMNS,
    SSM_COLUMNS,
    SSM_FILES,
    SSM_MEASURES,
    SSM_RANGE,
    SSM_THRESHOLDS,
    merge_pet,
    pair_measures,
    read_ssm_log,
    ssm_args,
    ssm_rows,
)
from bridge.sim.engine._sumo_connection import (
    CONNECTIONS,
    SumoConnection,
    SumoError,
    attach,
    gui_binary,
    open_sumo,
)
from bridge.sim.runinfo import (
    MODES,
    ControllerFactory,
    CoSimResult,
    CoSimSettings,
    PairControl,
    step_columns,
)

__all__ = [
    "CONNECTIONS",
    "MODES",
    "PAIR_COLUMNS",
    "RUN_FILES",
    "SSM_COLUMNS",
    "SSM_FILES",
    "SSM_MEASURES",
    "SSM_RANGE",
    "SSM_THRESHOLDS",
    "CarState",
    "CoSimEngine",
    "CoSimResult",
    "CoSimSettings",
    "ControllerFactory",
    "LearnedDrivers",
    "MergeFrame",
    "Outline",
    "PairControl",
    "PairSpec",
    "RecordedTrack",
    "SumoConnection",
    "SumoError",
    "attach",
    "colliding_pairs",
    "gui_binary",
    "load_recorded_pairs",
    "log_csv",
    "merge_pet",
    "open_sumo",
    "outlines_overlap",
    "pair_measures",
    "paint",
    "portable_path",
    "read_run_json",
    "read_ssm_log",
    "recorded_tracks",
    "run_cosim",
    "ssm_args",
    "ssm_rows",
    "step_columns",
    "write_run",
]


def __getattr__(name: str) -> Any:
    if name == "LearnedDrivers":  # lazy: it subclasses traci's StepListener
        from bridge.sim.engine._step_listener import LearnedDrivers

        return LearnedDrivers
    raise AttributeError(f"module 'bridge.sim.engine' has no attribute {name!r}")
