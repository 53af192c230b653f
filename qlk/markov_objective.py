"""The IRL objective under Markov levels (:mod:`qlk.level_dynamics`) and its exact gradient.

Two objectives of the weights ``theta`` and the switch probabilities ``rho`` (one per agent),
summed over demonstrations ``xi`` and agents ``i`` (the agents' level chains are independent
given the states, so everything factorises over agents as in eq. 5):

* ``criterion="expected"``: eq. 2 generalised,
  ``E(theta, rho) = sum_xi sum_i sum_t sum_k gamma_t(k) log pi_i^k(a_t^i | s_t)`` with the
  smoothed posterior ``gamma_t(k) = P(k_t^i = k | xi, theta, rho)``; differentiated through
  ``gamma`` as eq. 2 is through the eq. 5 posterior. At ``rho = 0`` it is eq. 2 exactly.
* ``criterion="marginal"``: the marginal log-likelihood
  ``M(theta, rho) = sum_xi sum_i log P(a^i | s, theta, rho)`` (the forward algorithm); at
  ``rho = 0`` it is the fixed-level marginal log-likelihood
  (``ObjectiveResult.marginal_loglik``).

**Which learns rho.** ``M``. It is the likelihood of the data under the model, so its
maximiser in ``rho`` is the maximum-likelihood estimate (EM on it is Baum-Welch). ``E`` is
not a likelihood of ``rho``: ``E = M - E_q[log P(path | rho)] - H(q)`` (the path prior and
the entropy of the path posterior ``q``), so its maximiser in ``rho`` trades the data's fit
against the prior probability and the entropy of the paths and is in general not the
switch rate the data show; with ``gamma`` held fixed it has no ``rho`` gradient at all. A
joint fit of ``theta`` and ``rho`` therefore maximises ``M`` in both (one function, one
optimiser); a fit with ``rho`` fixed by the user maximises ``E`` in ``theta``, which is the
paper's learner at ``rho = 0``.

**Gradients.** ``dX/dtheta = sum_xi sum_{t,i,k} (dX/dl_t(k)) dl_t(k)/dtheta`` with the
per-step coefficients of :func:`qlk.level_dynamics.hmm_terms` (``gamma`` for ``M``), either
forward (the hierarchy's ``dq``, eq. 6-7) or by the adjoint (:func:`qlk.adjoint.
adjoint_gradient` with per-step sources); ``dX/drho_i = sum (dX/dA_i[k, l]) dA[k, l]/drho``
(:func:`qlk.level_dynamics.switch_matrix_derivative`). Both are exact; a ``rho`` derivative
beyond the float range (possible only at ``rho = 0``, :mod:`qlk.level_dynamics`) is the
largest float with its sign.

Index order as :mod:`qlk.objective`; ``grad_level_switch[i]`` over agents.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qlk.adjoint import adjoint_gradient
from qlk.demonstration import Demonstration
from qlk.game import Game
from qlk.hierarchy import Hierarchy, QLKSettings, solve_hierarchy
from qlk.inference import resolve_prior, step_logliks
from qlk.level_dynamics import (
    _terms,
    check_level_switch,
    switch_matrix,
    switch_matrix_derivative,
)
from qlk.objective_result import ObjectiveResult, check_demos

__all__ = ["CRITERIA", "markov_objective"]

CRITERIA = ("expected", "marginal")
"""``criterion`` values of :func:`markov_objective` (module doc)."""
_BIG = float(np.finfo(np.float64).max)


def markov_objective(
    game: Game,
    theta: np.ndarray | Sequence[float],
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    level_switch: float | Sequence[float] | np.ndarray,
    criterion: str = "expected",
    prior: np.ndarray | Sequence[float] | None = None,
    gradients: bool = True,
    warm: Hierarchy | None = None,
    validate: bool = True,
) -> ObjectiveResult:
    """Evaluate ``E`` or ``M`` (module doc) and its exact gradient in ``theta`` and ``rho``.

    Args:
        game: the game.
        theta: flat weights ``[w_1, ..., w_n]``.
        demos: the demonstrations.
        settings: hierarchy settings (``settings.levels`` is K; ``settings.gradient``
            chooses forward or adjoint).
        level_switch: ``rho`` in ``[0, 1)``, one for all agents or one per agent.
        criterion: ``"expected"`` or ``"marginal"``.
        prior: level prior of step 0 (:func:`qlk.inference.resolve_prior`).
        gradients: compute ``grad`` and ``grad_level_switch``.
        warm: previous hierarchy for warm starts.
        validate: check every demonstration against the game first.

    Returns:
        The :class:`~qlk.objective.ObjectiveResult`: ``value`` is the chosen criterion,
        ``posterior[d, i, k]`` the smoothed posterior averaged over the steps (at ``rho = 0``
        eq. 5's final posterior), ``step_posteriors[d][t, i, k]`` the smoothed posteriors.

    Raises:
        ValueError: bad ``level_switch``, ``criterion``, prior or demonstrations.
    """
    if criterion not in CRITERIA:
        raise ValueError(f"criterion: expected one of {CRITERIA}, got {criterion!r}")
    n, levels = game.n_agents, settings.levels
    rho = check_level_switch(level_switch, n)
    check_demos(game, demos, validate)
    p = resolve_prior(prior, n, len(levels))
    adjoint = gradients and settings.gradient_method == "adjoint"
    forward = gradients and not adjoint
    hier = solve_hierarchy(game, theta, settings, gradients=forward, warm=warm)
    trans = switch_matrix(rho, len(levels))
    dtrans = switch_matrix_derivative(len(levels))
    value = marginal = 0.0
    grad = np.zeros(game.n_weights) if forward else None
    grad_rho = np.zeros(n)
    coefs, posts, lls, steps = [], [], [], []
    for demo in demos:
        ll, dll = step_logliks(hier, demo, levels, gradients=forward)
        terms = _terms(ll, trans, p, dtrans)  # trans and p are checked
        value += float(terms.expected.sum() if criterion == "expected" else terms.marginal.sum())
        marginal += float(terms.marginal.sum())
        coef = terms.dexpected_dl if criterion == "expected" else terms.smoothed
        drho = terms.dexpected_drho if criterion == "expected" else terms.dmarginal_drho
        assert drho is not None
        with np.errstate(over="ignore"):  # a saturated derivative stays the largest float
            grad_rho = np.clip(grad_rho + drho, -_BIG, _BIG)
        if grad is not None and dll is not None:
            grad += np.einsum("tik,tikw->w", coef, dll)
        coefs.append(coef)
        steps.append(terms.smoothed)
        posts.append(terms.smoothed.mean(axis=0) if demo.n_steps else p.copy())
        lls.append(ll.sum(axis=0))
    if adjoint:
        grad = adjoint_gradient(
            game, hier, demos, settings, levels=levels, posterior=np.array(posts),
            loglik=np.array(lls), step_coef=coefs,
        )  # fmt: skip
    return ObjectiveResult(
        value=value, grad=grad, marginal_loglik=marginal, posterior=np.array(posts),
        loglik=np.array(lls).reshape(len(demos), n, len(levels)), levels=levels,
        hierarchy=hier, n_transitions=int(sum(d.n_steps for d in demos)),
        level_switch=rho, grad_level_switch=grad_rho if gradients else None,
        step_posteriors=tuple(steps), criterion=criterion,
    )  # fmt: skip
