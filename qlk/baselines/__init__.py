"""Baselines of the paper, with the same features and optimiser as ql-k IRL.

* PR2-MaxEnt IRL (:mod:`qlk.baselines.pr2`): every agent at reasoning depth 1, eq. 1.
* LF-MaxEnt IRL (:mod:`qlk.baselines.lf`): leader/follower roles fixed a priori.
"""

from qlk.baselines.lf import LFResult, lf_objective, merge_leader, pacman_leader
from qlk.baselines.pr2 import PR2_LEVEL, pr2_levels, pr2_objective

__all__ = [
    "PR2_LEVEL",
    "LFResult",
    "lf_objective",
    "merge_leader",
    "pacman_leader",
    "pr2_levels",
    "pr2_objective",
]
