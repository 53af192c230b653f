"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._gui_paint`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._gui_paint import RELEASED_COLOUR as RELEASED_COLOUR
from bridge.sim.engine._gui_paint import ROLE_COLOURS as ROLE_COLOURS
from bridge.sim.engine._gui_paint import colour_of as colour_of
from bridge.sim.engine._gui_paint import paint as paint
