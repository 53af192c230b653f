"""Reference backend: plain vectorised numpy (no Python loops over states).

Solves one level of the ql-k hierarchy (Tian, Tomizuka and Sun, IROS 2021, eq. 3) by
Jacobi value iteration and, optionally, its forward gradient (eq. 6-7) by iterating the
linear gradient recursion at the converged values. This is the yardstick every faster
backend is compared with.
"""

from __future__ import annotations

import numpy as np

from benchmarks._baseline.backends.base import LevelSolution
from qlk.smoothmax import SmoothMax, smooth_max, smooth_max_weights

__all__ = ["solve_level"]

def _gather_sum(coef: np.ndarray, ns: np.ndarray, x: np.ndarray) -> np.ndarray:
    """``out[s, a, w] = sum_b coef[s, a, b] * x[ns[s, a, b], w]``, one weight at a time.

    Gathering from contiguous rows of ``x.T`` keeps the temporary at ``[S, A, B]``.
    """
    xt = np.ascontiguousarray(x.T)
    out = np.empty((x.shape[1], *ns.shape[:2]))
    for w in range(x.shape[1]):
        np.einsum("sab,sab->sa", coef, xt[w][ns], out=out[w])
    return np.moveaxis(out, 0, -1)


def _validate(
    ns: np.ndarray, reward: np.ndarray, cont: np.ndarray, pi_others: np.ndarray
) -> tuple[int, int, int]:
    if ns.ndim != 3 or not np.issubdtype(ns.dtype, np.integer):
        raise ValueError(
            f"next_state: expected an integer array [S, A, B], got {ns.dtype} {ns.shape}"
        )
    n_s, n_a, n_b = ns.shape
    if ns.size and (ns.min() < 0 or ns.max() >= n_s):
        raise ValueError(f"next_state: entries must lie in [0, {n_s})")
    if reward.shape != (n_s,):
        raise ValueError(f"reward: expected shape ({n_s},), got {reward.shape}")
    if cont.shape != (n_s,):
        raise ValueError(f"cont: expected shape ({n_s},), got {cont.shape}")
    if pi_others.shape != (n_s, n_b):
        raise ValueError(f"pi_others: expected shape ({n_s}, {n_b}), got {pi_others.shape}")
    return n_s, n_a, n_b


def solve_level(
    next_state: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    pi_others: np.ndarray,
    *,
    gamma: float,
    smooth: SmoothMax,
    tol: float = 1e-10,
    max_sweeps: int = 10_000,
    q_init: np.ndarray | None = None,
    dreward: np.ndarray | None = None,
    dpi_others: np.ndarray | None = None,
    dq_init: np.ndarray | None = None,
) -> LevelSolution:
    """Solve the ql-k fixed point of one agent against the others' policy (eq. 3, 6-7).

    Fixed point: ``Q[s, a] = sum_b pi_others[s, b] (reward[s'] + gamma cont[s'] V[s'])``
    with ``s' = next_state[s, a, b]`` and ``V = smooth_max(Q)``; rows of terminal ``s``
    are 0. Jacobi sweeps from ``q_init`` (default: the immediate term) until
    ``max |Q_new - Q| <= tol``. If ``dreward`` is given, the forward gradient
    ``dQ[s, a, w] = sum_b dpi_others[s, b, w] (reward[s'] + gamma cont[s'] V[s'])
    + pi_others[s, b] (dreward[s', w] + gamma cont[s'] sum_a' dV/dQ[s', a'] dQ[s', a', w])``
    is then iterated (linear, at the converged ``Q``) from ``dq_init`` (default: its
    immediate term) to the same absolute ``tol``.

    Args:
        next_state: ``next_state[s, a, b]`` (int): the agent's own action ``a`` second, the
            others' joint action ``b`` (C-order flattening of the other agents' actions,
            in agent order, skipping the agent) last.
        reward: ``reward[s]``, the agent's reward for entering ``s``.
        cont: ``cont[s] = 1 - terminal[s]`` (float, 0 or 1).
        pi_others: ``pi_others[s, b]``, the others' joint ql-(k-1) policy (rows sum to 1).
        gamma: discount factor in [0, 1).
        smooth: resolved smooth-max settings.
        tol: absolute convergence tolerance on ``Q`` (and ``dQ``).
        max_sweeps: maximum sweeps for each of the value and the gradient iteration.
        q_init: warm start ``[S, A]``.
        dreward: ``dreward[s, w] = d reward[s] / d theta[w]``; enables the gradient.
        dpi_others: ``dpi_others[s, b, w]``; ``None`` = zeros.
        dq_init: warm start of the gradient ``[S, A, W]``.

    Returns:
        The :class:`LevelSolution`.

    Raises:
        ValueError: shape mismatches, p-norm without contraction or with non-positive Q.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    ns = np.asarray(next_state)
    reward = np.asarray(reward, dtype=np.float64)
    cont = np.asarray(cont, dtype=np.float64)
    pi_others = np.asarray(pi_others, dtype=np.float64)
    n_a = _validate(ns, reward, cont, pi_others)[1]
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma: expected 0 <= gamma < 1, got {gamma}")
    smooth.check_contraction(gamma, n_a)
    if max_sweeps < 1:
        raise ValueError(f"max_sweeps: expected >= 1, got {max_sweeps}")
    active = cont > 0
    pw = pi_others[:, None, :] * active[:, None, None]  # [S, 1, B]; terminal rows 0
    g_next = gamma * cont[ns]  # [S, A, B]
    coef = pw * g_next  # [S, A, B]
    q, sweeps, residual = _values(ns, reward, pw, coef, active, smooth, q_init, tol, max_sweeps)
    if dreward is None:
        return LevelSolution(q=q, dq=None, sweeps=sweeps, residual=residual)
    dq, g_sweeps, d_residual = _gradient(
        ns, reward, pw, g_next, coef, active, q, smooth, dreward, dpi_others, dq_init, tol,
        max_sweeps,
    )  # fmt: skip
    return LevelSolution(q=q, dq=dq, sweeps=sweeps + g_sweeps, residual=max(residual, d_residual))


def _values(
    ns: np.ndarray,
    reward: np.ndarray,
    pw: np.ndarray,
    coef: np.ndarray,
    active: np.ndarray,
    smooth: SmoothMax,
    q_init: np.ndarray | None,
    tol: float,
    max_sweeps: int,
) -> tuple[np.ndarray, int, float]:
    """Jacobi sweeps of the value fixed point from ``q_init`` (default: the immediate term).

    Returns:
        ``(q, sweeps, residual)``.

    Raises:
        ValueError: ``q_init`` of the wrong shape.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    n_s, n_a = ns.shape[:2]
    imm = np.einsum("sxb,sab->sa", pw, reward[ns])
    if q_init is None:
        q = imm.copy()
    else:
        q = np.asarray(q_init, dtype=np.float64)
        if q.shape != (n_s, n_a):
            raise ValueError(f"q_init: expected shape ({n_s}, {n_a}), got {q.shape}")
        q = q * active[:, None]
    sweeps = 0
    residual = np.inf
    while True:
        v = smooth_max(q, smooth, active=active)
        q_new = imm + np.einsum("sab,sab->sa", coef, v[ns])
        residual = float(np.max(np.abs(q_new - q))) if q.size else 0.0
        q = q_new
        sweeps += 1
        if residual <= tol:
            break
        if sweeps >= max_sweeps:
            raise RuntimeError(
                f"solve_level: value iteration not converged after {sweeps} sweeps "
                f"(residual {residual:.3g} > tol {tol:.3g})"
            )
    return q, sweeps, residual


def _gradient(
    ns: np.ndarray,
    reward: np.ndarray,
    pw: np.ndarray,
    g_next: np.ndarray,
    coef: np.ndarray,
    active: np.ndarray,
    q: np.ndarray,
    smooth: SmoothMax,
    dreward: np.ndarray,
    dpi_others: np.ndarray | None,
    dq_init: np.ndarray | None,
    tol: float,
    max_sweeps: int,
) -> tuple[np.ndarray, int, float]:
    """Jacobi sweeps of the linear gradient recursion at the converged ``q``.

    Returns:
        ``(dq, sweeps, residual)``.

    Raises:
        ValueError: ``dreward``, ``dpi_others`` or ``dq_init`` of the wrong shape.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    n_s, n_a, n_b = ns.shape
    dreward = np.asarray(dreward, dtype=np.float64)
    if dreward.ndim != 2 or dreward.shape[0] != n_s:
        raise ValueError(f"dreward: expected shape ({n_s}, W), got {dreward.shape}")
    n_w = dreward.shape[1]
    v = smooth_max(q, smooth, active=active)
    wts = smooth_max_weights(q, smooth, active=active)
    g_imm = _gather_sum(np.broadcast_to(pw, ns.shape), ns, dreward)
    if dpi_others is not None:
        dpi = np.asarray(dpi_others, dtype=np.float64)
        if dpi.shape != (n_s, n_b, n_w):
            raise ValueError(f"dpi_others: expected shape ({n_s}, {n_b}, {n_w}), got {dpi.shape}")
        target = reward[ns] + g_next * v[ns]  # [S, A, B]
        g_imm += np.einsum("sbw,sab->saw", dpi * active[:, None, None], target)
    if dq_init is None:
        dq = g_imm.copy()
    else:
        dq = np.asarray(dq_init, dtype=np.float64)
        if dq.shape != (n_s, n_a, n_w):
            raise ValueError(f"dq_init: expected shape ({n_s}, {n_a}, {n_w}), got {dq.shape}")
        dq = dq * active[:, None, None]
    g_sweeps = 0
    d_residual = np.inf
    while True:
        dv = np.einsum("sa,saw->sw", wts, dq)
        dq_new = g_imm + _gather_sum(coef, ns, dv)
        d_residual = float(np.max(np.abs(dq_new - dq))) if dq.size else 0.0
        dq = dq_new
        g_sweeps += 1
        if d_residual <= tol:
            break
        if g_sweeps >= max_sweeps:
            raise RuntimeError(
                f"solve_level: gradient iteration not converged after {g_sweeps} sweeps "
                f"(residual {d_residual:.3g} > tol {tol:.3g})"
            )
    return dq, g_sweeps, d_residual
