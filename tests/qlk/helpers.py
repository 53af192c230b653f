"""Small random games and finite-difference helpers for the qlk tests."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from qlk.game import Game


def random_game(
    rng: np.random.Generator,
    *,
    n_states: int = 6,
    n_actions: tuple[int, ...] = (2, 3),
    n_features: tuple[int, ...] | None = None,
    n_terminal: int = 1,
    gamma: float = 0.8,
    positive: bool = False,
) -> Game:
    """A random deterministic game: random next_state table, terminal set and features.

    ``positive=True`` draws features in [0.5, 1.5] (for the p-norm, with positive weights).
    """
    n_agents = len(n_actions)
    if n_features is None:
        n_features = (2,) * n_agents
    next_state = rng.integers(0, n_states, size=(n_states, *n_actions))
    terminal = np.zeros(n_states, dtype=bool)
    terminal[rng.choice(n_states, size=n_terminal, replace=False)] = True
    if positive:
        feats = tuple(rng.uniform(0.5, 1.5, size=(n_states, f)) for f in n_features)
    else:
        feats = tuple(rng.normal(size=(n_states, f)) for f in n_features)
    stationary = tuple(int(rng.integers(0, a)) for a in n_actions)
    return Game(
        next_state=next_state,
        terminal=terminal,
        features=feats,
        gamma=gamma,
        stationary_actions=stationary,
        name="random",
    )


def central_diff(
    f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, h: float = 1e-5
) -> np.ndarray:
    """Central finite differences: ``out[..., j] = (f(x + h e_j) - f(x - h e_j)) / 2h``."""
    cols = []
    for j in range(x.size):
        e = np.zeros_like(x)
        e[j] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def max_rel_error(analytic: np.ndarray, numeric: np.ndarray, floor: float = 1e-3) -> float:
    """Max of ``|a - n| / max(|a|, |n|, floor)`` (the floor guards against 0/0)."""
    analytic = np.asarray(analytic)
    numeric = np.asarray(numeric)
    scale = np.maximum(np.maximum(np.abs(analytic), np.abs(numeric)), floor)
    return float(np.max(np.abs(analytic - numeric) / scale))
