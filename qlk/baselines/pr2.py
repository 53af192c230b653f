"""PR2-MaxEnt IRL: every agent reasons exactly one level deep (no latent levels).

The baseline of Tian, Tomizuka and Sun (IROS 2021) built on probabilistic recursive
reasoning: each agent is a quantal ql-1 agent that best-responds to the others' ql-0
(reflexive) policies, and the weights maximise the plain log-likelihood (eq. 1)
``sum_xi sum_t sum_i log pi_i^1(a_t^i | s_t)``. It is the core objective with fixed
levels (:func:`qlk.objective.objective` with ``fixed_levels = (1, ..., 1)``), so its
gradient is the core's exact gradient (eq. 6-7) without the posterior terms.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qlk.demonstration import Demonstration
from qlk.game import Game
from qlk.hierarchy import Hierarchy, QLKSettings
from qlk.objective import ObjectiveResult, objective

__all__ = ["PR2_LEVEL", "pr2_levels", "pr2_objective"]

PR2_LEVEL = 1
"""The reasoning depth of every PR2 agent."""


def pr2_levels(n_agents: int) -> tuple[int, ...]:
    """The fixed levels ``(1, ..., 1)`` of PR2-MaxEnt."""
    return (PR2_LEVEL,) * n_agents


def pr2_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    gradients: bool = True,
    warm: Hierarchy | None = None,
    validate: bool = True,
) -> ObjectiveResult:
    """PR2-MaxEnt log-likelihood (eq. 1, every agent at level 1) and its exact gradient."""
    return objective(
        game, theta, demos, settings, gradients=gradients, warm=warm,
        fixed_levels=pr2_levels(game.n_agents), validate=validate,
    )  # fmt: skip
