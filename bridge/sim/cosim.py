"""The old flat path of :mod:`bridge.sim.engine._cosim_engine`: a re-export for the modules not yet moved.

Import from :mod:`bridge.sim.engine` instead; this module goes once nothing imports it.
"""

from bridge.sim.engine._cosim_engine import MODES as MODES
from bridge.sim.engine._cosim_engine import ControllerFactory as ControllerFactory
from bridge.sim.engine._cosim_engine import CoSimEngine as CoSimEngine
from bridge.sim.engine._cosim_engine import CoSimResult as CoSimResult
from bridge.sim.engine._cosim_engine import CoSimSettings as CoSimSettings
from bridge.sim.engine._cosim_engine import PairControl as PairControl
from bridge.sim.engine._cosim_engine import run_cosim as run_cosim
from bridge.sim.engine._cosim_engine import step_columns as step_columns
