"""The backend seam: one function, ``solve_level``, does the ql-k hot loop.

A backend is any object (usually a module) with a :func:`solve_level` of the signature
of :class:`Backend`. The reference implementation is :mod:`benchmarks._baseline.backends.reference`;
choose one with :func:`benchmarks._baseline.backends.get_backend`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np

from qlk.smoothmax import SmoothMax

__all__ = ["Backend", "LevelSolution"]


@dataclass(frozen=True, eq=False)
class LevelSolution:
    """Result of one level's value iteration (paper eq. 3) and forward gradient (eq. 6-7)."""

    q: np.ndarray
    """Action values ``q[s, a]`` of the reasoning agent (rows of terminal states are 0)."""
    dq: np.ndarray | None
    """Forward gradient ``dq[s, a, w] = dQ[s, a] / d theta[w]``, or ``None`` if not asked."""
    sweeps: int
    """Jacobi sweeps done (value sweeps plus gradient sweeps)."""
    residual: float
    """Final ``max |Q_new - Q|`` (and of ``dQ`` when gradients were computed: the larger)."""


class Backend(Protocol):
    """What a backend provides (see :func:`benchmarks._baseline.backends.reference.solve_level`)."""

    def solve_level(
        self,
        next_state: np.ndarray,
        reward: np.ndarray,
        cont: np.ndarray,
        pi_others: np.ndarray,
        *,
        gamma: float,
        smooth: SmoothMax,
        tol: float = 1e-10,
        max_sweeps: int = 10_000,
        q_init: np.ndarray | None = None,
        dreward: np.ndarray | None = None,
        dpi_others: np.ndarray | None = None,
        dq_init: np.ndarray | None = None,
    ) -> LevelSolution:
        """Solve one ql-k level; see :func:`benchmarks._baseline.backends.reference.solve_level`."""
        ...
