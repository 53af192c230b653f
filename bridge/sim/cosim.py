"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._cosim_engine`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._cosim_engine import MODES as MODES
from bridge.sim.engine._cosim_engine import ControllerFactory as ControllerFactory
from bridge.sim.engine._cosim_engine import CoSimEngine as CoSimEngine
from bridge.sim.engine._cosim_engine import CoSimResult as CoSimResult
from bridge.sim.engine._cosim_engine import CoSimSettings as CoSimSettings
from bridge.sim.engine._cosim_engine import PairControl as PairControl
from bridge.sim.engine._cosim_engine import run_cosim as run_cosim
from bridge.sim.engine._cosim_engine import step_columns as step_columns
