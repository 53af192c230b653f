"""The old flat path of :mod:`bridge.sim.engine._sumo_connection`: a re-export for the modules not yet moved.

Import from :mod:`bridge.sim.engine` instead; this module goes once nothing imports it.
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
