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
* ``live`` mode (no record): the **leader's own policy**. What the leader will do is
  given by the model: its stationary policy (above). The follower best-responds to it
  over the whole grid (:func:`follower_policy`, solved once per model; the same soft value
  iteration as the leader's, with the leader's actions weighted by its policy), and acts
  from that stationary policy. Without it (an :class:`LfController` built without
  ``follower_pi``) the follower best-responds to a **constant-speed prediction** of the
  other car from its observed state, over ``horizon`` steps (the plan is kept while the
  other car stays on the predicted cells and re-solved when it leaves them). That
  prediction keeps the merger in its lateral cell, so a target-car follower never expects
  the merge it is in: over the paper run's 60 live seeds such followers had 60 pair
  collisions in 2871 interactions, the leader's policy 8 in 2819 (DEVELOPERS.md, "The LF
  follower in live traffic").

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

from bridge.sim.drivers._controllers import ACTION_MODES, Observation, choose_action

__all__ = [
    "LfController",
    "LfPlan",
    "follower_policy",
    "leader_policy",
    "lf_plan",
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


def _stationary_response(
    merge: Any, weights: np.ndarray, rationality: float, car: int, next_i: np.ndarray,
    pi_other: np.ndarray, *, smooth: Any, backend: str,
) -> np.ndarray:
    """Quantal policy ``pi[s, a]`` of ``car`` against the other car's policy ``pi_other[s, b]``.

    Discounted soft value iteration over ``next_i[s, a, b]`` (the core's ``solve_level``).
    """
    from qlk.backends import get_backend
    from qlk.hierarchy import prepare_game, quantal_policy
    from qlk.smoothmax import SmoothMax

    game = merge.game
    reward = game.features[car - 1] @ np.asarray(weights, dtype=np.float64)
    sm = (smooth or SmoothMax()).resolve(rationality)
    sol = get_backend(backend).solve_level(
        np.ascontiguousarray(next_i), reward, prepare_game(game).cont,
        np.ascontiguousarray(pi_other, dtype=np.float64), gamma=game.gamma, smooth=sm,
    )  # fmt: skip
    return np.asarray(quantal_policy(sol.q, rationality))


def leader_policy(
    merge: Any, weights: np.ndarray, rationality: float, car: int, *, smooth: Any = None,
    backend: str = "reference",
) -> np.ndarray:
    """The LF leader's stationary policy ``pi[s, a]`` over the whole grid.

    Discounted soft value iteration against the other car's stationary action (the core's
    backend seam, ``solve_level`` with one certain joint action of the other), then the
    quantal policy ``softmax(lambda Q)``.
    """
    from qlk.hierarchy import prepare_game

    game = merge.game
    reflex = prepare_game(game).reflex_next[car - 1][:, :, None]
    return _stationary_response(merge, weights, rationality, car, reflex,
                                np.ones((game.n_states, 1)), smooth=smooth, backend=backend)


def follower_policy(
    merge: Any, weights: np.ndarray, rationality: float, car: int, leader_pi: np.ndarray, *,
    smooth: Any = None, backend: str = "reference",
) -> np.ndarray:
    """The LF follower's stationary best response ``pi[s, a]`` to the leader's policy.

    In closed loop there is no record of the leader; what it will do is given by its own
    policy ``leader_pi[s, b]`` (the other car's :func:`leader_policy`). The follower
    best-responds to it over the whole grid: ``Q[s, a] = sum_b leader_pi[s, b] (R(s') +
    gamma (1 - terminal[s']) V[s'])``, ``s' = next_state[s, a, b]`` (the same soft value
    iteration, with the leader's actions weighted by its policy instead of fixed).
    """
    from qlk.hierarchy import prepare_game

    game = merge.game
    nxt = prepare_game(game).next_state[car - 1]
    return _stationary_response(merge, weights, rationality, car, nxt, leader_pi,
                                smooth=smooth, backend=backend)


@dataclass(frozen=True)
class _Tables:
    """Per car and weights: what every best-response solve needs (computed once)."""

    reward: np.ndarray  # [S] the car's reward for entering each grid state
    nxt: np.ndarray  # [o, a] own successor index
    base: np.ndarray  # [o, a] flat grid index of the own successor's cells (other at 0)
    strides: np.ndarray  # [d] flat-index stride of each of the other car's axes


def _tables(merge: Any, weights: np.ndarray, car: int) -> _Tables:
    cfg = merge.config
    cells, nxt = own_transitions(cfg, car)
    stride = np.array([int(np.prod(cfg.shape[ax + 1 :])) for ax in range(5)], dtype=np.int64)
    own_axes = np.array(_OWN_AXES[car])
    base = (cells[nxt] * stride[own_axes]).sum(axis=-1)
    reward = merge.game.features[car - 1] @ np.asarray(weights, dtype=np.float64)
    return _Tables(reward, nxt, base, stride[np.array(_OTHER_AXES[car])])


def lf_policies(
    merge: Any, weights: np.ndarray, rationality: float, car: int, other: np.ndarray,
    *, smooth: Any = None, tables: _Tables | None = None,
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
        tables: precomputed tables of this car and weights (speed only).
    """
    from qlk.smoothmax import SmoothMax, smooth_max

    sm = (smooth or SmoothMax()).resolve(rationality)
    game = merge.game
    tab = tables if tables is not None else _tables(merge, weights, car)
    reward, nxt = tab.reward, tab.nxt
    other_flat = np.asarray(other, dtype=np.int64) @ tab.strides  # [H + 1]
    horizon = other.shape[0] - 1
    v_next = np.zeros(nxt.shape[0])
    out: list[np.ndarray] = [np.empty(0)] * horizon
    lam = float(rationality)
    for t in range(horizon - 1, -1, -1):
        s_next = tab.base + other_flat[t + 1]
        cont = ~game.terminal[s_next]
        q = reward[s_next] + game.gamma * cont * v_next[nxt]
        z = lam * q
        e = np.exp(z - z.max(axis=1, keepdims=True))
        out[t] = e / e.sum(axis=1, keepdims=True)
        v_next = smooth_max(q, sm)
    return out


@dataclass(frozen=True)
class LfPlan:
    """Time-indexed best response on the own states reachable from a start state."""

    reach: list[np.ndarray]
    """``reach[t]``: sorted own-state indices reachable at step ``t`` (``t = 0..H``)."""
    pi: list[np.ndarray]
    """``pi[t][r, a]``: the policy in own state ``reach[t][r]`` (``t = 0..H-1``)."""

    def policy(self, t: int, own: int) -> np.ndarray:
        """``pi_t[own, :]``.

        Raises:
            KeyError: ``own`` is not reachable at step ``t`` from the plan's start.
        """
        r = int(np.searchsorted(self.reach[t], own))
        if r >= len(self.reach[t]) or self.reach[t][r] != own:
            raise KeyError(f"own state {own} is not reachable at step {t}")
        return self.pi[t][r]


def lf_plan(
    merge: Any, weights: np.ndarray, rationality: float, car: int, other: np.ndarray,
    start: int, *, smooth: Any = None, tables: _Tables | None = None,
) -> LfPlan:
    """:func:`lf_policies` restricted to the own states reachable from own state ``start``.

    The same recursion, evaluated only where the car can be (like the LF baseline's
    training), so a plan over a horizon costs well under a millisecond on the full grid.
    """
    from qlk.smoothmax import SmoothMax, smooth_max

    sm = (smooth or SmoothMax()).resolve(rationality)
    game = merge.game
    tab = tables if tables is not None else _tables(merge, weights, car)
    other_flat = np.asarray(other, dtype=np.int64) @ tab.strides
    horizon = other.shape[0] - 1
    reach = [np.array([int(start)], dtype=np.int64)]
    for t in range(horizon):
        reach.append(np.unique(tab.nxt[reach[t]]))
    v_next = np.zeros(len(reach[horizon]))
    out: list[np.ndarray] = [np.empty(0)] * horizon
    lam = float(rationality)
    # lse at temperature 1/lambda: V comes from the policy's own normaliser
    soft = sm.kind == "lse" and sm.temperature is not None and abs(sm.temperature * lam - 1) < 1e-12
    cont = ~game.terminal
    for t in range(horizon - 1, -1, -1):
        nx = tab.nxt[reach[t]]
        pos = np.searchsorted(reach[t + 1], nx)
        s_next = tab.base[reach[t]] + other_flat[t + 1]
        q = tab.reward[s_next] + game.gamma * cont[s_next] * v_next[pos]
        z = lam * q
        zmax = z.max(axis=1, keepdims=True)
        e = np.exp(z - zmax)
        tot = e.sum(axis=1, keepdims=True)
        out[t] = e / tot
        v_next = (zmax[:, 0] + np.log(tot[:, 0])) / lam if soft else smooth_max(q, sm)
    return LfPlan(reach, out)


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
    follower_pi: np.ndarray | None = None
    """Live mode (no ``recorded_other``): this car's stationary best response ``pi[s, a]``
    to the other car's leader policy (:func:`follower_policy`), the policy it follows with;
    ``None``: the constant-speed prediction."""
    role: str | None = None
    """``"leader"``, ``"follower"`` or ``None``: decided at the first step by
    ``qlk.baselines.lf.merge_leader`` (the car ahead leads; ties: car 2)."""
    _tab: Any = field(default=None, init=False)
    _ext: Any = field(default=None, init=False)  # recorded other cells + constant tail
    _cur: Any = field(default=None, init=False)  # (step0, other cells, LfPlan)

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
        self._tab = _tables(self.merge, self.weights, self.car)
        if self.recorded_other is not None:
            rec = np.asarray(self.recorded_other, dtype=np.int64)
            tail = np.repeat(rec[-1:], self.horizon, axis=0)
            if rec.ndim != 2 or rec.shape[1] != len(_OTHER_AXES[self.car]):
                raise ValueError(f"recorded_other: expected [T + 1, {len(_OTHER_AXES[self.car])}]")
            self._ext = np.concatenate([rec, tail])

    def _follower_policy(self, obs: Observation) -> np.ndarray:
        """The follower's time-indexed best response at this step.

        A plan (:func:`lf_plan` from the current own state) is kept while it applies: the
        own state is one the plan reaches, and in live mode the other car is on the
        predicted cells; otherwise it is re-solved from the current state (replay: over the
        rest of the record; live: a new constant-speed prediction).
        """
        cells = self.merge.grid.cells(int(obs.state))
        now = np.array([int(cells[ax]) for ax in _OTHER_AXES[self.car]])
        own = self._own(obs.state)
        if self._cur is not None:
            step0, other, plan = self._cur
            k = obs.step - step0
            live_ok = self._ext is not None or np.array_equal(other[k], now)
            if k < len(plan.pi) and live_ok:
                try:
                    return plan.policy(k, own)
                except KeyError:
                    pass  # SUMO's snapped state left the plan's reachable set: re-plan
        if self._ext is not None:
            other = self._ext[min(obs.step, len(self._ext) - 2) :]
        else:
            other = predict_constant_speed(
                self.merge.grid, 3 - self.car, obs.continuous, self.horizon
            )
            other[0] = now
        plan = lf_plan(self.merge, self.weights, self.rationality, self.car, other, own,
                       smooth=self.smooth, tables=self._tab)  # fmt: skip
        self._cur = (obs.step, other, plan)
        return plan.policy(0, own)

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
        if self.recorded_other is None and self.follower_pi is not None:
            return choose_action(self.follower_pi[obs.state], rng, self.action)
        return choose_action(self._follower_policy(obs), rng, self.action)
