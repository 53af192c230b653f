"""Scores of co-simulation runs: likelihoods, trajectory and decision similarity, Table I.

:func:`analyse_run` scores one run directory against the recorded interactions it
replayed; :func:`table_one` and :func:`write_table_one` gather the runs into the paper's
Table I (columns :data:`TABLE_COLUMNS`, standard errors :data:`SE_COLUMNS`, the history
protocol's :data:`PROTOCOL_COLUMNS`); :func:`majority_row` is the trivial baseline and
:func:`interaction_loglik` one interaction's log-likelihood under a model;
:func:`ssm_summary` gives a driver's surrogate safety measures (shares of interactions
with a TTC under 1.5 s and 3 s, median minimum TTC and PET at the merge, with intervals).
"""

from bridge.sim.scoring._run_scores import (
    PROTOCOL_COLUMNS,
    SE_COLUMNS,
    TABLE_COLUMNS,
    analyse_run,
    interaction_loglik,
    majority_row,
    table_one,
    write_table_one,
)
from bridge.sim.scoring._safety_measures import (
    SSM_SUMMARY_COLUMNS,
    median_interval,
    share_interval,
    ssm_summary,
)

__all__ = [
    "PROTOCOL_COLUMNS",
    "SE_COLUMNS",
    "SSM_SUMMARY_COLUMNS",
    "TABLE_COLUMNS",
    "analyse_run",
    "interaction_loglik",
    "majority_row",
    "median_interval",
    "share_interval",
    "ssm_summary",
    "table_one",
    "write_table_one",
]
