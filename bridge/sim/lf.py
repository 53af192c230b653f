"""LF-MaxEnt drivers in closed loop: leader and follower.

LF-MaxEnt IRL (the paper's leader-follower baseline, ``qlk.baselines.lf``) fixes the roles
a priori: the car ahead at the first step leads (``qlk.baselines.lf.merge_leader``).

* The **leader** does not model the other car: it acts from the stationary soft-optimal
  policy against the other's stationary action (discounted soft value iteration over the
  whole grid, solved once per model by :func:`leader_policy`), as in training.
* The **follower** best-responds to the other car's trajectory: a time-indexed MDP over
  its own sub-state, the other car's grid cells at step ``t`` given. In training that is
  the recorded trajectory; in closed loop the bridge needs it before it happens, so an
  :class:`LfController` follower best-responds to

* ``replay`` mode: the other car's **recorded** trajectory of the interaction (the MDP is
  solved once at take-over; after the record ends the other car is predicted at constant
  speed from its last recorded state);
* ``live`` mode (no record): a **constant-speed prediction** of the other car from its
  current observed state, re-solved at every step (receding horizon).

The time-indexed soft Bellman recursion, over own cells ``o`` and own actions ``a`` with
``o' = f(o, a)`` the merge game's own dynamics (the cars' dynamics are decoupled):
``Q_t[o, a] = R(o', other_{t+1}) + gamma (1 - terminal) V_{t+1}[o']``,
``V_t[o] = smoothmax_a Q_t[o, a]`` (the model's smooth max; lse with temperature
``1/lambda`` by default), ``V_H = 0``, ``pi_t[o, :] = softmax(lambda Q_t[o, :])``.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.sim.controller import ACTION_MODES, Observation, choose_action

__all__ = [
    "LfController",
    "leader_policy",
    "lf_policies",
    "own_transitions",
    "predict_constant_speed",
]

_OWN_AXES = {1: (0, 1, 3), 2: (2, 4)}  # grid axes (c1, y1, c2, j1, j2) of each car
_OTHER_AXES = {1: (2, 4), 2: (0, 1, 3)}


def own_transitions(cfg: Any, car: int) -> tuple[np.ndarray, np.ndarray]:
    """Own cells and their successors under each own action.

    The rule of :mod:`qlk.games.merge`: speed level ``j' = clip(j + dj[lon])``, position
    cell ``c' = min(c + j', n_x - 1)``, lateral cell ``y' = min(y + lat, n_y1 - 1)``.

    Returns:
        ``(cells[o, d], next_flat[o, a])``: the own cells (``d`` own axes in grid order) of
        every own state ``o`` and the flat own index of the successor.
    """
    shape = cfg.shape
    own_shape = tuple(shape[ax] for ax in _OWN_AXES[car])
    cells = np.stack(np.unravel_index(np.arange(int(np.prod(own_shape))), own_shape), axis=1)
    dj = np.asarray(cfg.level_changes(car))
    if car == 1:
        c, y, j = cells[:, 0:1], cells[:, 1:2], cells[:, 2:3]
        jn = np.clip(j + np.repeat(dj, 2)[None, :], 0, cfg.n_v1 - 1)
        cn = np.minimum(c + jn, cfg.n_x1 - 1)
        yn = np.minimum(y + np.tile([0, 1], len(dj))[None, :], cfg.n_y1 - 1)
        nxt = np.ravel_multi_index((cn, yn, jn), own_shape)
    else:
        c, j = cells[:, 0:1], cells[:, 1:2]
        jn = np.clip(j + dj[None, :], 0, cfg.n_v2 - 1)
        cn = np.minimum(c + jn, cfg.n_x2 - 1)
        nxt = np.ravel_multi_index((cn, jn), own_shape)
    return cells, np.asarray(nxt, dtype=np.int64)


def _full_index(cfg: Any, car: int, own_cells: np.ndarray, other: np.ndarray) -> np.ndarray:
    """Flat grid state of own cells ``own_cells[..., d]`` with the other car at ``other``."""
    parts: list[Any] = [None] * 5
    for d, ax in enumerate(_OWN_AXES[car]):
        parts[ax] = own_cells[..., d]
    for d, ax in enumerate(_OTHER_AXES[car]):
        parts[ax] = np.full(own_cells.shape[:-1], int(other[d]))
    return np.asarray(np.ravel_multi_index(tuple(parts), cfg.shape), dtype=np.int64)


def leader_policy(
    merge: Any, weights: np.ndarray, rationality: float, car: int, *, smooth: Any = None,
    backend: str = "reference",
) -> np.ndarray:
    """The LF leader's stationary policy ``pi[s, a]`` over the whole grid.

    Discounted soft value iteration against the other car's stationary action (the core's
    backend seam, ``solve_level`` with one certain joint action of the other), then the
    quantal policy ``softmax(lambda Q)``.
    """
    from qlk.backends import get_backend
    from qlk.hierarchy import prepare_game, quantal_policy
    from qlk.smoothmax import SmoothMax

    game = merge.game
    prep = prepare_game(game)
    i = car - 1
    reward = game.features[i] @ np.asarray(weights, dtype=np.float64)
    sm = (smooth or SmoothMax()).resolve(rationality)
    sol = get_backend(backend).solve_level(
        np.ascontiguousarray(prep.reflex_next[i][:, :, None]), reward, prep.cont,
        np.ones((game.n_states, 1)), gamma=game.gamma, smooth=sm,
    )  # fmt: skip
    return np.asarray(quantal_policy(sol.q, rationality))


def lf_policies(
    merge: Any, weights: np.ndarray, rationality: float, car: int, other: np.ndarray,
    *, smooth: Any = None,
) -> list[np.ndarray]:
    """Time-indexed best-response policies ``pi_t[o, a]``, ``t = 0..H-1``.

    Args:
        merge: the merge game (``.game``, ``.config``).
        weights: the car's reward weights ``w[f]``.
        rationality: lambda > 0.
        car: 1 or 2.
        other: the other car's predicted cells ``other[t, d]``, ``t = 0..H`` (its own axes
            in grid order: car 2 ``(c2, j2)``, car 1 ``(c1, y1, j1)``).
        smooth: the model's :class:`qlk.smoothmax.SmoothMax` (default lse, ``1/lambda``).
    """
    from qlk.smoothmax import SmoothMax, smooth_max

    sm = (smooth or SmoothMax()).resolve(rationality)
    cfg = merge.config
    game = merge.game
    reward = game.features[car - 1] @ np.asarray(weights, dtype=np.float64)
    cells, nxt = own_transitions(cfg, car)
    next_cells = cells[nxt]  # [o, a, d]
    horizon = other.shape[0] - 1
    v_next = np.zeros(cells.shape[0])
    out: list[np.ndarray] = [np.empty(0)] * horizon
    lam = float(rationality)
    for t in range(horizon - 1, -1, -1):
        s_next = _full_index(cfg, car, next_cells, other[t + 1])
        cont = ~game.terminal[s_next]
        q = reward[s_next] + game.gamma * cont * v_next[nxt]
        z = lam * q
        e = np.exp(z - z.max(axis=1, keepdims=True))
        out[t] = e / e.sum(axis=1, keepdims=True)
        v_next = smooth_max(q, sm)
    return out


def predict_constant_speed(
    grid: Any, car_other: int, cont: tuple[float, float, float, float, float], horizon: int
) -> np.ndarray:
    """Cells ``[horizon + 1, d]`` of the other car driving on at its current speed.

    ``cont`` is the pair's continuous state ``(x1, lat1, x2, v1, v2)``; the lateral cell
    of car 1 is kept.
    """
    x1, lat1, x2, v1, v2 = cont
    dt = grid.config.step
    k = np.arange(horizon + 1)
    if car_other == 2:
        st, _ = grid.encode(np.full(k.shape, x1), lat1, x2 + v2 * dt * k, v1, v2)
        c = grid.cells(st)
        return np.stack([c[2], c[4]], axis=1)
    st, _ = grid.encode(x1 + v1 * dt * k, lat1, np.full(k.shape, x2), v1, v2)
    c = grid.cells(st)
    return np.stack([c[0], c[1], c[3]], axis=1)


@dataclass
class LfController:
    """An LF-MaxEnt driver of one car (see the module doc for what it best-responds to).

    Args:
        merge: the merge game.
        weights: the car's reward weights.
        rationality: lambda.
        car: 1 or 2.
        recorded_other: the other car's recorded cells ``[T + 1, d]`` (replay), or
            ``None`` for a constant-speed prediction (live).
        horizon: planning horizon [steps] in live mode, and beyond the record.
        action: ``"sample"`` or ``"argmax"``.
        smooth: the model's smooth max (default lse with temperature ``1/lambda``).
    """

    merge: Any
    weights: np.ndarray
    rationality: float
    car: int
    recorded_other: np.ndarray | None = None
    horizon: int = 20
    action: str = "sample"
    smooth: Any = None
    leader_pi: np.ndarray | None = None
    """This car's stationary leader policy ``pi[s, a]`` (:func:`leader_policy`); ``None``:
    always a follower."""
    role: str | None = None
    """``"leader"``, ``"follower"`` or ``None``: decided at the first step by
    ``qlk.baselines.lf.merge_leader`` (the car ahead leads; ties: car 2)."""
    _plan: list[np.ndarray] = field(default_factory=list, init=False)

    def __post_init__(self) -> None:
        if self.car not in (1, 2):
            raise ValueError(f"car: expected 1 or 2, got {self.car}")
        if self.action not in ACTION_MODES:
            raise ValueError(f"action: expected one of {ACTION_MODES}, got {self.action!r}")
        if self.horizon < 1:
            raise ValueError(f"horizon: expected >= 1, got {self.horizon}")
        if self.role not in (None, "leader", "follower"):
            raise ValueError(f"role: expected 'leader', 'follower' or None, got {self.role!r}")
        if self.role == "leader" and self.leader_pi is None:
            raise ValueError("leader_pi: required for role 'leader'")
        if self.recorded_other is not None:
            rec = np.asarray(self.recorded_other, dtype=np.int64)
            tail = np.repeat(rec[-1:], self.horizon, axis=0)
            if rec.ndim != 2 or rec.shape[1] != len(_OTHER_AXES[self.car]):
                raise ValueError(f"recorded_other: expected [T + 1, {len(_OTHER_AXES[self.car])}]")
            self._plan = lf_policies(
                self.merge, self.weights, self.rationality, self.car,
                np.concatenate([rec, tail]), smooth=self.smooth,
            )  # fmt: skip

    def _own(self, state: int) -> int:
        cells = self.merge.grid.cells(state)
        axes = _OWN_AXES[self.car]
        own_shape = tuple(self.merge.config.shape[ax] for ax in axes)
        return int(np.ravel_multi_index(tuple(int(cells[ax]) for ax in axes), own_shape))

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """Leader: the stationary policy; follower: the time-indexed best response."""
        if self.role is None:
            if self.leader_pi is None:
                self.role = "follower"
            else:
                from qlk.baselines.lf import merge_leader

                x1, _, x2, _, _ = self.merge.grid.decode(int(obs.state))
                lead = merge_leader(float(x1), float(x2))
                self.role = "leader" if lead == self.car - 1 else "follower"
        if self.role == "leader":
            assert self.leader_pi is not None
            return choose_action(self.leader_pi[obs.state], rng, self.action)
        if self.recorded_other is None:
            other = predict_constant_speed(
                self.merge.grid, 3 - self.car, obs.continuous, self.horizon
            )
            pi = lf_policies(
                self.merge, self.weights, self.rationality, self.car, other, smooth=self.smooth
            )[0]
        else:
            pi = self._plan[min(obs.step, len(self._plan) - 1)]
        return choose_action(pi[self._own(obs.state)], rng, self.action)
