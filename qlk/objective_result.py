"""What an IRL objective evaluation returns, and the check of its demonstrations.

:class:`ObjectiveResult` is shared by the fixed-level objective (eq. 2,
:mod:`qlk.objective`) and the Markov-level one (:mod:`qlk.markov_objective`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qlk.demonstration import Demonstration, validate_demonstration
from qlk.game import Game
from qlk.hierarchy import Hierarchy

__all__ = ["ObjectiveResult", "check_demos"]


@dataclass(frozen=True, eq=False)
class ObjectiveResult:
    """Value and gradient of the objective at one weight vector."""

    value: float
    """Expected log-likelihood (eq. 2), or the plain log-likelihood (eq. 1) with fixed levels."""
    grad: np.ndarray | None
    """``d value / d theta[w]`` (``[W]``), or ``None``."""
    marginal_loglik: float
    """``sum_xi log sum_kbar P(xi | w, kbar) P(kbar)`` (equals ``value`` with fixed levels)."""
    posterior: np.ndarray
    """Final level posteriors ``posterior[d, i, k]`` (one-hot with fixed levels)."""
    loglik: np.ndarray
    """``loglik[d, i, k] = sum_t log pi_i^{K[k]}(a_t^i | s_t)``."""
    levels: tuple[int, ...]
    """The level set the ``k`` axis indexes."""
    hierarchy: Hierarchy
    """The solved hierarchy (pass as ``warm=`` to the next evaluation)."""
    n_transitions: int
    """Total number of transitions over all demonstrations."""
    level_switch: np.ndarray | None = None
    """Switch probabilities ``rho[i]`` of the Markov level model (:mod:`qlk.markov_objective`),
    or ``None`` (levels fixed along each demonstration, the paper's model)."""
    grad_level_switch: np.ndarray | None = None
    """``d value / d rho[i]`` (Markov level model with gradients), or ``None``."""
    step_posteriors: tuple[np.ndarray, ...] = ()
    """Markov level model: smoothed posteriors ``step_posteriors[d][t, i, k]``; else empty."""
    criterion: str = "expected"
    """What ``value`` is: ``"expected"`` (eq. 2, generalised under Markov levels),
    ``"marginal"`` (the marginal log-likelihood) or ``"loglik"`` (eq. 1, fixed levels)."""


def check_demos(game: Game, demos: Sequence[Demonstration], validate: bool) -> None:
    """Refuse an empty list, a non-demonstration or (with ``validate``) an invalid one."""
    if len(demos) == 0:
        raise ValueError("demos: expected at least one demonstration")
    for d, demo in enumerate(demos):
        if not isinstance(demo, Demonstration):
            raise TypeError(f"demos[{d}]: expected a Demonstration, got {type(demo).__name__}")
        if validate:
            try:
                validate_demonstration(game, demo)
            except ValueError as exc:
                raise ValueError(f"demos[{d}]: {exc}") from exc
