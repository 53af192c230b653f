"""Finite n-agent general-sum stochastic games with linear rewards.

A :class:`Game` is the data every algorithm of :mod:`qlk` works on. Index order
(used everywhere in the package):

* ``next_state[s, a_1, ..., a_n]``: the state reached from state ``s`` when agent
  ``i`` plays action ``a_i`` (deterministic transitions).
* ``terminal[s]``: ``True`` for absorbing states; nothing is earned after them.
* ``features[i][s, f]``: feature ``f`` of agent ``i`` in state ``s``.
* The reward of agent ``i`` for *entering* state ``s`` is ``R_i(s) = w_i . phi_i(s)``
  (Tian, Tomizuka and Sun, IROS 2021, Sec. III: rewards linear in features).

Weights of all agents are handled as one flat vector ``theta`` that is the
concatenation ``[w_1, ..., w_n]``; :meth:`Game.split_weights` and
:meth:`Game.weight_slices` convert between the two forms.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

__all__ = ["Game"]


def _as_tuple_of_str(
    values: Sequence[str] | None, n: int, what: str, prefix: str
) -> tuple[str, ...]:
    if values is None:
        return tuple(f"{prefix}{j}" for j in range(n))
    out = tuple(str(v) for v in values)
    if len(out) != n:
        raise ValueError(f"{what}: expected {n} names, got {len(out)}")
    return out


@dataclass(frozen=True, eq=False)
class Game:
    """A finite, deterministic, n-agent general-sum stochastic game.

    Validation happens on construction; arrays are stored read-only. Games compare and
    hash by identity (so they can key caches).
    """

    next_state: np.ndarray
    """Joint transition table ``[S, A_1, ..., A_n]`` of state indices (integer)."""
    terminal: np.ndarray
    """Absorbing states ``[S]`` (bool)."""
    features: tuple[np.ndarray, ...]
    """Per agent ``i`` the feature array ``phi_i[S, F_i]`` (float64, dimensionless)."""
    gamma: float
    """Discount factor in [0, 1)."""
    stationary_actions: tuple[int, ...]
    """Per agent, the action a ql-0 agent assumes the *others* play ("stay")."""
    name: str = "game"
    """Name of the game configuration (persisted with learned models)."""
    agent_names: tuple[str, ...] = field(default=())
    """Optional agent names; defaults to ``agent0``, ``agent1``, ..."""
    feature_names: tuple[tuple[str, ...], ...] = field(default=())
    """Optional per-agent feature names; defaults to ``f0``, ``f1``, ..."""
    action_names: tuple[tuple[str, ...], ...] = field(default=())
    """Optional per-agent action names; defaults to ``a0``, ``a1``, ..."""

    def __post_init__(self) -> None:
        ns = _checked_next_state(self.next_state)
        object.__setattr__(self, "next_state", ns)
        n_states = ns.shape[0]
        object.__setattr__(self, "terminal", _checked_terminal(self.terminal, n_states))
        n_agents = ns.ndim - 1
        checked = _checked_features(self.features, n_agents, n_states)
        object.__setattr__(self, "features", checked)
        gamma = float(self.gamma)
        if not 0.0 <= gamma < 1.0:
            raise ValueError(f"gamma: expected 0 <= gamma < 1, got {gamma}")
        object.__setattr__(self, "gamma", gamma)
        stat = _checked_stationary(self.stationary_actions, ns.shape[1:])
        object.__setattr__(self, "stationary_actions", stat)
        object.__setattr__(
            self,
            "agent_names",
            _as_tuple_of_str(self.agent_names or None, n_agents, "agent_names", "agent"),
        )
        object.__setattr__(
            self,
            "feature_names",
            _per_agent_names(
                self.feature_names, [phi.shape[1] for phi in checked], "feature_names", "f"
            ),
        )
        object.__setattr__(
            self,
            "action_names",
            _per_agent_names(self.action_names, list(ns.shape[1:]), "action_names", "a"),
        )

    # ------------------------------------------------------------------ shapes
    @property
    def n_agents(self) -> int:
        """Number of agents n."""
        return self.next_state.ndim - 1

    @property
    def n_states(self) -> int:
        """Number of states S."""
        return int(self.next_state.shape[0])

    @property
    def n_actions(self) -> tuple[int, ...]:
        """Per-agent action counts (A_1, ..., A_n)."""
        return tuple(int(a) for a in self.next_state.shape[1:])

    @property
    def n_features(self) -> tuple[int, ...]:
        """Per-agent feature counts (F_1, ..., F_n)."""
        return tuple(int(phi.shape[1]) for phi in self.features)

    @property
    def n_weights(self) -> int:
        """Length of the flat weight vector theta = [w_1, ..., w_n]."""
        return int(sum(self.n_features))

    # ----------------------------------------------------------------- weights
    def weight_slices(self) -> tuple[slice, ...]:
        """Slices of the flat weight vector that belong to each agent."""
        out = []
        start = 0
        for f in self.n_features:
            out.append(slice(start, start + f))
            start += f
        return tuple(out)

    def split_weights(self, theta: np.ndarray | Sequence[float]) -> tuple[np.ndarray, ...]:
        """Split a flat weight vector into per-agent weight vectors.

        Raises:
            ValueError: if ``theta`` has the wrong length or non-finite entries.
        """
        theta = np.asarray(theta, dtype=np.float64)
        if theta.shape != (self.n_weights,):
            raise ValueError(f"weights: expected shape ({self.n_weights},), got {theta.shape}")
        if not np.all(np.isfinite(theta)):
            raise ValueError("weights: non-finite entry")
        return tuple(theta[sl] for sl in self.weight_slices())

    def join_weights(self, weights: Sequence[np.ndarray | Sequence[float]]) -> np.ndarray:
        """Concatenate per-agent weights into the flat vector theta."""
        if len(weights) != self.n_agents:
            raise ValueError(f"weights: expected {self.n_agents} vectors, got {len(weights)}")
        parts = []
        for i, w in enumerate(weights):
            w = np.asarray(w, dtype=np.float64)
            if w.shape != (self.n_features[i],):
                raise ValueError(
                    f"weights[{i}]: expected shape ({self.n_features[i]},), got {w.shape}"
                )
            parts.append(w)
        return np.concatenate(parts)

    def rewards(self, theta: np.ndarray | Sequence[float]) -> tuple[np.ndarray, ...]:
        """Per-agent state rewards ``R_i[S] = phi_i @ w_i``."""
        return tuple(phi @ w for phi, w in zip(self.features, self.split_weights(theta)))


def _checked_next_state(next_state: np.ndarray) -> np.ndarray:
    """``next_state`` validated, as a read-only contiguous int32 (int64 if needed) array.

    Raises:
        TypeError: not an integer array.
        ValueError: fewer than two agents, an empty dimension or a successor out of range.
    """
    ns = np.asarray(next_state)
    if not np.issubdtype(ns.dtype, np.integer):
        raise TypeError(f"next_state: expected an integer array, got dtype {ns.dtype}")
    if ns.ndim < 3:
        raise ValueError(
            f"next_state: expected shape [S, A_1, ..., A_n] with n >= 2 agents, got {ns.shape}"
        )
    n_states = ns.shape[0]
    if n_states == 0 or any(a == 0 for a in ns.shape[1:]):
        raise ValueError(f"next_state: empty dimension in shape {ns.shape}")
    bad = (ns < 0) | (ns >= n_states)
    if bad.any():
        idx = tuple(int(j) for j in np.argwhere(bad)[0])
        raise ValueError(
            f"next_state{list(idx)} = {int(ns[idx])} is out of range [0, {n_states})"
        )
    dtype = np.int32 if n_states < 2**31 - 1 else np.int64
    ns = np.ascontiguousarray(ns, dtype=dtype)
    ns.setflags(write=False)
    return ns


def _checked_terminal(terminal: np.ndarray, n_states: int) -> np.ndarray:
    """``terminal`` validated, as a read-only bool array ``[S]``.

    Raises:
        ValueError: a wrong shape or values other than booleans or 0/1.
    """
    term = np.asarray(terminal)
    if term.shape != (n_states,):
        raise ValueError(f"terminal: expected shape ({n_states},), got {term.shape}")
    if term.dtype != np.bool_:
        if not np.all((term == 0) | (term == 1)):
            raise ValueError("terminal: expected booleans (or 0/1)")
        term = term.astype(bool)
    term = np.array(term, dtype=bool)
    term.setflags(write=False)
    return term


def _checked_features(
    features: tuple[np.ndarray, ...], n_agents: int, n_states: int
) -> tuple[np.ndarray, ...]:
    """Each agent's features validated, as read-only float64 copies ``[S, F_i]``.

    Raises:
        ValueError: not one array per agent, a wrong shape or a non-finite value.
    """
    feats = tuple(features)
    if len(feats) != n_agents:
        raise ValueError(
            f"features: expected {n_agents} arrays (one per agent), got {len(feats)}"
        )
    checked = []
    for i, phi in enumerate(feats):
        phi = np.array(phi, dtype=np.float64)
        if phi.ndim != 2 or phi.shape[0] != n_states or phi.shape[1] == 0:
            raise ValueError(
                f"features[{i}]: expected shape ({n_states}, F_{i}) with F_{i} >= 1, "
                f"got {phi.shape}"
            )
        if not np.all(np.isfinite(phi)):
            s = int(np.argwhere(~np.isfinite(phi))[0][0])
            raise ValueError(f"features[{i}]: non-finite value at state {s}")
        phi.setflags(write=False)
        checked.append(phi)
    return tuple(checked)


def _checked_stationary(
    stationary_actions: tuple[int, ...], n_actions: tuple[int, ...]
) -> tuple[int, ...]:
    """The stationary action of each agent, validated against its ``n_actions[i]``.

    Raises:
        ValueError: not one action per agent, or an action out of range.
    """
    stat = tuple(int(a) for a in stationary_actions)
    if len(stat) != len(n_actions):
        raise ValueError(
            f"stationary_actions: expected {len(n_actions)} entries, got {len(stat)}"
        )
    for i, a in enumerate(stat):
        if not 0 <= a < n_actions[i]:
            raise ValueError(f"stationary_actions[{i}] = {a} is out of range [0, {n_actions[i]})")
    return stat


def _per_agent_names(
    names: tuple[tuple[str, ...], ...], sizes: list[int], what: str, prefix: str
) -> tuple[tuple[str, ...], ...]:
    """Per-agent name tuples of ``sizes[i]`` names each (defaults ``PREFIX0``, ...).

    Raises:
        ValueError: not one tuple per agent, or a tuple of the wrong length.
    """
    given = names or (None,) * len(sizes)
    if len(given) != len(sizes):
        raise ValueError(f"{what}: expected {len(sizes)} tuples, got {len(given)}")
    return tuple(
        _as_tuple_of_str(given[i], sizes[i], f"{what}[{i}]", prefix) for i in range(len(sizes))
    )
