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

**Recursions** (in logs, so that no step underflows: a level whose probability is below
the float range at one step may be the only one that explains a later action): with
``log u_t = log predicted_t + l_t`` and ``log c_t = logsumexp_k log u_t`` (``c_t =
P(a_t | a_{0:t-1})``): ``log filtered_t = log u_t - log c_t``, ``log predicted_{t+1}(l) =
logsumexp_k (log filtered_t(k) + log A[k, l])``, ``log P(a_{0:T-1}) = sum_t log c_t`` (the
forward algorithm; Rabiner 1989's scaled recursions, each product a sum of logs);
``log beta_{T-1} = 0``, ``log v_t = l_{t+1} + log beta_{t+1} - log c_{t+1}``, ``log beta_t(k)
= logsumexp_l (log A[k, l] + log v_t(l))``, ``gamma_t = exp(log filtered_t + log beta_t)``.
For finite ``l``, a positive prior and a positive diagonal of ``A`` every log is finite
(``log A = -inf`` off the diagonal at ``rho = 0`` drops out of the sums).

**Gradients** (:func:`hmm_terms`), for the two objectives of :mod:`qlk.markov_objective`:
the marginal log-likelihood ``M = log P(a_{0:T-1})`` has ``dM/dl_t(k) = gamma_t(k)`` and
``dM/dA[k, l] = sum_t R_t(k, l)``, ``R_t(k, l) = filtered_t(k) v_t(l)`` (``= xi_t(k, l) /
A[k, l]``, defined at ``rho = 0`` too). The expected per-step
log-likelihood ``E = sum_t sum_k gamma_t(k) l_t(k)`` (eq. 2 generalised) is ``E_q[S]`` of the
path log-likelihood ``S = sum_t l_t(k_t)`` under the smoothed path posterior ``q``; since
``l_t(k)`` is the natural parameter of ``1[k_t = k]``, ``dE/dl_t(k) = gamma_t(k) (1 +
E[S | k_t = k] - E[S])`` and ``dE/dA[k, l] = sum_t R_t(k, l) (E[S | k_t = k, k_{t+1} = l] -
E[S])``. The conditional expectations come from one forward pass
``F_t(k) = E[sum_{tau <= t} l_tau | k_t = k, a_{0:t}]`` and one backward pass
``B_t(k) = E[sum_{tau > t} l_tau | k_t = k, a_{t+1:T-1}]``: ``E[S | k_t] = F_t + B_t`` and
``E[S | k_t, k_{t+1}] = F_t(k) + l_{t+1}(l) + B_{t+1}(l)``. At ``rho = 0`` these are the
eq. 2 terms: ``dE/dL(k) = P(k) (1 + L(k) - sum_k' P L)``. All of it is ``O(T |K|^2)``.
``F`` and ``B`` average over the neighbouring level with weights that are probabilities
(``exp`` of differences of the logs above), and ``log R_t = log filtered_t(k) + log
v_t(l)``. ``R_t(k, l)`` is at most ``1 / A[k, l]``; where ``A[k, l] = 0`` it is the ratio
of a switching path's likelihood to the data's and can exceed the float range (data that
``rho = 0`` explains ``e^1000`` times worse than one switch): the sums over steps are
formed relative to their largest term, and a result beyond the float range is the largest
float with its sign (``dexpected_da``, ``dmarginal_da`` and the ``rho`` derivatives of
:func:`_terms`).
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
    "max_likelihood_switch",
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
    log_predicted: np.ndarray
    """``log predicted`` (finite where ``predicted`` underflows to 0)."""
    log_filtered: np.ndarray
    """``log filtered`` (finite where ``filtered`` underflows to 0)."""
    step_loglik: np.ndarray
    """``step_loglik[t, i] = log c_t = log P(a_t^i | a_{0:t-1}^i)``."""
    marginal: np.ndarray
    """``marginal[i] = log P(a_{0:T-1}^i | s)``, the level paths summed out."""


_LOG_MAX = float(np.log(np.finfo(np.float64).max))
"""The log of the largest float: a derivative above it is saturated (:func:`_saturated`)."""


def _lse(x: np.ndarray, axis: int) -> np.ndarray:
    """``log sum exp`` along ``axis`` (the axis dropped); the maximum must be finite."""
    m = x.max(axis=axis, keepdims=True)
    return np.squeeze(m + np.log(np.exp(x - m).sum(axis=axis, keepdims=True)), axis=axis)


def _log(a: np.ndarray) -> np.ndarray:
    """``log a`` with ``-inf`` for 0 entries (a switch the chain rules out)."""
    with np.errstate(divide="ignore"):
        return np.log(a)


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
        loglik: ``loglik[t, i, k]`` (module doc), finite.
        transition: ``[K, K]`` or ``[n, K, K]`` (:func:`check_transition`).
        prior: the level prior of step 0 (:func:`qlk.inference.resolve_prior`).

    Returns:
        The :class:`LevelFilter`.

    Raises:
        ValueError: bad shapes, transition or prior.
    """
    ll, a, p0 = _prepared(loglik, transition, prior)
    return _forward(ll, _log(a), p0)


def _forward(ll: np.ndarray, la: np.ndarray, p0: np.ndarray) -> LevelFilter:
    """The forward recursion in logs; ``la[i, k, l] = log A_i[k, l]``."""
    n_t, n, n_k = ll.shape
    lpred = np.empty((n_t + 1, n, n_k))
    lfilt = np.empty((n_t, n, n_k))
    lc = np.empty((n_t, n))
    lpred[0] = np.log(p0)
    for t in range(n_t):
        u = lpred[t] + ll[t]
        lc[t] = _lse(u, 1)
        lfilt[t] = u - lc[t][:, None]
        lpred[t + 1] = _lse(lfilt[t][:, :, None] + la, 1)
    return LevelFilter(
        predicted=np.exp(lpred), filtered=np.exp(lfilt), log_predicted=lpred,
        log_filtered=lfilt, step_loglik=lc, marginal=lc.sum(axis=0),
    )  # fmt: skip


def _backward(ll: np.ndarray, la: np.ndarray, flt: LevelFilter) -> tuple[np.ndarray, np.ndarray]:
    """The backward recursion in logs: ``(log beta, log v)`` (module doc).

    ``log beta[t, i, k]`` is the scaled ``beta_t``; ``log v[t, i, l] = l_{t+1}(l) +
    log beta_{t+1}(l) - log c_{t+1}``, ``t = 0..T-2``.
    """
    n_t, n, n_k = ll.shape
    lbeta = np.zeros((n_t, n, n_k))
    lv = np.zeros((max(n_t - 1, 0), n, n_k))
    for t in range(n_t - 2, -1, -1):
        lv[t] = ll[t + 1] + lbeta[t + 1] - flt.step_loglik[t + 1][:, None]
        lbeta[t] = _lse(la + lv[t][:, None, :], 2)
    return lbeta, lv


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
    la = _log(a)
    flt = _forward(ll, la, p0)
    lbeta, _ = _backward(ll, la, flt)
    return flt, np.exp(flt.log_filtered + lbeta)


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
    dexpected_drho: np.ndarray | None = None
    """``d expected[i] / d rho_i = sum_kl dexpected_da[i, k, l] D[k, l]`` for the given
    ``D = d transition / d rho`` (``_terms(..., dtransition=D)``), else ``None``."""
    dmarginal_drho: np.ndarray | None = None
    """``d marginal[i] / d rho_i``, as ``dexpected_drho``."""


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


def _saturated(total: np.ndarray, log_scale: np.ndarray) -> np.ndarray:
    """``total * exp(log_scale)``, at most the largest float in size (module doc)."""
    with np.errstate(divide="ignore"):
        size = np.minimum(np.log(np.abs(total)) + log_scale, _LOG_MAX)
    return np.sign(total) * np.exp(size)


def _conditional_sums(
    ll: np.ndarray, la: np.ndarray, flt: LevelFilter, lbeta: np.ndarray, lv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The conditional sums ``(F, B)`` of the expected log-likelihood (module doc).

    ``F[t, i, k] = E[sum_{tau <= t} l_tau | k_t = k, a_{0:t}]``, ``B[t, i, k] =
    E[sum_{tau > t} l_tau | k_t = k, a_{t+1:T-1}]``; each step averages with weights that
    are probabilities (``P(k_{t-1} | k_t, a_{0:t-1})``, ``P(k_{t+1} | k_t, a_{t+1:T-1})``).
    """
    n_t = ll.shape[0]
    fwd = np.empty_like(ll)
    bwd = np.zeros_like(ll)
    if n_t:
        fwd[0] = ll[0]
    for t in range(1, n_t):
        back = np.exp(
            flt.log_filtered[t - 1][:, :, None] + la - flt.log_predicted[t][:, None, :]
        )  # [i, k, l]: P(k_{t-1}=k | k_t=l)
        fwd[t] = ll[t] + np.einsum("ikl,ik->il", back, fwd[t - 1])
    for t in range(n_t - 2, -1, -1):
        ahead = np.exp(la + lv[t][:, None, :] - lbeta[t][:, :, None])  # P(k_{t+1}=l | k_t=k)
        bwd[t] = np.einsum("ikl,il->ik", ahead, ll[t + 1] + bwd[t + 1])
    return fwd, bwd


def _terms(
    ll: np.ndarray, a: np.ndarray, p0: np.ndarray, dtransition: np.ndarray | None = None
) -> HMMTerms:
    """:func:`hmm_terms` on checked arrays.

    With ``dtransition[k, l] = dA[k, l] / d rho`` it also gives the ``rho`` derivatives
    (each summed before it is saturated, module doc).
    The formulas hold for any positive ``a`` (normalised rows are not needed), which lets
    the tests differentiate entry by entry.
    """
    n_t, n, n_k = ll.shape
    la = _log(a)
    flt = _forward(ll, la, p0)
    lbeta, lv = _backward(ll, la, flt)
    gamma = np.exp(flt.log_filtered + lbeta)
    fwd, bwd = _conditional_sums(ll, la, flt, lbeta, lv)
    expected = np.einsum("tik,tik->i", gamma, ll)
    dl = gamma * (1.0 + fwd + bwd - expected[None, :, None])
    lr = flt.log_filtered[:-1, :, :, None] + lv[:, :, None, :]  # log R_t(k, l), [t, i, k, l]
    cond = fwd[:-1, :, :, None] + (ll[1:] + bwd[1:])[:, :, None, :] - expected[None, :, None, None]
    top = lr.max(axis=0) if n_t > 1 else np.zeros((n, n_k, n_k))
    r = np.exp(lr - top)
    drho: dict[str, np.ndarray | None] = {"dexpected_drho": None, "dmarginal_drho": None}
    if dtransition is not None:
        high = top.max(axis=(1, 2))  # [i]
        w = np.exp(top - high[:, None, None]) * dtransition
        drho = {"dexpected_drho": _saturated(np.einsum("tikl,ikl->i", r * cond, w), high),
                "dmarginal_drho": _saturated(np.einsum("tikl,ikl->i", r, w), high)}  # fmt: skip
    return HMMTerms(
        filter=flt, smoothed=gamma, expected=expected, marginal=flt.marginal,
        dexpected_dl=dl, dexpected_da=_saturated((r * cond).sum(axis=0), top),
        dmarginal_da=_saturated(r.sum(axis=0), top), **drho,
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


def max_likelihood_switch(
    logliks: Sequence[np.ndarray],
    n_levels: int,
    prior: np.ndarray | Sequence[float] | None = None,
    *,
    step: float = 0.01,
) -> tuple[float, float]:
    """The maximum-likelihood shared ``rho`` for given per-step log-likelihoods.

    Maximises ``sum_d sum_i marginal`` (the level paths summed out) over one ``rho`` for
    every agent and demonstration, the weights held: on a grid of ``step`` over ``[0,
    RHO_MAX]``, then by bounded Brent search between the best point's neighbours.

    Args:
        logliks: ``logliks[d][t, i, k]`` per demonstration (module doc).
        n_levels: ``|K|``.
        prior: the level prior of step 0.
        step: the grid spacing.

    Returns:
        ``(rho, marginal)``: the maximiser and the summed marginal log-likelihood there.

    Raises:
        ValueError: no demonstrations, a bad shape or prior.
    """
    from scipy.optimize import minimize_scalar

    if not logliks:
        raise ValueError("logliks: expected at least one demonstration")
    first = np.asarray(logliks[0])
    n = first.shape[1] if first.ndim == 3 else 0
    checked = [_prepared(x, np.eye(n_levels), prior) for x in logliks]
    lls, p0 = [c[0] for c in checked], checked[0][2]

    def total(rho: float) -> float:
        la = _log(switch_matrix(np.full(n, rho), n_levels))
        return float(sum(_forward(x, la, p0).marginal.sum() for x in lls))

    grid = np.append(np.arange(0.0, RHO_MAX, step), RHO_MAX)
    values = np.array([total(float(r)) for r in grid])
    j = int(np.argmax(values))
    lo, hi = grid[max(j - 1, 0)], grid[min(j + 1, grid.size - 1)]
    res = minimize_scalar(lambda r: -total(float(r)), bounds=(lo, hi), method="bounded",
                          options={"xatol": 1e-7})  # fmt: skip
    best = (float(res.x), -float(res.fun))
    return best if best[1] >= values[j] else (float(grid[j]), float(values[j]))
