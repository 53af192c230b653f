"""SUMO co-simulation, traffic data and pipeline of qlk-sumo.

Nothing here imports SUMO at import time: the SUMO connection is created in
one place (``bridge.sim.connection``) and passed in.
"""

__all__: list[str] = []
