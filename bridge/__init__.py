"""SUMO co-simulation, traffic data and pipeline of qlk-sumo.

Nothing here imports SUMO at import time: the SUMO connection is created in
one place (``bridge.sim.engine``) and passed in.

Public entry points for a user's own code:

* :class:`LearnedDrivers` (``bridge.sim.engine``): learned drivers as a step listener
  of the user's traci / libsumo simulation;
* ``bridge.env.parallel_env(**options)``: a PettingZoo ``ParallelEnv`` of the SUMO merge.
"""

__all__ = ["LearnedDrivers"]


def __getattr__(name: str) -> object:
    if name == "LearnedDrivers":  # lazy: importing bridge stays cheap and SUMO-free
        from bridge.sim.engine import LearnedDrivers

        return LearnedDrivers
    raise AttributeError(f"module 'bridge' has no attribute {name!r}")
