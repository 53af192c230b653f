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
each other's modules directly, the rest of the project uses the public faces. The names are
imported on first use (:mod:`bridge._lazy`), so importing one module of the package (say
:mod:`bridge.sim.driver_settings`) does not import the rest.
"""

from typing import TYPE_CHECKING

from bridge._lazy import lazy_face

if TYPE_CHECKING:
    from bridge.sim.drivers import DriverModel, load_driver_model, make_factory
    from bridge.sim.engine import LearnedDrivers, SumoConnection, SumoError, open_sumo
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

__getattr__, __dir__ = lazy_face(__name__, {
    "engine": "bridge.sim.engine",
    "DriverModel": "bridge.sim.drivers", "load_driver_model": "bridge.sim.drivers",
    "make_factory": "bridge.sim.drivers",
    "LearnedDrivers": "bridge.sim.engine", "SumoConnection": "bridge.sim.engine",
    "SumoError": "bridge.sim.engine", "open_sumo": "bridge.sim.engine",
    "SimulationJob": "bridge.sim.jobs", "run_simulation": "bridge.sim.jobs",
    "analyse_run": "bridge.sim.scoring", "table_one": "bridge.sim.scoring",
    "write_table_one": "bridge.sim.scoring",
})  # fmt: skip
