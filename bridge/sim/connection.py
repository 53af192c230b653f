"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._sumo_connection`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._sumo_connection import CONNECTIONS as CONNECTIONS
from bridge.sim.engine._sumo_connection import GUI_BINARY_ENV as GUI_BINARY_ENV
from bridge.sim.engine._sumo_connection import ConnectionKind as ConnectionKind
from bridge.sim.engine._sumo_connection import SumoConnection as SumoConnection
from bridge.sim.engine._sumo_connection import SumoError as SumoError
from bridge.sim.engine._sumo_connection import attach as attach
from bridge.sim.engine._sumo_connection import check_args as check_args
from bridge.sim.engine._sumo_connection import gui_binary as gui_binary
from bridge.sim.engine._sumo_connection import open_sumo as open_sumo
