"""The old flat path of :mod:`bridge.sim.engine._gui_paint`: a re-export for the modules not yet moved.

Import from :mod:`bridge.sim.engine` instead; this module goes once nothing imports it.
"""

from bridge.sim.engine._gui_paint import RELEASED_COLOUR as RELEASED_COLOUR
from bridge.sim.engine._gui_paint import ROLE_COLOURS as ROLE_COLOURS
from bridge.sim.engine._gui_paint import colour_of as colour_of
from bridge.sim.engine._gui_paint import paint as paint
