"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.scoring._run_scores`;
import them from :mod:`bridge.sim.scoring`.
"""

from bridge.sim.scoring._run_scores import ALGORITHM_ORDER as ALGORITHM_ORDER
from bridge.sim.scoring._run_scores import ANALYSIS_COLUMNS as ANALYSIS_COLUMNS
from bridge.sim.scoring._run_scores import PROTOCOL_COLUMNS as PROTOCOL_COLUMNS
from bridge.sim.scoring._run_scores import SE_COLUMNS as SE_COLUMNS
from bridge.sim.scoring._run_scores import TABLE_COLUMNS as TABLE_COLUMNS
from bridge.sim.scoring._run_scores import analyse_run as analyse_run
from bridge.sim.scoring._run_scores import decision_scores as decision_scores
from bridge.sim.scoring._run_scores import history_steps as history_steps
from bridge.sim.scoring._run_scores import interaction_loglik as interaction_loglik
from bridge.sim.scoring._run_scores import majority_row as majority_row
from bridge.sim.scoring._run_scores import standard_errors as standard_errors
from bridge.sim.scoring._run_scores import table_one as table_one
from bridge.sim.scoring._run_scores import write_table_one as write_table_one
