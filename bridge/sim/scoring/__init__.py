"""Scores of co-simulation runs: likelihoods, trajectory and decision similarity, Table I.

:func:`analyse_run` scores one run directory against the recorded interactions it
replayed; :func:`table_one` and :func:`write_table_one` gather the runs into the paper's
Table I (columns :data:`TABLE_COLUMNS`, standard errors :data:`SE_COLUMNS`, the history
protocol's :data:`PROTOCOL_COLUMNS`); :func:`majority_row` is the trivial baseline and
:func:`interaction_loglik` one interaction's log-likelihood under a model.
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

__all__ = [
    "PROTOCOL_COLUMNS",
    "SE_COLUMNS",
    "TABLE_COLUMNS",
    "analyse_run",
    "interaction_loglik",
    "majority_row",
    "table_one",
    "write_table_one",
]
