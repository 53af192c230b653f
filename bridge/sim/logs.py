"""A re-export at the old flat path, for the modules not yet moved to the subpackages.

The names live in :mod:`bridge.sim.engine._run_logs`;
import them from :mod:`bridge.sim.engine`.
"""

from bridge.sim.engine._run_logs import INTERACTION_COLUMNS as INTERACTION_COLUMNS
from bridge.sim.engine._run_logs import RUN_FILES as RUN_FILES
from bridge.sim.engine._run_logs import csv_text as csv_text
from bridge.sim.engine._run_logs import portable_path as portable_path
from bridge.sim.engine._run_logs import read_run_json as read_run_json
from bridge.sim.engine._run_logs import write_atomic_files as write_atomic_files
from bridge.sim.engine._run_logs import write_run as write_run
