"""Demonstrations: joint state-action trajectories of the n agents of a :class:`~qlk.Game`.

Index order: ``states[t]`` for ``t = 0..T`` and ``actions[t, i]`` the action agent ``i``
took in ``states[t]`` (so ``states[t + 1] = game.next_state[states[t], *actions[t]]``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from qlk.game import Game

if TYPE_CHECKING:
    from qlk.hierarchy import Hierarchy

__all__ = [
    "Demonstration",
    "sample_demonstration",
    "validate_demonstration",
    "validate_demonstrations",
]


def _int_array(value: object, what: str, ndim: int) -> np.ndarray:
    arr = np.asarray(value)
    if arr.size == 0 and arr.dtype.kind == "f":
        arr = arr.astype(np.int64)
    if not np.issubdtype(arr.dtype, np.integer):
        raise TypeError(f"{what}: expected an integer array, got dtype {arr.dtype}")
    if arr.ndim != ndim:
        raise ValueError(f"{what}: expected {ndim} dimension(s), got shape {arr.shape}")
    out = np.array(arr, dtype=np.int64)
    out.setflags(write=False)
    return out


@dataclass(frozen=True, eq=False)
class Demonstration:
    """One demonstrated trajectory (validated for shape on construction).

    Use :func:`validate_demonstration` to check it against a game.
    """

    states: np.ndarray
    """Visited states ``states[t]``, ``t = 0..T`` (int, shape ``[T + 1]``)."""
    actions: np.ndarray
    """Joint actions ``actions[t, i]`` of the n agents, ``t = 0..T-1`` (int, ``[T, n]``)."""
    levels: np.ndarray | None = None
    """True intelligence level ``levels[i]`` of each agent (synthetic data), or ``None``."""
    name: str = ""
    """Optional name (e.g. the source track and pair)."""
    step_levels: np.ndarray | None = None
    """Level ``step_levels[t, i]`` agent ``i`` acted at in step ``t`` (synthetic data with
    switching levels, :mod:`qlk.level_dynamics`), or ``None``."""

    def __post_init__(self) -> None:
        states = _int_array(self.states, "states", 1)
        if states.shape[0] == 0:
            raise ValueError("states: expected at least one state (shape [T + 1])")
        actions = _int_array(self.actions, "actions", 2)
        if actions.shape[0] != states.shape[0] - 1:
            raise ValueError(
                f"actions: expected {states.shape[0] - 1} rows (one per transition), "
                f"got shape {actions.shape}"
            )
        if actions.shape[1] < 1:
            raise ValueError(f"actions: expected one column per agent, got shape {actions.shape}")
        object.__setattr__(self, "states", states)
        object.__setattr__(self, "actions", actions)
        if self.levels is not None:
            levels = _int_array(self.levels, "levels", 1)
            if levels.shape != (actions.shape[1],):
                raise ValueError(
                    f"levels: expected shape ({actions.shape[1]},) (one per agent), "
                    f"got {levels.shape}"
                )
            if np.any(levels < 0):
                raise ValueError(f"levels: expected non-negative levels, got {levels.tolist()}")
            object.__setattr__(self, "levels", levels)
        if self.step_levels is not None:
            path = _int_array(self.step_levels, "step_levels", 2)
            if path.shape != actions.shape or np.any(path < 0):
                raise ValueError(f"step_levels: expected non-negative levels of shape "
                                 f"{actions.shape} (one per step and agent), got {path.shape}")
            object.__setattr__(self, "step_levels", path)
        object.__setattr__(self, "name", str(self.name))

    @property
    def n_steps(self) -> int:
        """Number of transitions T."""
        return int(self.actions.shape[0])

    @property
    def n_agents(self) -> int:
        """Number of agents n."""
        return int(self.actions.shape[1])


def validate_demonstration(game: Game, demo: Demonstration) -> None:
    """Check a demonstration against a game.

    Checks the number of agents, that states and actions are in range, that every
    transition follows ``game.next_state`` and that no transition leaves a terminal state.

    Raises:
        ValueError: naming the demonstration, the step and the offending value.
    """
    label = f"demonstration {demo.name!r}" if demo.name else "demonstration"
    if demo.n_agents != game.n_agents:
        raise ValueError(
            f"{label}: actions has {demo.n_agents} columns, the game has {game.n_agents} agents"
        )
    bad = np.flatnonzero((demo.states < 0) | (demo.states >= game.n_states))
    if bad.size:
        t = int(bad[0])
        raise ValueError(
            f"{label}: states[{t}] = {int(demo.states[t])} is out of range [0, {game.n_states})"
        )
    for i, n_a in enumerate(game.n_actions):
        bad = np.flatnonzero((demo.actions[:, i] < 0) | (demo.actions[:, i] >= n_a))
        if bad.size:
            t = int(bad[0])
            raise ValueError(
                f"{label}: step {t}: actions[{t}, {i}] = {int(demo.actions[t, i])} is not a "
                f"legal action of agent {i} (range [0, {n_a}))"
            )
    if demo.n_steps == 0:
        return
    s = demo.states[:-1]
    term = np.flatnonzero(game.terminal[s])
    if term.size:
        t = int(term[0])
        raise ValueError(f"{label}: step {t}: transition out of terminal state {int(s[t])}")
    index = (s, *(demo.actions[:, i] for i in range(game.n_agents)))
    expected = game.next_state[index]
    wrong = np.flatnonzero(expected != demo.states[1:])
    if wrong.size:
        t = int(wrong[0])
        raise ValueError(
            f"{label}: step {t}: next_state[{int(s[t])}, {demo.actions[t].tolist()}] = "
            f"{int(expected[t])} but states[{t + 1}] = {int(demo.states[t + 1])}"
        )


def validate_demonstrations(game: Game, demos: Sequence[Demonstration], what: str) -> None:
    """Check that there is a demonstration and that each one fits ``game``.

    Args:
        game: the game.
        demos: the demonstrations.
        what: their name in error messages (``demos[3]: ...``).

    Raises:
        ValueError: no demonstration, or one that does not fit the game.
    """
    if len(demos) == 0:
        raise ValueError(f"{what}: expected at least one demonstration")
    for d, demo in enumerate(demos):
        try:
            validate_demonstration(game, demo)
        except ValueError as exc:
            raise ValueError(f"{what}[{d}]: {exc}") from exc



def sample_demonstration(
    game: Game,
    hierarchy: Hierarchy,
    levels: Sequence[int],
    *,
    start: int,
    max_steps: int,
    rng: np.random.Generator,
    name: str = "",
    level_switch: float | Sequence[float] = 0.0,
    level_set: Sequence[int] | None = None,
) -> Demonstration:
    """Roll out synthetic ql-k agents: agent ``i`` samples from ``hierarchy.pi[i][levels[i]]``.

    Stops at a terminal state or after ``max_steps`` transitions. With ``level_switch``
    ``rho > 0`` the levels follow the chain of :mod:`qlk.level_dynamics`: ``levels`` are the
    levels of step 0, and the level path (drawn first, from the same ``rng``) is
    :func:`qlk.level_dynamics.sample_level_path`; with ``rho = 0`` the draws are those
    without ``level_switch``.

    Args:
        game: the game.
        hierarchy: a solved hierarchy of the game (:func:`qlk.hierarchy.solve_hierarchy`).
        levels: the level of each agent.
        start: initial state.
        max_steps: maximum number of transitions.
        rng: the random generator (the only source of randomness).
        name: name of the demonstration.
        level_switch: switch probability ``rho`` (one, or one per agent) in ``[0, 1)``.
        level_set: the levels a switch moves between (default: all solved levels).

    Returns:
        A :class:`Demonstration` with ``levels`` (of step 0) and ``step_levels`` set.
    """
    levels = tuple(int(k) for k in levels)
    if len(levels) != game.n_agents:
        raise ValueError(f"levels: expected {game.n_agents} entries, got {len(levels)}")
    for i, k in enumerate(levels):
        if not 0 <= k < len(hierarchy.pi[i]):
            raise ValueError(f"levels[{i}] = {k} is not in the solved hierarchy")
    if not 0 <= start < game.n_states:
        raise ValueError(f"start: {start} is out of range [0, {game.n_states})")
    path = _level_path(hierarchy, levels, int(max_steps), rng, level_switch, level_set)
    states = [int(start)]
    actions: list[list[int]] = []
    s = int(start)
    for t in range(int(max_steps)):
        if game.terminal[s]:
            break
        joint = [
            int(rng.choice(game.n_actions[i], p=hierarchy.pi[i][int(path[t, i])][s]))
            for i in range(game.n_agents)
        ]
        s = int(game.next_state[(s, *joint)])
        actions.append(joint)
        states.append(s)
    acts = np.array(actions, dtype=np.int64).reshape(len(actions), game.n_agents)
    return Demonstration(
        states=np.array(states), actions=acts, levels=np.array(levels), name=name,
        step_levels=path[: len(actions)],
    )  # fmt: skip


def _level_path(
    hierarchy: Hierarchy,
    levels: tuple[int, ...],
    n_steps: int,
    rng: np.random.Generator,
    level_switch: float | Sequence[float],
    level_set: Sequence[int] | None,
) -> np.ndarray:
    """``path[t, i]``: constant ``levels`` for ``rho = 0``, else the Markov chain's draw."""
    from qlk.level_chain import check_level_switch, sample_level_path

    rho = check_level_switch(level_switch, len(levels))
    if not np.any(rho > 0):
        return np.tile(np.array(levels, dtype=np.int64), (n_steps, 1))
    ks = tuple(range(hierarchy.max_level + 1)) if level_set is None else tuple(level_set)
    for k in ks:
        if not 0 <= int(k) <= hierarchy.max_level:
            raise ValueError(f"level_set: level {k} is not in the solved hierarchy")
    return sample_level_path(rng, levels, n_steps, rho, ks)
