"""The level chain: how an agent's ql-k level moves between steps, and its checks.

Each agent's level follows a Markov chain on the level set K (``transition[i, k, l]`` =
``P(k_{t+1} = K[l] | k_t = K[k])``): :func:`switch_matrix` is the uniform-to-others chain
(stay with probability ``1 - rho_i``, else move to one of the other levels, uniformly), the
model the learner fits; :func:`check_transition` accepts any row-stochastic matrix.
:func:`sample_level_path` draws a path of the chain; :func:`resolve_level_switch` reads a
learner's ``level_switch`` setting. The inference over the chain (filter, smoother,
likelihood) is :mod:`qlk.level_dynamics`. Plain numpy, no other part of the project.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

__all__ = [
    "LevelSwitchPlan",
    "RHO_MAX",
    "check_level_switch",
    "check_transition",
    "resolve_level_switch",
    "sample_level_path",
    "switch_matrix",
    "switch_matrix_derivative",
]

RHO_MAX = 0.999
"""Upper bound of a learned switch probability (the chain must keep a positive diagonal)."""


def check_level_switch(
    value: float | Sequence[float] | np.ndarray, n_agents: int, name: str = "level_switch"
) -> np.ndarray:
    """Switch probabilities ``rho[i]`` in ``[0, 1)``, one per agent (a number is shared).

    Raises:
        ValueError: a non-number, a value outside ``[0, 1)`` or the wrong count, naming ``name``.
    """
    if isinstance(value, bool | str):
        raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}")
    try:
        rho = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}") from None
    if rho.ndim == 0:
        rho = np.full(n_agents, float(rho))
    if rho.shape != (n_agents,):
        raise ValueError(f"{name}: expected one probability or {n_agents}, got {value!r}")
    if not np.all(np.isfinite(rho) & (rho >= 0) & (rho < 1)):
        raise ValueError(f"{name}: expected probabilities in [0, 1), got {rho.tolist()}")
    return rho


def switch_matrix(rho: np.ndarray | Sequence[float], n_levels: int) -> np.ndarray:
    """``transition[i, k, l]`` of the uniform-to-others chain (module doc) for ``rho[i]``.

    With one level the chain is ``[[1]]`` whatever ``rho``.
    """
    r = np.asarray(rho, dtype=np.float64).reshape(-1)
    eye = np.eye(n_levels)
    if n_levels == 1:
        return np.ones((r.size, 1, 1))
    off = (1.0 - eye) / (n_levels - 1)
    return (1.0 - r)[:, None, None] * eye + r[:, None, None] * off


def switch_matrix_derivative(n_levels: int) -> np.ndarray:
    """``dA[k, l] / d rho`` of :func:`switch_matrix` (the same for every agent and ``rho``)."""
    if n_levels == 1:
        return np.zeros((1, 1))
    eye = np.eye(n_levels)
    return -eye + (1.0 - eye) / (n_levels - 1)


def check_transition(
    transition: np.ndarray | Sequence[Sequence[float]],
    n_agents: int,
    n_levels: int,
    name: str = "transition",
) -> np.ndarray:
    """A transition ``[K, K]`` (shared) or ``[n, K, K]`` as ``transition[i, k, l]``.

    Raises:
        ValueError: wrong shape, negative or non-finite entries, rows not summing to 1 or a
            zero diagonal entry, naming ``name``.
    """
    a = np.asarray(transition, dtype=np.float64)
    if a.shape == (n_levels, n_levels):
        a = np.broadcast_to(a, (n_agents, n_levels, n_levels))
    if a.shape != (n_agents, n_levels, n_levels):
        raise ValueError(f"{name}: expected shape ({n_levels}, {n_levels}) or "
                         f"({n_agents}, {n_levels}, {n_levels}), got {a.shape}")  # fmt: skip
    if not np.all(np.isfinite(a) & (a >= 0)):
        raise ValueError(f"{name}: expected non-negative, finite probabilities")
    sums = a.sum(axis=2)
    if not np.allclose(sums, 1.0, rtol=0, atol=1e-9):
        raise ValueError(f"{name}: each row must sum to 1, got sums {sums.round(12).tolist()}")
    if np.any(np.einsum("ikk->ik", a) <= 0):
        raise ValueError(f"{name}: expected a positive probability of keeping each level")
    return np.array(a)


def sample_level_path(
    rng: np.random.Generator,
    first: Sequence[int],
    n_steps: int,
    level_switch: float | Sequence[float] | np.ndarray,
    levels: Sequence[int],
) -> np.ndarray:
    """Levels ``path[t, i]`` (values of K) of the uniform-to-others chain, ``t = 0..T-1``.

    Each step after the first, agent ``i`` leaves its level with probability ``rho[i]`` for
    one of the other levels of ``levels``, uniformly. No random number is drawn for an agent
    whose ``rho`` is 0.

    Raises:
        ValueError: a first level outside ``levels`` or a bad ``level_switch``.
    """
    levels = tuple(int(k) for k in levels)
    first = tuple(int(k) for k in first)
    rho = check_level_switch(level_switch, len(first))
    for i, k in enumerate(first):
        if k not in levels:
            raise ValueError(f"levels[{i}] = {k} is not in the level set {levels}")
    path = np.empty((int(n_steps), len(first)), dtype=np.int64)
    cur = list(first)
    for t in range(int(n_steps)):
        if t > 0:
            for i, r in enumerate(rho):
                if r > 0 and len(levels) > 1 and rng.random() < r:
                    others = [k for k in levels if k != cur[i]]
                    cur[i] = others[int(rng.integers(len(others)))]
        path[t] = cur
    return path


@dataclass(frozen=True, eq=False)
class LevelSwitchPlan:
    """How a learner treats the level dynamics (:func:`resolve_level_switch`)."""

    mode: str
    """``"off"`` (fixed levels, the paper's model), ``"fixed"`` (``rho`` given) or ``"learn"``."""
    rho: np.ndarray
    """``rho[i]``: the fixed values, or the initial ones when learning (zeros when off)."""
    index: np.ndarray
    """``index[i]``: the learned parameter agent ``i`` uses (all 0 for one shared ``rho``)."""

    @property
    def n_params(self) -> int:
        """Number of learned switch probabilities (0 unless learning)."""
        return int(self.index.max()) + 1 if self.mode == "learn" else 0


def resolve_level_switch(
    spec: float | Sequence[float] | str | None,
    n_agents: int,
    n_levels: int,
    *,
    init: float = 0.1,
    name: str = "level_switch",
) -> LevelSwitchPlan:
    """Read a learner's ``level_switch`` as a :class:`LevelSwitchPlan`.

    A number (or one per agent) fixes ``rho``; 0 is the fixed-level model; ``None`` or
    ``"learn"`` learns one ``rho`` per agent; ``"shared"`` learns one ``rho`` for all agents
    (started at ``init``).

    Raises:
        ValueError: an unknown string, a value outside ``[0, 1)``, or level dynamics with a
            single level (nothing to switch to), naming ``name``.
    """
    agents = np.arange(n_agents)
    if spec is None or isinstance(spec, str):
        if spec not in (None, "learn", "shared"):
            raise ValueError(f"{name}: expected a probability in [0, 1), None, 'learn' or "
                             f"'shared', got {spec!r}")  # fmt: skip
        index = agents if spec in (None, "learn") else np.zeros(n_agents, dtype=np.int64)
        plan = LevelSwitchPlan("learn", check_level_switch(init, n_agents, f"{name} init"), index)
    else:
        rho = check_level_switch(spec, n_agents, name)
        plan = LevelSwitchPlan("fixed" if np.any(rho > 0) else "off", rho, agents)
    if plan.mode != "off" and n_levels < 2:
        raise ValueError(f"{name}: the level set has one level; there is nothing to switch to")
    return plan
