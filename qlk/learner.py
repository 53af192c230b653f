"""Learning reward weights by maximising the cognition-aware IRL objective.

The optimiser (:func:`qlk.optimize.maximize`) and the ql-k core (:func:`fit_qlk`) under the
one fitting entry point :func:`qlk.fit.fit`, which runs ql-k and PR2 through :func:`fit_qlk` and
LF-MaxEnt through :func:`maximize`. A thin layer over :func:`qlk.objective.objective`
(Tian, Tomizuka and Sun, IROS 2021, eq. 2). The maximised function is the per-transition
objective with an L2 penalty,

    ``F(theta) = J(theta) / N - (l2 / 2) ||theta||^2``,

with ``J`` the expected log-likelihood (eq. 2, or eq. 1 with ``fixed_levels``) and ``N``
the total number of demonstrated transitions (so the learning rate and ``l2`` do not
depend on the data size). Methods:

* ``"gd"``: gradient ascent ``theta += learning_rate * dF``; a step that lowers ``F`` is
  rejected and the learning rate halved (the iteration still counts).
* ``"lbfgs"``: scipy's L-BFGS-B on ``-F``.

Levels that change during a demonstration (:mod:`qlk.level_dynamics`, ``level_switch``):
with ``rho`` fixed, ``J`` is eq. 2 generalised to the smoothed per-step posterior; with
``rho`` learned, ``x = [theta, rho]`` and ``J`` is the marginal log-likelihood in both (the
objective that learns ``rho``, :mod:`qlk.markov_objective`), ``rho`` bounded to
``[0, RHO_MAX]`` and not penalised.

Both warm-start each hierarchy solve from the previous one. Stopping: gradient norm
``||dF|| <= tol_grad``, objective change ``|F_new - F| <= tol_obj`` or ``max_iter``
iterations. Initial weights are drawn from the passed ``np.random.Generator`` (standard
normal; pass ``init=`` for the p-norm, which needs positive rewards).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from qlk.demonstration import Demonstration, validate_demonstrations
from qlk.game import Game
from qlk.hierarchy import Hierarchy, QLKSettings
from qlk.level_dynamics import LevelSwitchPlan, resolve_level_switch
from qlk.objective import ObjectiveResult, objective
from qlk.optimize import Evaluate, IterationRecord, maximize

__all__ = [
    "Evaluate",
    "FitResult",
    "History",
    "IterationRecord",
    "fit_qlk",
    "maximize",
    "normalize_weights",
]


def normalize_weights(game: Game, theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-agent weights scaled to unit L2 norm (zero vectors are left at zero)."""
    out = []
    for w in game.split_weights(theta):
        norm = float(np.linalg.norm(w))
        out.append(w / norm if norm > 0 else w.copy())
    return tuple(out)


@dataclass(frozen=True, eq=False)
class History:
    """Per-iteration records of a fit."""

    records: tuple[IterationRecord, ...]
    """One record per iteration, the initial point first."""

    def __len__(self) -> int:
        return len(self.records)

    @property
    def objective(self) -> np.ndarray:
        """``objective[iter]``."""
        return np.array([r.objective for r in self.records])

    @property
    def marginal_loglik(self) -> np.ndarray:
        """``marginal_loglik[iter]``."""
        return np.array([r.marginal_loglik for r in self.records])

    @property
    def weights(self) -> np.ndarray:
        """``weights[iter, w]``."""
        return np.array([r.theta for r in self.records])

    @property
    def posteriors(self) -> np.ndarray:
        """``posteriors[iter, d, i, k]``."""
        return np.array([r.posterior for r in self.records])

    @property
    def level_switch(self) -> np.ndarray:
        """``level_switch[iter, j]``: the learned switch probabilities (``[iter, 0]`` if none)."""
        return np.array([r.level_switch for r in self.records]).reshape(len(self.records), -1)


@dataclass(frozen=True, eq=False)
class FitResult:
    """Result of :func:`fit_qlk`."""

    theta: np.ndarray
    """Learned flat weights ``[W]``."""
    weights: tuple[np.ndarray, ...]
    """Learned weights per agent."""
    normalized_weights: tuple[np.ndarray, ...]
    """Per-agent weights scaled to unit L2 norm (as in the paper's figures)."""
    posterior: np.ndarray
    """Final level posteriors ``posterior[d, i, k]``."""
    levels: tuple[int, ...]
    """Level set the posterior's ``k`` axis indexes."""
    history: History
    """Per-iteration records."""
    converged: bool
    """True if a tolerance (not ``max_iter``) stopped the fit."""
    reason: str
    """Why the fit stopped: ``"grad"``, ``"obj"``, ``"max_iter"`` (or scipy's message)."""
    result: ObjectiveResult
    """The objective at ``theta``."""
    level_switch: np.ndarray | None = None
    """Switch probabilities ``rho[i]`` of the Markov level model, or ``None`` (fixed levels)."""
    level_switch_learned: bool = False
    """True if ``level_switch`` was learned (else fixed by the caller)."""


def fit_qlk(
    game: Game,
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    rng: np.random.Generator,
    learning_rate: float = 0.5,
    l2: float = 0.0,
    max_iter: int = 200,
    tol_grad: float = 1e-6,
    tol_obj: float = 1e-10,
    method: Literal["gd", "lbfgs"] = "gd",
    init: np.ndarray | Sequence[float] | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
    progress: bool = False,
    prior: np.ndarray | Sequence[float] | None = None,
    fixed_levels: Sequence[int] | None = None,
    fixed_weights: Mapping[int, float] | None = None,
    level_switch: float | Sequence[float] | str | None = 0.0,
    level_switch_init: float = 0.1,
) -> FitResult:
    """Learn the reward weights of all agents from demonstrations (see the module doc).

    Args:
        game: the game.
        demos: the demonstrations (validated once here).
        settings: ql-k settings (level set K, rationality, smooth max, backend).
        rng: source of the random initial weights.
        learning_rate: gd step size (> 0).
        l2: L2 penalty (>= 0) on the flat weights.
        max_iter: maximum iterations.
        tol_grad: stop when ``||dF|| <= tol_grad``.
        tol_obj: stop when ``|F_new - F| <= tol_obj`` after an accepted step.
        method: ``"gd"`` or ``"lbfgs"``.
        init: initial weights ``[W]``; default ``rng.standard_normal(W)``.
        callback: called with every :class:`IterationRecord`.
        progress: show a tqdm progress bar.
        prior: level prior (see :func:`qlk.inference.resolve_prior`).
        fixed_levels: fixed level per agent (plain likelihood, eq. 1).
        fixed_weights: flat weight index -> value of weights held fixed (see
            :func:`maximize`).
        level_switch: the level dynamics (:func:`qlk.level_dynamics.resolve_level_switch`;
            ``0``: fixed levels).
        level_switch_init: initial value of a learned switch probability.

    Returns:
        The :class:`FitResult`.

    Raises:
        ValueError: bad hyperparameters, initial weights or ``level_switch`` (also level
            dynamics together with ``fixed_levels``).
    """
    if init is None:
        theta = rng.standard_normal(game.n_weights)
    else:
        theta = game.join_weights(game.split_weights(init))
    plan = _plan(game, settings, level_switch, level_switch_init, fixed_levels)
    validate_demonstrations(game, demos, "demos")
    qlk = _QLKObjective(game, demos, settings, prior, fixed_levels, plan)
    start = np.concatenate([theta, plan.rho[: plan.n_params]]) if plan.n_params else theta
    records, converged, reason = maximize(
        qlk.evaluate, start, n_transitions=sum(d.n_steps for d in demos),
        learning_rate=learning_rate, l2=l2, max_iter=max_iter, tol_grad=tol_grad,
        tol_obj=tol_obj, method=method, callback=callback, progress=progress, desc="fit_qlk",
        fixed=fixed_weights, n_level_params=plan.n_params,
    )  # fmt: skip
    final = records[-1].theta
    res = qlk.at(np.concatenate([final, records[-1].level_switch]))
    return FitResult(
        theta=final, weights=game.split_weights(final),
        normalized_weights=normalize_weights(game, final), posterior=res.posterior,
        levels=res.levels, history=History(tuple(records)), converged=converged, reason=reason,
        result=res, level_switch=res.level_switch, level_switch_learned=plan.mode == "learn",
    )  # fmt: skip


def _plan(
    game: Game,
    settings: QLKSettings,
    level_switch: float | Sequence[float] | str | None,
    init: float,
    fixed_levels: Sequence[int] | None,
) -> LevelSwitchPlan:
    """The level dynamics of a fit (``ValueError`` naming ``level_switch``)."""
    plan = resolve_level_switch(level_switch, game.n_agents, len(settings.levels), init=init)
    if plan.mode != "off" and fixed_levels is not None:
        raise ValueError("level_switch: fixed levels (fixed_levels) cannot switch")
    return plan


class _QLKObjective:
    """Eq. 2 (or eq. 1, or a Markov level objective) as :data:`Evaluate`, warm-started.

    Each solve starts from the previous one. ``x = [theta, p]`` with the learned switch
    probabilities ``p`` (``rho[i] = p[index[i]]``) when the plan learns them. The last few
    results are kept by ``x``, so that the final one is not solved twice.
    """

    def __init__(
        self,
        game: Game,
        demos: Sequence[Demonstration],
        settings: QLKSettings,
        prior: np.ndarray | Sequence[float] | None,
        fixed_levels: Sequence[int] | None,
        plan: LevelSwitchPlan,
    ) -> None:
        self.game, self.demos, self.settings = game, demos, settings
        self.prior, self.fixed_levels, self.plan = prior, fixed_levels, plan
        self.results: dict[bytes, ObjectiveResult] = {}
        self.last: Hierarchy | None = None

    def _solve(self, x: np.ndarray, gradients: bool) -> ObjectiveResult:
        plan, w = self.plan, self.game.n_weights
        rho = None if plan.mode == "off" else plan.rho
        if plan.mode == "learn":
            rho = np.asarray(x[w:], dtype=np.float64)[plan.index]
        return objective(
            self.game, x[:w], self.demos, self.settings, prior=self.prior,
            fixed_levels=self.fixed_levels, warm=self.last, validate=False, gradients=gradients,
            level_switch=rho, criterion="marginal" if plan.mode == "learn" else "expected",
        )  # fmt: skip

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        """``(J, dJ/dx, marginal log-likelihood, posterior)`` at ``x``."""
        res = self._solve(x, True)
        self.last = res.hierarchy
        if len(self.results) >= 4:
            self.results.pop(next(iter(self.results)))
        self.results[x.tobytes()] = res
        assert res.grad is not None
        grad = res.grad
        if self.plan.n_params:
            assert res.grad_level_switch is not None
            dp = np.bincount(self.plan.index, weights=res.grad_level_switch,
                             minlength=self.plan.n_params)  # fmt: skip
            grad = np.concatenate([grad, dp])
        return res.value, grad, res.marginal_loglik, res.posterior

    def at(self, x: np.ndarray) -> ObjectiveResult:
        """The result at ``x``: a kept one, or solved once more (warm-started)."""
        res = self.results.get(x.tobytes())
        if res is None:
            res = self._solve(x, True)
        return res
