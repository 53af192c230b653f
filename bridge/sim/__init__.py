"""Co-simulation bridge: learned ql-k drivers take over merge pairs in SUMO (libsumo/traci).

:func:`run_simulation` runs one :class:`SimulationJob` (what ``qlk-sumo simulate`` runs):
a saved model drives the merge pairs of recorded interactions (replay) or of live traffic,
and the run's logs are written. :class:`LearnedDrivers` puts the same drivers into a
simulation the user owns (a step listener); :func:`analyse_run`, :func:`table_one` and
:func:`write_table_one` score runs (``qlk-sumo analyse``). :func:`open_sumo` is the one
place libsumo or traci is started; nothing here imports SUMO at import time.

The subpackages, each with its own public face:

* :mod:`bridge.sim.engine`: the connection, the step loop (:class:`~bridge.sim.engine.CoSimEngine`),
  taking over, inserting and releasing pairs, the run's logs;
* :mod:`bridge.sim.safety`: the safety layer that bounds a learned pair's step
  (:func:`~bridge.sim.safety.bound_pair`);
* :mod:`bridge.sim.drivers`: the controllers (ql-k, PR2, LF, SUMO's own) and the saved
  models they come from;
* :mod:`bridge.sim.scoring`: the scores of a run and Table I.

Modules with a leading underscore are private to :mod:`bridge.sim`: the subpackages import
each other's modules directly, the rest of the project uses the public faces.
"""

from typing import Any

from bridge.sim import engine
from bridge.sim.engine import SumoConnection, SumoError, open_sumo

from bridge.sim.drivers import DriverModel, load_driver_model, make_factory  # isort: skip
from bridge.sim.jobs import SimulationJob, run_simulation
from bridge.sim.scoring import analyse_run, table_one, write_table_one

__all__ = [
    "DriverModel",
    "LearnedDrivers",
    "SimulationJob",
    "SumoConnection",
    "SumoError",
    "analyse_run",
    "load_driver_model",
    "make_factory",
    "open_sumo",
    "run_simulation",
    "table_one",
    "write_table_one",
]


def __getattr__(name: str) -> Any:
    """``LearnedDrivers``, :mod:`bridge.sim.engine`'s (imported on use)."""
    if name != "LearnedDrivers":
        raise AttributeError(f"module 'bridge.sim' has no attribute {name!r}")
    return engine.LearnedDrivers
