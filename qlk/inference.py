"""Level inference: the posterior over intelligence levels along a demonstration (eq. 5).

Tian, Tomizuka and Sun, IROS 2021, eq. 5: recursive Bayes,
``P(k_i | xi_{0:t}) ∝ pi_i^k(a_{t-1}^i | s_{t-1}) P(k_i | xi_{0:t-1})``, started from the
prior ``P(k_i)`` (uniform over K by default). Agents act independently given the state,
so the posterior factorises over agents. Unrolled, the recursion is
``log P(k | xi_{0:t}) = log P(k) + L_t(k) - log sum_k' P(k') exp(L_t(k'))`` with the
cumulative log-likelihood ``L_t(k) = sum_{tau < t} log pi^k(a_tau | s_tau)``; this is how it
is computed (stable for long trajectories). Its gradient with respect to the flat weights
``theta`` starts at zero (the prior does not depend on ``theta``) and is
``dP_t(k) = P_t(k) (dL_t(k) - sum_k' P_t(k') dL_t(k'))``.

Index order: ``posterior[t, i, k]`` (``t = 0..T``, ``k`` indexing the level set K),
``dposterior[t, i, k, w]``, ``loglik[i, k] = L_T(k)`` of agent ``i``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qlk.demonstration import Demonstration
from qlk.hierarchy import Hierarchy

__all__ = [
    "LevelPosterior",
    "level_posterior",
    "pair_level_posterior",
    "resolve_prior",
    "step_logliks",
]


@dataclass(frozen=True, eq=False)
class LevelPosterior:
    """Level posterior of one demonstration (eq. 5) and its gradient."""

    levels: tuple[int, ...]
    """The level set K; axis ``k`` indexes it."""
    posterior: np.ndarray
    """``posterior[t, i, k] = P(k_i = K[k] | xi_{0:t}, w)``, ``t = 0..T`` (``t = 0``: prior)."""
    dposterior: np.ndarray | None
    """``dposterior[t, i, k, w]`` or ``None``."""
    loglik: np.ndarray
    """``loglik[i, k] = sum_t log pi_i^k(a_t^i | s_t)`` (eq. 1, per agent)."""
    dloglik: np.ndarray | None
    """``dloglik[i, k, w]`` or ``None``."""

    @property
    def final(self) -> np.ndarray:
        """``posterior[T]``: ``[n, K]``."""
        return self.posterior[-1]


def resolve_prior(
    prior: np.ndarray | Sequence[float] | None, n_agents: int, n_levels: int
) -> np.ndarray:
    """The level prior as ``prior[i, k]`` (strictly positive rows summing to 1).

    Args:
        prior: ``None`` (uniform over K), ``[K]`` (shared by all agents) or ``[n, K]``.
        n_agents: number of agents n.
        n_levels: ``|K|``.

    Raises:
        ValueError: wrong shape, non-positive entries or rows not summing to 1.
    """
    if prior is None:
        return np.full((n_agents, n_levels), 1.0 / n_levels)
    p = np.asarray(prior, dtype=np.float64)
    if p.shape == (n_levels,):
        p = np.broadcast_to(p, (n_agents, n_levels))
    if p.shape != (n_agents, n_levels):
        raise ValueError(
            f"prior: expected shape ({n_levels},) or ({n_agents}, {n_levels}), got {p.shape}"
        )
    if not np.all(np.isfinite(p) & (p > 0)):
        raise ValueError("prior: expected strictly positive, finite probabilities")
    if not np.allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-9):
        raise ValueError(f"prior: each row must sum to 1, got sums {p.sum(axis=1).tolist()}")
    return np.array(p)


def step_logliks(
    hierarchy: Hierarchy, demo: Demonstration, levels: Sequence[int], *, gradients: bool
) -> tuple[np.ndarray, np.ndarray | None]:
    """Per-step log-likelihoods ``l[t, i, k] = log pi_i^{K[k]}(a_t^i | s_t)`` and ``dl[t,i,k,w]``.

    Raises:
        ValueError: a level of K is not in the hierarchy, or the agent count differs.
    """
    n = hierarchy.n_agents
    if demo.n_agents != n:
        raise ValueError(f"demonstration: has {demo.n_agents} agents, the hierarchy has {n}")
    for k in levels:
        if not 0 <= k <= hierarchy.max_level:
            raise ValueError(f"levels: level {k} is not solved (max level {hierarchy.max_level})")
    if gradients and hierarchy.dq is None:
        raise ValueError("hierarchy: solved without gradients; use gradients=True")
    s = demo.states[:-1]
    n_t, n_k, n_w = demo.n_steps, len(levels), hierarchy.theta.shape[0]
    ll = np.empty((n_t, n, n_k))
    dll = np.empty((n_t, n, n_k, n_w)) if gradients else None
    rows = np.arange(n_t)
    for i in range(n):
        a = demo.actions[:, i]
        lam = hierarchy.rationality[i]
        for kk, k in enumerate(levels):
            # log-softmax from Q (eq. 4), stable even where pi underflows
            z = lam * hierarchy.q[i][k][s]  # [T, A_i]
            z = z - z.max(axis=1, keepdims=True)
            lse = np.log(np.exp(z).sum(axis=1))
            ll[:, i, kk] = z[rows, a] - lse
            if dll is not None and hierarchy.dq is not None:
                pi = np.exp(z - lse[:, None])
                dq = hierarchy.dq[i][k][s]  # [T, A_i, W]
                mean = np.einsum("ta,taw->tw", pi, dq)
                dll[:, i, kk, :] = lam * (dq[rows, a, :] - mean)
    return ll, dll


def level_posterior(
    hierarchy: Hierarchy,
    demo: Demonstration,
    *,
    levels: Sequence[int],
    prior: np.ndarray | Sequence[float] | None = None,
    gradients: bool = True,
) -> LevelPosterior:
    """Recursive-Bayes level posterior along ``demo`` (eq. 5) and its gradient.

    Args:
        hierarchy: solved hierarchy (with gradients if ``gradients``).
        demo: the demonstration (assumed validated against the game).
        levels: the level set K.
        prior: see :func:`resolve_prior`.
        gradients: also compute ``dposterior`` and ``dloglik``.

    Returns:
        The :class:`LevelPosterior`.
    """
    levels = tuple(int(k) for k in levels)
    n = hierarchy.n_agents
    log_prior = np.log(resolve_prior(prior, n, len(levels)))
    ll, dll = step_logliks(hierarchy, demo, levels, gradients=gradients)
    cum = np.concatenate([np.zeros((1, n, len(levels))), np.cumsum(ll, axis=0)])
    logp = log_prior[None] + cum
    logp -= logp.max(axis=2, keepdims=True)
    post = np.exp(logp)
    post /= post.sum(axis=2, keepdims=True)
    dpost = dloglik = None
    if dll is not None:
        dcum = np.concatenate([np.zeros((1, *dll.shape[1:])), np.cumsum(dll, axis=0)])
        mean = np.einsum("tik,tikw->tiw", post, dcum)
        dpost = post[..., None] * (dcum - mean[:, :, None, :])
        dloglik = dcum[-1]
    return LevelPosterior(
        levels=levels, posterior=post, dposterior=dpost, loglik=cum[-1], dloglik=dloglik
    )


def pair_level_posterior(loglik: np.ndarray, prior: np.ndarray) -> np.ndarray:
    """Joint posterior of a pair's two levels from their likelihoods and a joint prior.

    Eq. 5 with a prior over level *pairs*: the agents act independently given the state,
    so ``P(k_1, k_2 | xi) ∝ P(k_1, k_2) exp(L(k_1) + L(k_2))``. A joint prior keeps the
    pairing of levels a population shows (for example, no pair of two ql-0 drivers).

    Args:
        loglik: ``loglik[i, k] = sum_t log pi_i^{K[k]}(a_t^i | s_t)`` of the two agents
            (:attr:`LevelPosterior.loglik`; zeros for a trajectory without actions).
        prior: ``prior[k_1, k_2]`` over ``K x K``, non-negative with a positive sum.

    Returns:
        ``post[k_1, k_2]`` (sums to 1; zero where the prior is zero).

    Raises:
        ValueError: shapes that do not match, or a prior without mass.
    """
    ll = np.asarray(loglik, dtype=np.float64)
    p = np.asarray(prior, dtype=np.float64)
    if ll.ndim != 2 or ll.shape[0] != 2 or p.shape != (ll.shape[1], ll.shape[1]):
        raise ValueError(f"pair_level_posterior: loglik [2, K] and prior [K, K] expected, got "
                         f"{ll.shape} and {p.shape}")
    if not np.all(np.isfinite(p)) or np.any(p < 0) or p.sum() <= 0:
        raise ValueError("pair_level_posterior: prior must be non-negative with a positive sum")
    with np.errstate(divide="ignore"):
        logp = np.log(p) + ll[0][:, None] + ll[1][None, :]
    logp -= logp.max()
    post = np.exp(logp)
    return post / post.sum()
