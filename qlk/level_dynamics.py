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

RHO_MAX = 0.999
"""Upper bound of a learned switch probability (the chain must keep a positive diagonal)."""


def check_level_switch(
    value: float | Sequence[float] | np.ndarray, n_agents: int, name: str = "level_switch"
) -> np.ndarray:
    """Switch probabilities ``rho[i]`` in ``[0, 1)``, one per agent (a number is shared).

    Raises:
        ValueError: a non-number, a value outside ``[0, 1)`` or the wrong count, naming ``name``.
    """
    if isinstance(value, bool | str):
        raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}")
    try:
        rho = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}") from None
    if rho.ndim == 0:
        rho = np.full(n_agents, float(rho))
    if rho.shape != (n_agents,):
        raise ValueError(f"{name}: expected one probability or {n_agents}, got {value!r}")
    if not np.all(np.isfinite(rho) & (rho >= 0) & (rho < 1)):
        raise ValueError(f"{name}: expected probabilities in [0, 1), got {rho.tolist()}")
    return rho


def switch_matrix(rho: np.ndarray | Sequence[float], n_levels: int) -> np.ndarray:
    """``transition[i, k, l]`` of the uniform-to-others chain (module doc) for ``rho[i]``.

    With one level the chain is ``[[1]]`` whatever ``rho``.
    """
    r = np.asarray(rho, dtype=np.float64).reshape(-1)
    eye = np.eye(n_levels)
    if n_levels == 1:
        return np.ones((r.size, 1, 1))
    off = (1.0 - eye) / (n_levels - 1)
    return (1.0 - r)[:, None, None] * eye + r[:, None, None] * off


def switch_matrix_derivative(n_levels: int) -> np.ndarray:
    """``dA[k, l] / d rho`` of :func:`switch_matrix` (the same for every agent and ``rho``)."""
    if n_levels == 1:
        return np.zeros((1, 1))
    eye = np.eye(n_levels)
    return -eye + (1.0 - eye) / (n_levels - 1)


def check_transition(
    transition: np.ndarray | Sequence[Sequence[float]],
    n_agents: int,
    n_levels: int,
    name: str = "transition",
) -> np.ndarray:
    """A transition ``[K, K]`` (shared) or ``[n, K, K]`` as ``transition[i, k, l]``.

    Raises:
        ValueError: wrong shape, negative or non-finite entries, rows not summing to 1 or a
            zero diagonal entry, naming ``name``.
    """
    a = np.asarray(transition, dtype=np.float64)
    if a.shape == (n_levels, n_levels):
        a = np.broadcast_to(a, (n_agents, n_levels, n_levels))
    if a.shape != (n_agents, n_levels, n_levels):
        raise ValueError(f"{name}: expected shape ({n_levels}, {n_levels}) or "
                         f"({n_agents}, {n_levels}, {n_levels}), got {a.shape}")  # fmt: skip
    if not np.all(np.isfinite(a) & (a >= 0)):
        raise ValueError(f"{name}: expected non-negative, finite probabilities")
    sums = a.sum(axis=2)
    if not np.allclose(sums, 1.0, rtol=0, atol=1e-9):
        raise ValueError(f"{name}: each row must sum to 1, got sums {sums.round(12).tolist()}")
    if np.any(np.einsum("ikk->ik", a) <= 0):
        raise ValueError(f"{name}: expected a positive probability of keeping each level")
    return np.array(a)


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


def sample_level_path(
    rng: np.random.Generator,
    first: Sequence[int],
    n_steps: int,
    level_switch: float | Sequence[float] | np.ndarray,
    levels: Sequence[int],
) -> np.ndarray:
    """Levels ``path[t, i]`` (values of K) of the uniform-to-others chain, ``t = 0..T-1``.

    Each step after the first, agent ``i`` leaves its level with probability ``rho[i]`` for
    one of the other levels of ``levels``, uniformly. No random number is drawn for an agent
    whose ``rho`` is 0.

    Raises:
        ValueError: a first level outside ``levels`` or a bad ``level_switch``.
    """
    levels = tuple(int(k) for k in levels)
    first = tuple(int(k) for k in first)
    rho = check_level_switch(level_switch, len(first))
    for i, k in enumerate(first):
        if k not in levels:
            raise ValueError(f"levels[{i}] = {k} is not in the level set {levels}")
    path = np.empty((int(n_steps), len(first)), dtype=np.int64)
    cur = list(first)
    for t in range(int(n_steps)):
        if t > 0:
            for i, r in enumerate(rho):
                if r > 0 and len(levels) > 1 and rng.random() < r:
                    others = [k for k in levels if k != cur[i]]
                    cur[i] = others[int(rng.integers(len(others)))]
        path[t] = cur
    return path


@dataclass(frozen=True, eq=False)
class LevelSwitchPlan:
    """How a learner treats the level dynamics (:func:`resolve_level_switch`)."""

    mode: str
    """``"off"`` (fixed levels, the paper's model), ``"fixed"`` (``rho`` given) or ``"learn"``."""
    rho: np.ndarray
    """``rho[i]``: the fixed values, or the initial ones when learning (zeros when off)."""
    index: np.ndarray
    """``index[i]``: the learned parameter agent ``i`` uses (all 0 for one shared ``rho``)."""

    @property
    def n_params(self) -> int:
        """Number of learned switch probabilities (0 unless learning)."""
        return int(self.index.max()) + 1 if self.mode == "learn" else 0


def resolve_level_switch(
    spec: float | Sequence[float] | str | None,
    n_agents: int,
    n_levels: int,
    *,
    init: float = 0.1,
    name: str = "level_switch",
) -> LevelSwitchPlan:
    """Read a learner's ``level_switch`` as a :class:`LevelSwitchPlan`.

    A number (or one per agent) fixes ``rho``; 0 is the fixed-level model; ``None`` or
    ``"learn"`` learns one ``rho`` per agent; ``"shared"`` learns one ``rho`` for all agents
    (started at ``init``).

    Raises:
        ValueError: an unknown string, a value outside ``[0, 1)``, or level dynamics with a
            single level (nothing to switch to), naming ``name``.
    """
    agents = np.arange(n_agents)
    if spec is None or isinstance(spec, str):
        if spec not in (None, "learn", "shared"):
            raise ValueError(f"{name}: expected a probability in [0, 1), None, 'learn' or "
                             f"'shared', got {spec!r}")  # fmt: skip
        index = agents if spec in (None, "learn") else np.zeros(n_agents, dtype=np.int64)
        plan = LevelSwitchPlan("learn", check_level_switch(init, n_agents, f"{name} init"), index)
    else:
        rho = check_level_switch(spec, n_agents, name)
        plan = LevelSwitchPlan("fixed" if np.any(rho > 0) else "off", rho, agents)
    if plan.mode != "off" and n_levels < 2:
        raise ValueError(f"{name}: the level set has one level; there is nothing to switch to")
    return plan
