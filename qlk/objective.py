"""The cognition-aware IRL objective (eq. 2) and its exact gradient.

Tian, Tomizuka and Sun, IROS 2021:

* eq. 1: ``log P(xi | w, kbar) = sum_t sum_i log pi_i^{k_i}(a_t^i | s_t)``.
* eq. 2: ``J(w) = sum_xi sum_kbar P(kbar | xi, w) log P(xi | w, kbar)``. The joint level
  posterior is the product of the per-agent posteriors (eq. 5) and the log-likelihood is a
  sum over agents, so ``J = sum_xi sum_i sum_k P(k_i = k | xi) L_i(k)`` and
  ``dJ = sum_xi sum_i sum_k (dP(k_i = k | xi) L_i(k) + P(k_i = k | xi) dL_i(k))`` -- the
  gradient includes the dependence through the posterior.
* Marginal log-likelihood (metric): ``sum_xi log sum_kbar P(xi | w, kbar) P(kbar)``
  ``= sum_xi sum_i log sum_k P(k) exp(L_i(k))`` for a factorised prior.

Fixed-level mode (``fixed_levels=(k_1, ..., k_n)``, e.g. PR2's "every agent is level 1")
is the plain log-likelihood eq. 1 summed over demonstrations.

Index order: ``posterior[d, i, k]``, ``loglik[d, i, k]`` (``d`` demonstration, ``k`` over
the result's ``levels``), ``grad[w]`` over ``theta = [w_1, ..., w_n]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import replace

import numpy as np

from qlk.adjoint import adjoint_gradient
from qlk.demonstration import Demonstration
from qlk.game import Game
from qlk.hierarchy import Hierarchy, QLKSettings, solve_hierarchy
from qlk.inference import level_posterior, resolve_prior, step_logliks
from qlk.markov_objective import markov_objective
from qlk.objective_result import ObjectiveResult, check_demos

__all__ = ["ObjectiveResult", "check_demos", "objective"]


def objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    prior: np.ndarray | Sequence[float] | None = None,
    gradients: bool = True,
    warm: Hierarchy | None = None,
    fixed_levels: Sequence[int] | None = None,
    validate: bool = True,
    level_switch: float | Sequence[float] | np.ndarray | None = None,
    criterion: str = "expected",
) -> ObjectiveResult:
    """Evaluate eq. 2 (or eq. 1 with ``fixed_levels``) and its exact gradient.

    The hierarchy is solved once (with gradients if asked) and used for both. With
    ``level_switch`` the levels follow a Markov chain (:func:`qlk.markov_objective.
    markov_objective`, also for ``rho = 0``).

    Args:
        game: the game.
        theta: flat weights ``[w_1, ..., w_n]``.
        demos: the demonstrations.
        settings: hierarchy settings; ``settings.levels`` is the level set K.
        prior: level prior (see :func:`qlk.inference.resolve_prior`); ignored with fixed levels.
        gradients: compute ``grad``.
        warm: previous hierarchy for warm starts.
        fixed_levels: one level per agent: plain log-likelihood at those levels.
        validate: check every demonstration against the game first.
        level_switch: switch probability ``rho`` (one, or one per agent) of the Markov level
            model, or ``None`` (fixed levels).
        criterion: with ``level_switch``: ``"expected"`` or ``"marginal"``.

    Returns:
        The :class:`ObjectiveResult`.

    Raises:
        ValueError: empty or invalid demonstrations, bad prior or fixed levels, a level
            switch with fixed levels.
    """
    if level_switch is not None:
        if fixed_levels is not None:
            raise ValueError("level_switch: fixed levels (fixed_levels) cannot switch")
        return markov_objective(
            game, theta, demos, settings, level_switch=level_switch, criterion=criterion,
            prior=prior, gradients=gradients, warm=warm, validate=validate,
        )  # fmt: skip
    if gradients and settings.gradient_method == "adjoint":
        return _adjoint_objective(game, theta, demos, settings, prior, warm, fixed_levels,
                                  validate)  # fmt: skip
    check_demos(game, demos, validate)
    if fixed_levels is not None:
        return _fixed_level_objective(game, theta, demos, settings, fixed_levels, gradients, warm)
    return _posterior_objective(game, theta, demos, settings, prior, gradients, warm)


def _fixed_level_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    fixed_levels: Sequence[int],
    gradients: bool,
    warm: Hierarchy | None,
) -> ObjectiveResult:
    """Eq. 1: the plain log-likelihood with agent ``i`` at level ``fixed_levels[i]``.

    Raises:
        ValueError: not one non-negative level per agent.
    """
    n = game.n_agents
    n_trans = int(sum(d.n_steps for d in demos))
    fixed = tuple(int(k) for k in fixed_levels)
    if len(fixed) != n or any(k < 0 for k in fixed):
        raise ValueError(
            f"fixed_levels: expected {n} non-negative levels (one per agent), got {fixed}"
        )
    levels = tuple(sorted(set(fixed)))
    hier = solve_hierarchy(
        game, theta, replace(settings, levels=levels), gradients=gradients, warm=warm
    )
    idx = [levels.index(k) for k in fixed]
    lls, posts = [], []
    grad = np.zeros(game.n_weights) if gradients else None
    for demo in demos:
        ll, dll = step_logliks(hier, demo, levels, gradients=gradients)
        lls.append(ll.sum(axis=0))
        onehot = np.zeros((n, len(levels)))
        onehot[np.arange(n), idx] = 1.0
        posts.append(onehot)
        if grad is not None and dll is not None:
            grad += sum(dll[:, i, idx[i], :].sum(axis=0) for i in range(n))
    loglik = np.array(lls).reshape(len(demos), n, len(levels))
    value = float(sum(loglik[:, i, idx[i]].sum() for i in range(n)))
    return ObjectiveResult(
        value=value,
        grad=grad,
        marginal_loglik=value,
        posterior=np.array(posts),
        loglik=loglik,
        levels=levels,
        hierarchy=hier,
        n_transitions=n_trans,
        criterion="loglik",
    )


def _posterior_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    prior: np.ndarray | Sequence[float] | None,
    gradients: bool,
    warm: Hierarchy | None,
) -> ObjectiveResult:
    """Eq. 2: the expected log-likelihood over each demonstration's level posterior.

    Raises:
        ValueError: a bad prior.
    """
    n = game.n_agents
    n_trans = int(sum(d.n_steps for d in demos))
    levels = settings.levels
    p = resolve_prior(prior, n, len(levels))
    hier = solve_hierarchy(game, theta, settings, gradients=gradients, warm=warm)
    value = 0.0
    marginal = 0.0
    grad = np.zeros(game.n_weights) if gradients else None
    posts, lls = [], []
    for demo in demos:
        lp = level_posterior(hier, demo, levels=levels, prior=p, gradients=gradients)
        post, ll = lp.final, lp.loglik
        value += float(np.sum(post * ll))
        z = np.log(p) + ll
        m = z.max(axis=1)
        marginal += float(np.sum(m + np.log(np.exp(z - m[:, None]).sum(axis=1))))
        if grad is not None:
            assert lp.dposterior is not None and lp.dloglik is not None
            grad += np.einsum("ikw,ik->w", lp.dposterior[-1], ll)
            grad += np.einsum("ik,ikw->w", post, lp.dloglik)
        posts.append(post)
        lls.append(ll)
    return ObjectiveResult(
        value=value,
        grad=grad,
        marginal_loglik=marginal,
        posterior=np.array(posts),
        loglik=np.array(lls),
        levels=levels,
        hierarchy=hier,
        n_transitions=n_trans,
    )


def _adjoint_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    prior: np.ndarray | Sequence[float] | None,
    warm: Hierarchy | None,
    fixed_levels: Sequence[int] | None,
    validate: bool,
) -> ObjectiveResult:
    """:func:`objective` with the gradient by the adjoint method (:mod:`qlk.adjoint`).

    ``result.hierarchy`` is solved without gradients (pass it as ``warm=`` to the next call).

    Raises:
        ValueError: as :func:`objective`.
        RuntimeError: an adjoint solve did not converge within ``settings.max_sweeps``.
    """
    res = objective(
        game, theta, demos, settings, prior=prior, gradients=False, warm=warm,
        fixed_levels=fixed_levels, validate=validate,
    )  # fmt: skip
    grad = adjoint_gradient(
        game, res.hierarchy, demos, settings, levels=res.levels, posterior=res.posterior,
        loglik=res.loglik, fixed_levels=fixed_levels,
    )  # fmt: skip
    return replace(res, grad=grad)
