"""The quantal level-k (ql-k) hierarchy and its forward gradients.

Tian, Tomizuka and Sun, "Learning Human Rewards by Inferring Their Latent Intelligence
Levels in Multi-Agent Games", IROS 2021:

* ql-0 (reflexive): ``Q0_i[s, a_i] = R_i(next_state[s, a_i, a_-i = stationary])``.
* ql-k, ``k >= 1`` (eq. 3): ``Q_ik[s, a_i] = sum_{a_-i} pi_{-i,k-1}[s, a_-i]
  (R_i(s') + gamma (1 - terminal[s']) V_ik[s'])`` with ``V = smoothmax_a Q``; the others'
  joint policy is the product of their individual ql-(k-1) policies.
* Quantal policy (eq. 4): ``pi_ik[s, :] = softmax(lambda_i Q_ik[s, :])``.
* Gradients (eq. 6-7): ``dq[i][k][s, a_i, w]`` and ``dpi[i][k][s, a_i, w]`` with respect to
  every entry ``w`` of the flat weight vector ``theta = [w_1, ..., w_n]``.

Rows of terminal states have ``Q = 0`` and a uniform policy (never used by likelihoods).

Rationality: agent ``i`` assumes the others reason with its own ``lambda_i`` (and the lse
temperature defaults to ``1/lambda_i``). When the agents' lambdas differ, the whole
hierarchy is therefore computed once per distinct lambda (every agent reasoning with that
lambda), and agent ``i``'s levels are taken from the hierarchy of ``lambda_i``.
"""

from __future__ import annotations

import math
import weakref
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmarks._baseline.backends import BACKENDS, get_backend
from qlk.game import Game
from qlk.smoothmax import SmoothMax

__all__ = [
    "GRADIENT_METHODS",
    "Hierarchy",
    "PreparedGame",
    "QLKSettings",
    "prepare_game",
    "quantal_policy",
    "quantal_policy_grad",
    "solve_hierarchy",
]


GRADIENT_METHODS: tuple[str, ...] = ("auto", "forward", "adjoint")
"""Values of :attr:`QLKSettings.gradient`."""


@dataclass(frozen=True, kw_only=True)
class QLKSettings:
    """Settings of the ql-k hierarchy (all keyword-only; validated on construction)."""

    levels: tuple[int, ...] = (0, 1, 2)
    """The level set K (distinct non-negative ints, stored sorted); levels up to
    ``max(K)`` are solved."""
    rationality: float | tuple[float, ...] = 1.0
    """lambda (> 0, [1/reward]): one for all agents or one per agent."""
    smooth: SmoothMax = field(default_factory=SmoothMax)
    """Smooth maximum of the Bellman equation."""
    tol: float = 1e-10
    """Absolute convergence tolerance of value (and gradient) iteration."""
    max_sweeps: int = 10_000
    """Maximum Jacobi sweeps per level."""
    backend: str = "reference"
    """Backend name for :func:`benchmarks._baseline.backends.get_backend`."""
    gradient: str = "auto"
    """How :func:`benchmarks._baseline.objective.objective` differentiates: ``"forward"`` (eq. 6-7, carries
    ``dq[s, a, w]``), ``"adjoint"`` (:mod:`benchmarks._baseline.adjoint`, cost independent of the number of
    weights) or ``"auto"`` (adjoint on the ``"fast"`` backend, forward on ``"reference"``)."""

    def __post_init__(self) -> None:
        try:
            levels = tuple(int(k) for k in self.levels)
        except (TypeError, ValueError) as exc:
            raise TypeError(f"levels: expected a tuple of ints, got {self.levels!r}") from exc
        if not levels:
            raise ValueError("levels: expected at least one level")
        if any(k < 0 for k in levels) or len(set(levels)) != len(levels):
            raise ValueError(f"levels: expected distinct non-negative ints, got {levels}")
        object.__setattr__(self, "levels", tuple(sorted(levels)))
        try:
            lam_arr = np.asarray(self.rationality, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"rationality: expected a float or one float per agent, got {self.rationality!r}"
            ) from exc
        if (
            lam_arr.ndim > 1
            or lam_arr.size == 0
            or not np.all(np.isfinite(lam_arr) & (lam_arr > 0))
        ):
            raise ValueError(f"rationality: expected finite values > 0, got {self.rationality!r}")
        object.__setattr__(
            self,
            "rationality",
            float(lam_arr) if lam_arr.ndim == 0 else tuple(float(x) for x in lam_arr),
        )
        if not isinstance(self.smooth, SmoothMax):
            raise TypeError(f"smooth: expected a SmoothMax, got {type(self.smooth).__name__}")
        tol = float(self.tol)
        if not (math.isfinite(tol) and tol > 0):
            raise ValueError(f"tol: expected a finite value > 0, got {self.tol}")
        object.__setattr__(self, "tol", tol)
        if int(self.max_sweeps) < 1:
            raise ValueError(f"max_sweeps: expected >= 1, got {self.max_sweeps}")
        object.__setattr__(self, "max_sweeps", int(self.max_sweeps))
        if self.backend not in BACKENDS:
            raise ValueError(f"backend: unknown backend {self.backend!r}; expected {BACKENDS}")
        if self.gradient not in GRADIENT_METHODS:
            raise ValueError(
                f"gradient: unknown method {self.gradient!r}; expected one of {GRADIENT_METHODS}"
            )

    @property
    def gradient_method(self) -> str:
        """The resolved gradient method, ``"forward"`` or ``"adjoint"``."""
        if self.gradient == "auto":
            return "adjoint" if self.backend == "fast" else "forward"
        return self.gradient

    @property
    def max_level(self) -> int:
        """``max(K)``."""
        return self.levels[-1]

    def rationalities(self, n_agents: int) -> tuple[float, ...]:
        """Per-agent lambdas.

        Raises:
            ValueError: if a per-agent tuple has the wrong length.
        """
        if isinstance(self.rationality, tuple):
            if len(self.rationality) != n_agents:
                raise ValueError(
                    f"rationality: expected 1 or {n_agents} values, got {len(self.rationality)}"
                )
            return self.rationality
        return (float(self.rationality),) * n_agents


# --------------------------------------------------------------------------- game tables
@dataclass(frozen=True, eq=False)
class PreparedGame:
    """Per-game tables that do not depend on the weights (cached by :func:`prepare_game`)."""

    next_state: tuple[np.ndarray, ...]
    """Per agent ``i``: ``next_state_i[s, a_i, b]`` with the others' joint action ``b``
    (C-order over the other agents in agent order) last."""
    others: tuple[tuple[int, ...], ...]
    """Per agent ``i``: the other agents, in order."""
    reflex_next: tuple[np.ndarray, ...]
    """Per agent ``i``: ``s'[s, a_i]`` with the others at their stationary actions (ql-0)."""
    cont: np.ndarray
    """``cont[s] = 1 - terminal[s]`` (float)."""
    dreward: tuple[np.ndarray, ...]
    """Per agent ``i``: ``dR_i[s, w] / dtheta[w]`` (phi_i embedded at agent i's slice)."""


_PREPARED: dict[int, tuple[weakref.ref[Game], PreparedGame]] = {}


def _prepare(game: Game) -> PreparedGame:
    n = game.n_agents
    n_s = game.n_states
    tables, others, reflex, drew = [], [], [], []
    for i, sl in enumerate(game.weight_slices()):
        oth = tuple(j for j in range(n) if j != i)
        ns_i = np.moveaxis(game.next_state, 1 + i, 1).reshape(n_s, game.n_actions[i], -1)
        ns_i = np.ascontiguousarray(ns_i)
        b_stat = 0
        for j in oth:
            b_stat = b_stat * game.n_actions[j] + game.stationary_actions[j]
        ref = np.ascontiguousarray(ns_i[:, :, b_stat])
        d = np.zeros((n_s, game.n_weights))
        d[:, sl] = game.features[i]
        for arr in (ns_i, ref, d):
            arr.setflags(write=False)
        tables.append(ns_i)
        others.append(oth)
        reflex.append(ref)
        drew.append(d)
    cont = 1.0 - game.terminal.astype(np.float64)
    cont.setflags(write=False)
    return PreparedGame(tuple(tables), tuple(others), tuple(reflex), cont, tuple(drew))


def prepare_game(game: Game) -> PreparedGame:
    """The :class:`PreparedGame` of ``game``, cached per game object (weakly)."""
    key = id(game)
    hit = _PREPARED.get(key)
    if hit is not None and hit[0]() is game:
        return hit[1]
    prepared = _prepare(game)
    _PREPARED[key] = (weakref.ref(game), prepared)
    weakref.finalize(game, _PREPARED.pop, key, None)
    return prepared


# --------------------------------------------------------------------------- policies
def quantal_policy(q: np.ndarray, rationality: float) -> np.ndarray:
    """Quantal best response (eq. 4): ``pi[s, a] = softmax_a(lambda q[s, a])`` (stable)."""
    z = rationality * (q - q.max(axis=1, keepdims=True))
    e = np.exp(z)
    return e / e.sum(axis=1, keepdims=True)


def quantal_policy_grad(pi: np.ndarray, dq: np.ndarray, rationality: float) -> np.ndarray:
    """``dpi[s, a, w] = lambda pi[s, a] (dq[s, a, w] - sum_a' pi[s, a'] dq[s, a', w])``."""
    mean = np.einsum("sa,saw->sw", pi, dq)
    return rationality * pi[:, :, None] * (dq - mean[:, None, :])


def _joint_policy(
    pis: Sequence[np.ndarray], dpis: Sequence[np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray | None]:
    """Product policy ``pi_others[s, b]`` (C-order over ``pis``) and its gradient."""
    joint = pis[0]
    djoint = None if dpis is None else dpis[0]
    n_s = joint.shape[0]
    for m in range(1, len(pis)):
        p = pis[m]
        if djoint is not None and dpis is not None:
            djoint = (
                djoint[:, :, None, :] * p[:, None, :, None]
                + joint[:, :, None, None] * dpis[m][:, None, :, :]
            ).reshape(n_s, -1, djoint.shape[-1])
        joint = (joint[:, :, None] * p[:, None, :]).reshape(n_s, -1)
    return joint, djoint


# --------------------------------------------------------------------------- hierarchy
@dataclass(frozen=True, eq=False)
class _Part:
    """All agents' levels 0..k_max reasoning with one lambda (entries may be None)."""

    pi: list[list[np.ndarray | None]]
    q: list[list[np.ndarray | None]]
    dq: list[list[np.ndarray | None]] | None
    dpi: list[list[np.ndarray | None]] | None
    sweeps: list[list[int]]


@dataclass(frozen=True, eq=False)
class Hierarchy:
    """A solved ql-k hierarchy (levels ``0..max(K)`` of every agent).

    Index order: ``pi[i][k][s, a_i]``, ``q[i][k][s, a_i]``, ``dq[i][k][s, a_i, w]``,
    ``dpi[i][k][s, a_i, w]`` with ``w`` indexing ``theta = [w_1, ..., w_n]``.
    """

    theta: np.ndarray
    """The flat weights ``[W]`` the hierarchy was solved for."""
    rationality: tuple[float, ...]
    """Per-agent lambda."""
    pi: tuple[tuple[np.ndarray, ...], ...]
    """Quantal policies ``pi[i][k][s, a_i]`` (eq. 4); rows sum to 1."""
    q: tuple[tuple[np.ndarray, ...], ...]
    """Action values ``q[i][k][s, a_i]`` (eq. 3; k = 0 is the reflexive ql-0)."""
    dq: tuple[tuple[np.ndarray, ...], ...] | None
    """``dq[i][k][s, a_i, w]`` or ``None`` (no gradients)."""
    dpi: tuple[tuple[np.ndarray, ...], ...] | None
    """``dpi[i][k][s, a_i, w]`` or ``None``."""
    sweeps: tuple[tuple[int, ...], ...]
    """Jacobi sweeps ``sweeps[i][k]`` (0 for ql-0)."""
    parts: dict[float, _Part] = field(default_factory=dict, repr=False, compare=False)
    """Internal: the per-lambda hierarchies (warm starts)."""

    @property
    def n_agents(self) -> int:
        """Number of agents."""
        return len(self.pi)

    @property
    def max_level(self) -> int:
        """Highest solved level."""
        return len(self.pi[0]) - 1

    @property
    def total_sweeps(self) -> int:
        """Sum of all sweeps."""
        return int(sum(sum(row) for row in self.sweeps))


def _policy_functions(backend: str) -> tuple[Any, Any]:
    """Quantal policy and its gradient (eq. 4) for ``backend``.

    On ``"fast"`` these are numba kernels, equal to :func:`quantal_policy` and
    :func:`quantal_policy_grad` to 1e-14 (tested in ``tests/qlk/backends``).
    """
    if backend == "fast":
        from benchmarks._baseline.backends import policy as kernels

        return kernels.quantal_policy, kernels.quantal_policy_grad
    return quantal_policy, quantal_policy_grad


def _solve_part(
    game: Game,
    prep: PreparedGame,
    rewards: Sequence[np.ndarray],
    lam: float,
    needed_top: set[int],
    settings: QLKSettings,
    gradients: bool,
    warm: _Part | None,
) -> _Part:
    n, k_max = game.n_agents, settings.max_level
    smooth = settings.smooth.resolve(lam)
    backend = get_backend(settings.backend)
    policy, policy_grad = _policy_functions(settings.backend)
    empty: list[list[np.ndarray | None]] = [[None] * (k_max + 1) for _ in range(n)]
    pi = [row[:] for row in empty]
    q = [row[:] for row in empty]
    dq = [row[:] for row in empty] if gradients else None
    dpi = [row[:] for row in empty] if gradients else None
    sweeps = [[0] * (k_max + 1) for _ in range(n)]
    cont = prep.cont
    for i in range(n):
        q0 = rewards[i][prep.reflex_next[i]] * cont[:, None]
        q[i][0] = q0
        pi[i][0] = policy(q0, lam)
        if dq is not None and dpi is not None:
            dq0 = prep.dreward[i][prep.reflex_next[i]] * cont[:, None, None]
            dq[i][0] = dq0
            dpi[i][0] = policy_grad(pi[i][0], dq0, lam)  # type: ignore[arg-type]
    for k in range(1, k_max + 1):
        for i in range(n):
            if k == k_max and i not in needed_top:
                continue
            pis = [pi[j][k - 1] for j in prep.others[i]]
            dpis = None if dpi is None else [dpi[j][k - 1] for j in prep.others[i]]
            joint, djoint = _joint_policy(pis, dpis)  # type: ignore[arg-type]
            shape = (game.n_states, game.n_actions[i])
            q_init = None if warm is None else _init(warm.q, i, k, shape)
            dq_init = None
            if warm is not None and gradients:
                dq_init = _init(warm.dq, i, k, (*shape, game.n_weights))
            sol = backend.solve_level(
                prep.next_state[i],
                rewards[i],
                cont,
                joint,
                gamma=game.gamma,
                smooth=smooth,
                tol=settings.tol,
                max_sweeps=settings.max_sweeps,
                q_init=q_init,
                dreward=prep.dreward[i] if gradients else None,
                dpi_others=djoint,
                dq_init=dq_init,
            )
            q[i][k] = sol.q
            pi[i][k] = policy(sol.q, lam)
            sweeps[i][k] = sol.sweeps
            if dq is not None and dpi is not None:
                assert sol.dq is not None
                dq[i][k] = sol.dq
                dpi[i][k] = policy_grad(pi[i][k], sol.dq, lam)  # type: ignore[arg-type]
    return _Part(pi=pi, q=q, dq=dq, dpi=dpi, sweeps=sweeps)


def _warm_part(warm: Hierarchy | None, lam: float, game: Game, k_max: int) -> _Part | None:
    if warm is None or lam not in warm.parts:
        return None
    part = warm.parts[lam]
    if len(part.q) != game.n_agents or len(part.q[0]) < k_max + 1:
        return None
    return part


def _init(
    rows: list[list[np.ndarray | None]] | None, i: int, k: int, shape: tuple[int, ...]
) -> np.ndarray | None:
    """The warm-start array ``rows[i][k]`` if present with the right shape, else None."""
    if rows is None:
        return None
    arr = rows[i][k]
    return arr if arr is not None and arr.shape == shape else None


def solve_hierarchy(
    game: Game,
    theta: np.ndarray | Sequence[float],
    settings: QLKSettings,
    *,
    gradients: bool = True,
    warm: Hierarchy | None = None,
) -> Hierarchy:
    """Solve the ql-k hierarchy of ``game`` for the flat weights ``theta`` (eq. 3-4, 6-7).

    Args:
        game: the game.
        theta: flat weights ``[w_1, ..., w_n]`` (length ``game.n_weights``).
        settings: the hierarchy settings (levels up to ``max(settings.levels)`` are solved).
        gradients: also compute ``dq`` and ``dpi`` with respect to ``theta``.
        warm: a previous hierarchy of the same game and settings; its ``q`` (and ``dq``)
            seed the value iteration. The result agrees with a cold solve within ``tol``.

    Returns:
        The :class:`Hierarchy`.

    Raises:
        ValueError: bad weights, rationality length, p-norm settings (no contraction or
            non-positive Q).
        RuntimeError: a level did not converge within ``settings.max_sweeps``.
    """
    theta_arr = np.array(theta, dtype=np.float64)
    rewards = game.rewards(theta_arr)
    lams = settings.rationalities(game.n_agents)
    k_max = settings.max_level
    for a in game.n_actions:
        settings.smooth.check_contraction(game.gamma, a)
    prep = prepare_game(game)
    parts: dict[float, _Part] = {}
    for lam in sorted(set(lams)):
        needed = {i for i in range(game.n_agents) if lams[i] == lam}
        parts[lam] = _solve_part(
            game, prep, rewards, lam, needed, settings, gradients,
            _warm_part(warm, lam, game, k_max),
        )  # fmt: skip

    def pick(attr: str) -> tuple[tuple[np.ndarray, ...], ...]:
        out = []
        for i, lam in enumerate(lams):
            rows = getattr(parts[lam], attr)[i]
            assert all(r is not None for r in rows)
            out.append(tuple(rows))
        return tuple(out)

    theta_arr.setflags(write=False)
    return Hierarchy(
        theta=theta_arr,
        rationality=lams,
        pi=pick("pi"),
        q=pick("q"),
        dq=pick("dq") if gradients else None,
        dpi=pick("dpi") if gradients else None,
        sweeps=tuple(tuple(parts[lam].sweeps[i]) for i, lam in enumerate(lams)),
        parts=parts,
    )
