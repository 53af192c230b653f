"""Hidden-Markov intelligence levels: the forward filter, the smoother and their gradients.

Tian, Tomizuka and Sun, IROS 2021, keep each agent's level ``k_i`` fixed along a
demonstration (eq. 5 is Bayes' rule for a constant level). Here the level of agent ``i``
follows a Markov chain on the level set K: the level ``k_t`` acting at step ``t`` (action
``a_t``) moves to ``k_{t+1}`` with ``P(k_{t+1} = l | k_t = k) = A_i[k, l]``, started from the
level prior ``P(k_0)``. The actions given the level path are eq. 1 and eq. 4, unchanged.

**The chain.** ``A_i = (1 - rho_i) I + rho_i / (|K| - 1) (1 1^T - I)``: agent ``i`` keeps
its level with probability ``1 - rho_i`` and otherwise moves to one of the other levels,
uniformly (:func:`switch_matrix`). One parameter per agent, because a demonstration of a
few tens of steps shows a few switches at most: a full ``K x K`` matrix (``|K| (|K| - 1)``
parameters per agent) or an adjacent-only chain would be fitted to a handful of events,
and with ``K = {0, 1, 2}`` "adjacent" and "uniform" differ by one entry. ``rho = 0`` is the
paper's fixed level exactly (``A = I``); it is the same chain as the live traffic observers'
level belief (``bridge.sim`` ``LevelBelief(switch=rho)``). The functions below accept any
row-stochastic ``transition[i, k, l]`` (:func:`check_transition`).

**Index order.** ``loglik[t, i, k] = log pi_i^{K[k]}(a_t^i | s_t)`` (:func:`qlk.inference.
step_logliks`), ``t = 0..T-1``; ``transition[i, k, l]``; ``prior[i, k]``;
``predicted[t, i, k] = P(k_t = K[k] | a_{0:t-1})`` for ``t = 0..T`` (row 0: the prior, row
``T``: the level of the step after the demonstration) -- the online belief, and at ``rho = 0``
the eq. 5 posterior ``P(k | xi_{0:t})`` row for row; ``filtered[t, i, k] = P(k_t | a_{0:t})``;
``smoothed[t, i, k] = gamma_t(k) = P(k_t | a_{0:T-1})``, the offline posterior.

**Recursions** (scaled, Rabiner 1989): with ``e_t = exp(l_t - max_k l_t)``, ``u_t =
predicted_t * e_t``, ``c_t = sum_k u_t``: ``filtered_t = u_t / c_t``, ``predicted_{t+1} =
filtered_t A``, ``log P(a_{0:T-1}) = sum_t (log c_t + max_k l_t)`` (the forward algorithm);
``beta_{T-1} = 1``, ``beta_t = A (e_{t+1} beta_{t+1}) / c_{t+1}``, ``gamma_t = filtered_t
beta_t``.

**Gradients** (:func:`hmm_terms`), for the two objectives of :mod:`qlk.markov_objective`:
the marginal log-likelihood ``M = log P(a_{0:T-1})`` has ``dM/dl_t(k) = gamma_t(k)`` and
``dM/dA[k, l] = sum_t R_t(k, l)``, ``R_t(k, l) = filtered_t(k) e_{t+1}(l) beta_{t+1}(l) /
c_{t+1}`` (``= xi_t(k, l) / A[k, l]``, finite at ``rho = 0``). The expected per-step
log-likelihood ``E = sum_t sum_k gamma_t(k) l_t(k)`` (eq. 2 generalised) is ``E_q[S]`` of the
path log-likelihood ``S = sum_t l_t(k_t)`` under the smoothed path posterior ``q``; since
``l_t(k)`` is the natural parameter of ``1[k_t = k]``, ``dE/dl_t(k) = gamma_t(k) (1 +
E[S | k_t = k] - E[S])`` and ``dE/dA[k, l] = sum_t R_t(k, l) (E[S | k_t = k, k_{t+1} = l] -
E[S])``. The conditional expectations come from one forward pass
``F_t(k) = E[sum_{tau <= t} l_tau | k_t = k, a_{0:t}]`` and one backward pass
``B_t(k) = E[sum_{tau > t} l_tau | k_t = k, a_{t+1:T-1}]``: ``E[S | k_t] = F_t + B_t`` and
``E[S | k_t, k_{t+1}] = F_t(k) + l_{t+1}(l) + B_{t+1}(l)``. At ``rho = 0`` these are the
eq. 2 terms: ``dE/dL(k) = P(k) (1 + L(k) - sum_k' P L)``. All of it is ``O(T |K|^2)``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qlk.demonstration import Demonstration
from qlk.hierarchy import Hierarchy
from qlk.inference import resolve_prior, step_logliks
from qlk.level_chain import (
    RHO_MAX,
    LevelSwitchPlan,
    check_level_switch,
    check_transition,
    resolve_level_switch,
    sample_level_path,
    switch_matrix,
    switch_matrix_derivative,
)

__all__ = [
    "HMMTerms",
    "LevelFilter",
    "LevelSwitchPlan",
    "MarkovLevelPosterior",
    "RHO_MAX",
    "check_level_switch",
    "check_transition",
    "forward_backward",
    "forward_filter",
    "hmm_terms",
    "marginal_loglik",
    "markov_level_posterior",
    "resolve_level_switch",
    "sample_level_path",
    "switch_matrix",
    "switch_matrix_derivative",
]


@dataclass(frozen=True, eq=False)
class LevelFilter:
    """The forward filter of one demonstration (index order: module doc)."""

    predicted: np.ndarray
    """``predicted[t, i, k] = P(k_t = K[k] | a_{0:t-1})``, ``t = 0..T``: the online belief."""
    filtered: np.ndarray
    """``filtered[t, i, k] = P(k_t = K[k] | a_{0:t})``, ``t = 0..T-1``."""
    scale: np.ndarray
    """``scale[t, i] = c_t`` (the normaliser of step ``t``, relative to ``max_k l_t``)."""
    marginal: np.ndarray
    """``marginal[i] = log P(a_{0:T-1}^i | s)``, the level paths summed out."""


def _prepared(
    loglik: np.ndarray, transition: np.ndarray, prior: np.ndarray | Sequence[float] | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    ll = np.asarray(loglik, dtype=np.float64)
    if ll.ndim != 3:
        raise ValueError(f"loglik: expected shape [T, n, K], got {ll.shape}")
    _, n, n_k = ll.shape
    return ll, check_transition(transition, n, n_k), resolve_prior(prior, n, n_k)


def forward_filter(
    loglik: np.ndarray,
    transition: np.ndarray,
    prior: np.ndarray | Sequence[float] | None = None,
) -> LevelFilter:
    """The forward algorithm: online level beliefs and the marginal log-likelihood.

    Args:
        loglik: ``loglik[t, i, k]`` (module doc).
        transition: ``[K, K]`` or ``[n, K, K]`` (:func:`check_transition`).
        prior: the level prior of step 0 (:func:`qlk.inference.resolve_prior`).

    Returns:
        The :class:`LevelFilter`.

    Raises:
        ValueError: bad shapes, transition or prior.
    """
    ll, a, p0 = _prepared(loglik, transition, prior)
    return _forward(ll, a, p0)


def _forward(ll: np.ndarray, a: np.ndarray, p0: np.ndarray) -> LevelFilter:
    n_t, n, n_k = ll.shape
    m = ll.max(axis=2) if n_t else np.zeros((0, n))
    e = np.exp(ll - m[..., None])
    pred = np.empty((n_t + 1, n, n_k))
    filt = np.empty((n_t, n, n_k))
    scale = np.empty((n_t, n))
    pred[0] = p0
    for t in range(n_t):
        u = pred[t] * e[t]
        scale[t] = u.sum(axis=1)
        filt[t] = u / scale[t][:, None]
        pred[t + 1] = (filt[t][:, None, :] @ a)[:, 0, :]
    marginal = (np.log(scale) + m).sum(axis=0)
    return LevelFilter(predicted=pred, filtered=filt, scale=scale, marginal=marginal)


def _backward(ll: np.ndarray, a: np.ndarray, flt: LevelFilter) -> tuple[np.ndarray, np.ndarray]:
    """``beta[t, i, k]`` (scaled) and ``v[t, i, l] = e_{t+1}(l) beta_{t+1}(l) / c_{t+1}``."""
    n_t, n, n_k = ll.shape
    beta = np.ones((n_t, n, n_k))
    v = np.zeros((max(n_t - 1, 0), n, n_k))
    if n_t == 0:
        return beta, v
    e = np.exp(ll - ll.max(axis=2, keepdims=True))
    for t in range(n_t - 2, -1, -1):
        v[t] = e[t + 1] * beta[t + 1] / flt.scale[t + 1][:, None]
        beta[t] = (a @ v[t][:, :, None])[:, :, 0]
    return beta, v


def forward_backward(
    loglik: np.ndarray,
    transition: np.ndarray,
    prior: np.ndarray | Sequence[float] | None = None,
) -> tuple[LevelFilter, np.ndarray]:
    """The filter and the smoothed posterior ``smoothed[t, i, k] = gamma_t(k)``.

    Args: as :func:`forward_filter`.

    Returns:
        ``(filter, smoothed)``; ``smoothed`` is ``[T, n, K]``, rows summing to 1.

    Raises:
        ValueError: bad shapes, transition or prior.
    """
    ll, a, p0 = _prepared(loglik, transition, prior)
    flt = _forward(ll, a, p0)
    beta, _ = _backward(ll, a, flt)
    return flt, flt.filtered * beta


def marginal_loglik(
    loglik: np.ndarray,
    transition: np.ndarray,
    prior: np.ndarray | Sequence[float] | None = None,
) -> np.ndarray:
    """``marginal[i] = log sum_paths P(k_0) prod_t A[k_t, k_{t+1}] prod_t pi^{k_t}(a_t | s_t)``.

    Raises:
        ValueError: bad shapes, transition or prior.
    """
    return forward_filter(loglik, transition, prior).marginal


@dataclass(frozen=True, eq=False)
class HMMTerms:
    """Both objectives of one demonstration and their derivatives (module doc)."""

    filter: LevelFilter
    """The forward filter."""
    smoothed: np.ndarray
    """``smoothed[t, i, k] = gamma_t(k)``."""
    expected: np.ndarray
    """``expected[i] = sum_t sum_k gamma_t(k) l_t(k)`` (eq. 2 generalised)."""
    marginal: np.ndarray
    """``marginal[i] = log P(a_{0:T-1}^i)``."""
    dexpected_dl: np.ndarray
    """``d expected[i] / d loglik[t, i, k]``, ``[T, n, K]``."""
    dexpected_da: np.ndarray
    """``d expected[i] / d transition[i, k, l]``, ``[n, K, K]`` (summed over steps)."""
    dmarginal_da: np.ndarray
    """``d marginal[i] / d transition[i, k, l]``, ``[n, K, K]``; ``d marginal / d loglik``
    is ``smoothed``."""


def _safe_div(num: np.ndarray, den: np.ndarray) -> np.ndarray:
    """``num / den`` with 0 where ``den`` is 0 (a level the data rule out entirely)."""
    if np.all(den > 0):
        return num / den
    return np.divide(num, den, out=np.zeros(np.broadcast(num, den).shape), where=den > 0)


def hmm_terms(
    loglik: np.ndarray,
    transition: np.ndarray,
    prior: np.ndarray | Sequence[float] | None = None,
) -> HMMTerms:
    """Forward-backward with the gradients of both objectives (module doc).

    Args: as :func:`forward_filter`.

    Returns:
        The :class:`HMMTerms`.

    Raises:
        ValueError: bad shapes, transition or prior.
    """
    return _terms(*_prepared(loglik, transition, prior))


def _terms(ll: np.ndarray, a: np.ndarray, p0: np.ndarray) -> HMMTerms:
    """:func:`hmm_terms` on checked arrays.

    The formulas hold for any positive ``a`` (normalised rows are not needed), which lets
    the tests differentiate entry by entry.
    """
    n_t, n, n_k = ll.shape
    flt = _forward(ll, a, p0)
    beta, v = _backward(ll, a, flt)
    gamma = flt.filtered * beta
    fwd = np.empty_like(ll)  # F_t(k)
    bwd = np.zeros_like(ll)  # B_t(k)
    for t in range(n_t):
        fwd[t] = ll[t]
        if t > 0:
            carried = ((flt.filtered[t - 1] * fwd[t - 1])[:, None, :] @ a)[:, 0, :]
            fwd[t] += _safe_div(carried, flt.predicted[t])
    for t in range(n_t - 2, -1, -1):
        nxt = (a @ (v[t] * (ll[t + 1] + bwd[t + 1]))[:, :, None])[:, :, 0]
        bwd[t] = _safe_div(nxt, beta[t])
    expected = np.einsum("tik,tik->i", gamma, ll)
    dl = gamma * (1.0 + fwd + bwd - expected[None, :, None])
    r = np.einsum("tik,til->tikl", flt.filtered[:-1], v) if n_t > 1 else np.zeros((0, n, n_k, n_k))
    cond = fwd[:-1, :, :, None] + (ll[1:] + bwd[1:])[:, :, None, :] - expected[None, :, None, None]
    return HMMTerms(
        filter=flt, smoothed=gamma, expected=expected, marginal=flt.marginal,
        dexpected_dl=dl, dexpected_da=np.einsum("tikl->ikl", r * cond),
        dmarginal_da=np.einsum("tikl->ikl", r),
    )  # fmt: skip


@dataclass(frozen=True, eq=False)
class MarkovLevelPosterior:
    """Level beliefs of one demonstration under the Markov level model."""

    levels: tuple[int, ...]
    """The level set K; axis ``k`` indexes it."""
    predicted: np.ndarray
    """``predicted[t, i, k] = P(k_t | a_{0:t-1})``, ``t = 0..T`` (the online belief; at
    ``rho = 0`` the eq. 5 posterior of :func:`qlk.inference.level_posterior`)."""
    filtered: np.ndarray
    """``filtered[t, i, k] = P(k_t | a_{0:t})``, ``t = 0..T-1``."""
    smoothed: np.ndarray
    """``smoothed[t, i, k] = P(k_t | a_{0:T-1})``, ``t = 0..T-1`` (the offline posterior)."""
    marginal: np.ndarray
    """``marginal[i] = log P(a^i_{0:T-1})`` with the level paths summed out."""


def markov_level_posterior(
    hierarchy: Hierarchy,
    demo: Demonstration,
    *,
    levels: Sequence[int],
    level_switch: float | Sequence[float] | np.ndarray,
    prior: np.ndarray | Sequence[float] | None = None,
) -> MarkovLevelPosterior:
    """Filtered and smoothed level posteriors along ``demo`` for switch probabilities ``rho``.

    Args:
        hierarchy: the solved hierarchy.
        demo: the demonstration.
        levels: the level set K.
        level_switch: ``rho`` (one, or one per agent; :func:`check_level_switch`).
        prior: the level prior of step 0.

    Returns:
        The :class:`MarkovLevelPosterior`.

    Raises:
        ValueError: a bad ``level_switch``, prior or level set.
    """
    levels = tuple(int(k) for k in levels)
    rho = check_level_switch(level_switch, hierarchy.n_agents)
    ll, _ = step_logliks(hierarchy, demo, levels, gradients=False)
    flt, gamma = forward_backward(ll, switch_matrix(rho, len(levels)), prior)
    return MarkovLevelPosterior(
        levels=levels, predicted=flt.predicted, filtered=flt.filtered, smoothed=gamma,
        marginal=flt.marginal,
    )  # fmt: skip
