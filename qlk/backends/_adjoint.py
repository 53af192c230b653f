"""Numba kernels for the adjoint (reverse-mode) gradient of one ql-k level (eq. 3, 6-7).

Private to :mod:`qlk.adjoint`. For one level's fixed point ``Q = F(Q)``,
``F(Q)[s, a] = sum_b pi[s, b] (reward[s'] + gamma cont[s'] V(Q)[s'])`` (active ``s``), and a
source ``g[s, a] = dJ/dQ[s, a]``, the adjoint ``mu = (I - dF/dQ)^-T g`` solves

    ``mu[s', a'] = g[s', a'] + gamma cont[s'] wts[s', a'] y[s']``,
    ``y[s'] = sum_{(s, a, b): ns[s, a, b] = s', s active} pi[s, b] mu[s, a]``

(``wts = dV/dQ``). ``y`` is the discounted "occupancy" of entering ``s'``: the gradient of
``J`` with respect to ``reward[s']``. The predecessors of each state are stored once per
table as a reverse CSR (:func:`build_reverse`), so every kernel gathers (no scatter, no
atomics). The ordered kernel visits components from the
deepest to depth 0 (the reverse of the value solve): a state's predecessors are deeper or
in its own (cyclic) component.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import qlk.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = ["adjoint_sweep", "build_reverse", "pi_adjoint", "softmax_adjoint", "wave_adjoint"]


@njit(cache=True)
def build_reverse(
    ns: np.ndarray, active: np.ndarray, idx: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # pragma: no cover
    """Reverse CSR of the active transitions ``(rptr, rsa, rsb)``.

    The entries ``e`` in ``rptr[t]:rptr[t + 1]`` are the transitions ``(s, a, b)`` with
    ``ns[s, a, b] = t`` and ``s`` active, stored as flat indices ``rsa[e] = s * A + a``
    (into ``mu``) and ``rsb[e] = s * B + b`` (into ``pi``); ``idx`` only sets their dtype.
    """
    n_s, n_a, n_b = ns.shape
    rptr = np.zeros(n_s + 1, dtype=np.int64)
    for s in range(n_s):
        if active[s]:
            for a in range(n_a):
                for b in range(n_b):
                    rptr[ns[s, a, b] + 1] += 1
    for s in range(n_s):
        rptr[s + 1] += rptr[s]
    fill = rptr[:-1].copy()
    rsa = np.empty(rptr[n_s], dtype=idx.dtype)
    rsb = np.empty(rptr[n_s], dtype=idx.dtype)
    for s in range(n_s):
        if active[s]:
            for a in range(n_a):
                for b in range(n_b):
                    t = ns[s, a, b]
                    rsa[fill[t]] = s * n_a + a
                    rsb[fill[t]] = s * n_b + b
                    fill[t] += 1
    return rptr, rsa, rsb


@njit(cache=True, inline="always")
def _occupancy(
    rptr: np.ndarray, rsa: np.ndarray, rsb: np.ndarray, pi: np.ndarray, mu: np.ndarray, t: int
) -> float:  # pragma: no cover
    pi_flat = pi.reshape(-1)
    mu_flat = mu.reshape(-1)
    y = 0.0
    for e in range(rptr[t], rptr[t + 1]):
        y += pi_flat[rsb[e]] * mu_flat[rsa[e]]
    return y


@njit(parallel=True, cache=True)
def adjoint_sweep(
    rptr: np.ndarray,
    rsa: np.ndarray,
    rsb: np.ndarray,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    mu_old: np.ndarray,
    mu_new: np.ndarray,
    y: np.ndarray,
) -> float:  # pragma: no cover
    """One Jacobi sweep ``mu_new = g + gamma cont wts y(mu_old)``; writes ``y(mu_old)``.

    Returns ``max |mu_new - mu_old|`` (``inf`` if not finite).
    """
    n_s, n_a = g.shape
    res_s = np.zeros(n_s)
    for t in prange(n_s):
        yt = _occupancy(rptr, rsa, rsb, pi, mu_old, t)
        y[t] = yt
        f = gamma * cont[t] * yt
        res = 0.0
        for a in range(n_a):
            v = g[t, a] + f * wts[t, a]
            d = abs(v - mu_old[t, a])
            if not d <= res:
                res = d if d == d else np.inf
            mu_new[t, a] = v
        res_s[t] = res
    return res_s.max() if n_s else 0.0


@njit(parallel=True, cache=True)
def wave_adjoint(
    rptr: np.ndarray,
    rsa: np.ndarray,
    rsb: np.ndarray,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    mptr: np.ndarray,
    members: np.ndarray,
    cyclic: np.ndarray,
    level_ptr: np.ndarray,
    comp_order: np.ndarray,
    eps: float,
    max_inner: int,
    mu: np.ndarray,
    y: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the adjoint component by component, deepest first; returns failures.

    On exit ``mu`` is the adjoint and ``y = y(mu)`` the occupancy of every state.
    Inactive states (depth 0, like active states whose successors are all inactive) are
    visited after all active ones, since they only have predecessors.
    """
    n_a = g.shape[1]
    n_levels = level_ptr.size - 1
    fails = np.zeros(comp_order.size, dtype=np.int64)
    for dd in range(n_levels):
        d = n_levels - 1 - dd
        for j in prange(level_ptr[d], level_ptr[d + 1]):
            c = comp_order[j]
            m0 = mptr[c]
            m1 = mptr[c + 1]
            if cont[members[m0]] == 0.0:
                continue  # inactive (terminal) states are done after the loop
            if cyclic[c]:
                for m in range(m0, m1):
                    t = members[m]
                    for a in range(n_a):
                        mu[t, a] = g[t, a]
            it = 0
            done = False
            while it < max_inner:
                it += 1
                delta = 0.0
                for m in range(m0, m1):
                    t = members[m]
                    yt = _occupancy(rptr, rsa, rsb, pi, mu, t)
                    y[t] = yt
                    f = gamma * cont[t] * yt
                    for a in range(n_a):
                        v = g[t, a] + f * wts[t, a]
                        if cyclic[c]:
                            diff = abs(v - mu[t, a])
                            if not diff <= delta:
                                delta = diff if diff == diff else np.inf
                        mu[t, a] = v
                if not cyclic[c] or delta <= eps:
                    done = True
                    break
            if not done:
                fails[j] = 1
            elif cyclic[c]:  # y consistent with the final mu of the component
                for m in range(m0, m1):
                    t = members[m]
                    y[t] = _occupancy(rptr, rsa, rsb, pi, mu, t)
    for t in prange(g.shape[0]):  # inactive states last: every active state precedes them
        if cont[t] == 0.0:
            y[t] = _occupancy(rptr, rsa, rsb, pi, mu, t)
            for a in range(n_a):
                mu[t, a] = g[t, a]
    return int(fails.sum())


@njit(parallel=True, cache=True)
def pi_adjoint(
    ns: np.ndarray, mu: np.ndarray, bk: np.ndarray, cont: np.ndarray, out: np.ndarray
) -> None:  # pragma: no cover
    """``out[s, b] = sum_a mu[s, a] bk[ns[s, a, b]]`` (active ``s``; 0 otherwise): dJ/dpi_others."""
    n_s, n_a, n_b = ns.shape
    for s in prange(n_s):
        for b in range(n_b):
            acc = 0.0
            if cont[s] != 0.0:
                for a in range(n_a):
                    acc += mu[s, a] * bk[ns[s, a, b]]
            out[s, b] = acc


@njit(parallel=True, cache=True)
def softmax_adjoint(
    p: np.ndarray, gp: np.ndarray, lam: float, out: np.ndarray, accumulate: bool
) -> None:  # pragma: no cover
    """``dJ/dQ[s, a] = lam p[s, a] (gp[s, a] - sum_a' p[s, a'] gp[s, a'])`` into ``out``.

    The adjoint of ``p = softmax(lam Q)`` (eq. 4) for ``gp = dJ/dp``; added to ``out`` if
    ``accumulate``, else written.
    """
    n_s, n_a = p.shape
    for s in prange(n_s):
        m = 0.0
        for a in range(n_a):
            m += p[s, a] * gp[s, a]
        for a in range(n_a):
            v = lam * p[s, a] * (gp[s, a] - m)
            if accumulate:
                out[s, a] += v
            else:
                out[s, a] = v
