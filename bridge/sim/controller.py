"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.drivers._controllers`;
import them from :mod:`bridge.sim.drivers`.
"""

from bridge.sim.drivers._controllers import ACTION_MODES as ACTION_MODES
from bridge.sim.drivers._controllers import HISTORY_LEVELS as HISTORY_LEVELS
from bridge.sim.drivers._controllers import LEVEL_MODES as LEVEL_MODES
from bridge.sim.drivers._controllers import LF_FOLLOWERS as LF_FOLLOWERS
from bridge.sim.drivers._controllers import ConstantController as ConstantController
from bridge.sim.drivers._controllers import Controller as Controller
from bridge.sim.drivers._controllers import LevelBelief as LevelBelief
from bridge.sim.drivers._controllers import Observation as Observation
from bridge.sim.drivers._controllers import QlkController as QlkController
from bridge.sim.drivers._controllers import ScriptedController as ScriptedController
from bridge.sim.drivers._controllers import TimePolicyController as TimePolicyController
from bridge.sim.drivers._controllers import check_level_switch as check_level_switch
from bridge.sim.drivers._controllers import choose_action as choose_action
