"""Numba kernels for the adjoint (reverse-mode) gradient of one ql-k level (eq. 3, 6-7).

Private to :mod:`benchmarks._baseline.adjoint`. For one level's fixed point ``Q = F(Q)``,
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

import benchmarks._baseline.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = [
    "adjoint_sweep",
    "build_reverse",
    "gather_rows",
    "pi_adjoint",
    "softmax_adjoint",
    "wave_adjoint",
]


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


@njit(cache=True)
def _self_loop_adjoint(
    rptr: np.ndarray,
    rsa: np.ndarray,
    rsb: np.ndarray,
    pi_p: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    perm: np.ndarray,
    n: int,
    mu_p: np.ndarray,
    y: np.ndarray,
) -> None:  # pragma: no cover
    """The adjoint of a one-state cycle at position ``n`` in closed form (it is linear).

    ``y = y_other + sum_self pi_e mu[n, a_e]`` with ``mu[n, a] = g[a] + f wts[a] y``
    (``f = gamma cont``) gives ``y = (y_other + sum_self pi_e g[a_e]) /
    (1 - f sum_self pi_e wts[a_e])``; the denominator is ``>= 1 - gamma`` for lse.
    """
    n_a = g.shape[1]
    t = perm[n]
    pi_flat = pi_p.reshape(-1)
    mu_flat = mu_p.reshape(-1)
    y_other = 0.0
    s_g = 0.0
    s_w = 0.0
    for e in range(rptr[n], rptr[n + 1]):
        fa = rsa[e]
        pred = fa // n_a
        pe = pi_flat[rsb[e]]
        if pred == n:
            a = fa - pred * n_a
            s_g += pe * g[t, a]
            s_w += pe * wts[t, a]
        else:
            y_other += pe * mu_flat[fa]
    f = gamma * cont[t]
    yt = (y_other + s_g) / (1.0 - f * s_w)
    y[t] = yt
    for a in range(n_a):
        mu_p[n, a] = g[t, a] + f * yt * wts[t, a]


@njit(parallel=True, cache=True)
def wave_adjoint(
    rptr: np.ndarray,
    rsa: np.ndarray,
    rsb: np.ndarray,
    pi_p: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    eps: float,
    max_inner: int,
    mu_p: np.ndarray,
    y: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the adjoint component by component, deepest first; returns failures.

    Works in the solve order of :class:`benchmarks._baseline.backends._dependency_order.Ordering` (position ``n`` is
    state ``perm[n]``): the reverse CSR is that of ``Ordering.table``, ``pi_p[n, b]`` and
    the result ``mu_p[n, a]`` are in solve order; ``g``, ``cont``, ``wts`` and the
    occupancy ``y[s]`` (every state, on exit) in state order. Inactive states (depth 0, like
    active states whose successors are all inactive) are visited after all active ones,
    since they only have predecessors.
    """
    n_a = g.shape[1]
    n_levels = level_ptr.size - 1
    fails = 0
    for dd in range(n_levels):
        d = n_levels - 1 - dd
        for j in prange(level_ptr[d], level_ptr[d + 1]):
            m0 = comp_ptr[j]
            m1 = comp_ptr[j + 1]
            cyc = comp_cyclic[j]
            if cont[perm[m0]] == 0.0:
                continue  # inactive (terminal) states are done after the loop
            if cyc and m1 - m0 == 1:
                _self_loop_adjoint(rptr, rsa, rsb, pi_p, g, cont, wts, gamma, perm, m0, mu_p, y)
                continue
            if cyc:
                for n in range(m0, m1):
                    t = perm[n]
                    for a in range(n_a):
                        mu_p[n, a] = g[t, a]
            it = 0
            done = False
            while it < max_inner:
                it += 1
                delta = 0.0
                for n in range(m0, m1):
                    t = perm[n]
                    yt = _occupancy(rptr, rsa, rsb, pi_p, mu_p, n)
                    y[t] = yt
                    f = gamma * cont[t] * yt
                    for a in range(n_a):
                        v = g[t, a] + f * wts[t, a]
                        if cyc:
                            diff = abs(v - mu_p[n, a])
                            if not diff <= delta:
                                delta = diff if diff == diff else np.inf
                        mu_p[n, a] = v
                if not cyc or delta <= eps:
                    done = True
                    break
            if not done:
                fails += 1
            elif cyc:  # y consistent with the final mu of the component
                for n in range(m0, m1):
                    y[perm[n]] = _occupancy(rptr, rsa, rsb, pi_p, mu_p, n)
    for n in prange(perm.size):  # inactive states last: every active state precedes them
        t = perm[n]
        if cont[t] == 0.0:
            y[t] = _occupancy(rptr, rsa, rsb, pi_p, mu_p, n)
            for a in range(n_a):
                mu_p[n, a] = g[t, a]
    return fails


@njit(parallel=True, cache=True)
def gather_rows(src: np.ndarray, perm: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    """``out[n] = src[perm[n]]`` (rows of a 2-D array, or entries of a 1-D one)."""
    for n in prange(perm.size):
        out[n] = src[perm[n]]


@njit(parallel=True, cache=True)
def pi_adjoint(
    table: np.ndarray,
    perm: np.ndarray,
    mu_p: np.ndarray,
    bk_p: np.ndarray,
    cont: np.ndarray,
    out: np.ndarray,
) -> None:  # pragma: no cover
    """``dJ/dpi_others``: ``out[s, b] = sum_a mu[s, a] bk[ns[s, a, b]]`` (active ``s``; else 0).

    ``table``, ``mu_p`` and ``bk_p`` in the solve order ``perm`` (position ``n`` = state
    ``perm[n]``; the identity for the caller's own order), ``cont`` and ``out`` in state order.
    """
    n_s, n_a, n_b = table.shape
    for n in prange(n_s):
        s = perm[n]
        for b in range(n_b):
            acc = 0.0
            if cont[s] != 0.0:
                for a in range(n_a):
                    acc += mu_p[n, a] * bk_p[table[n, a, b]]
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
