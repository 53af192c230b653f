"""Numba kernels for the adjoint (reverse-mode) gradient of one ql-k level (eq. 3, 6-7).

Private to :mod:`qlk.adjoint`. For one level's fixed point ``Q = F(Q)``,
``F(Q)[s, a] = sum_b pi[s, b] (reward[s'] + gamma cont[s'] V(Q)[s'])`` (active ``s``), and a
source ``g[s, a] = dJ/dQ[s, a]``, the adjoint ``mu = (I - dF/dQ)^-T g`` solves

    ``mu[s', a'] = g[s', a'] + gamma cont[s'] wts[s', a'] y[s']``,
    ``y[s'] = sum_{(s, a, b): ns[s, a, b] = s', s active} pi[s, b] mu[s, a]``

(``wts = dV/dQ``). ``y`` is the discounted "occupancy" of entering ``s'``: the gradient of
``J`` with respect to ``reward[s']``.

The ordered kernel (:func:`push_adjoint`) visits components from the deepest to depth 0
(the reverse of the value solve): a state's predecessors are deeper or in its own (cyclic)
component, so its ``y`` is complete when it is reached. Each state then pushes
``pi[s, b] mu[s, a]`` to its successors along the forward table in solve order (the
ordering's own table: no reverse table is stored) and forms ``dJ/dpi_others`` from the same
rows. The states of one depth run in :data:`NCHUNK` fixed chunks in parallel, each pushing
into its own row of ``ybuf[c, n]`` (no atomics; the sums do not depend on the threads).
The Jacobi kernel (:func:`adjoint_sweep`, for tables without a useful ordering) gathers
over a reverse CSR (:func:`build_reverse`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import qlk.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = [
    "NCHUNK",
    "adjoint_sweep",
    "build_reverse",
    "gather_rows",
    "pi_adjoint",
    "push_adjoint",
    "softmax_adjoint",
    "wave_adjoint",
]

NCHUNK = 4
"""Fixed chunks of a depth's components in :func:`push_adjoint` (rows of its ``ybuf``)."""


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

    Works in the solve order of :class:`qlk.backends._dependency_order.Ordering` (position ``n`` is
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


@njit(cache=True, inline="always")
def _push_row(
    table: np.ndarray,
    n: int,
    t: int,
    pi: np.ndarray,
    mu: np.ndarray,
    bk_p: np.ndarray,
    yrow: np.ndarray,
    gp: np.ndarray,
    lo: int,
    hi: int,
) -> None:  # pragma: no cover
    """Push ``pi[t, b] mu[a]`` of position ``n`` (state ``t``) to ``yrow[table[n, a, b]]``.

    Successor positions in ``lo:hi`` (the state's own component) are left out. Writes
    ``gp[b] = sum_a mu[a] bk_p[table[n, a, b]]`` (every successor).
    """
    n_a = table.shape[1]
    n_b = table.shape[2]
    for b in range(n_b):
        gp[b] = 0.0
    for a in range(n_a):
        m = mu[a]
        for b in range(n_b):
            sp = table[n, a, b]
            gp[b] += m * bk_p[sp]
            if sp < lo or sp >= hi:
                yrow[sp] += pi[t, b] * m


@njit(cache=True, inline="always")
def _emit(
    gpo: np.ndarray, t: int, gp: np.ndarray, pi: np.ndarray, lam: float
) -> None:  # pragma: no cover
    """``gpo[t, :] = gp`` (``lam == 0``), else the softmax adjoint added in its place.

    With ``lam > 0``, ``gpo`` is the source of the level below of the agent whose policy
    ``pi = softmax(lam Q)`` is answered: ``gpo[t, b] += lam pi[t, b] (gp[b] - sum_b' pi[t,
    b'] gp[b'])`` (:func:`softmax_adjoint` of ``gp``).
    """
    n_b = gp.shape[0]
    if lam == 0.0:
        for b in range(n_b):
            gpo[t, b] = gp[b]
        return
    m = 0.0
    for b in range(n_b):
        m += pi[t, b] * gp[b]
    for b in range(n_b):
        gpo[t, b] += lam * pi[t, b] * (gp[b] - m)


@njit(cache=True, inline="always")
def _incoming(ybuf: np.ndarray, n: int) -> float:  # pragma: no cover
    y = 0.0
    for c in range(ybuf.shape[0]):
        y += ybuf[c, n]
    return y


@njit(cache=True)
def _cyclic_push(
    table: np.ndarray,
    perm: np.ndarray,
    m0: int,
    m1: int,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    bk_p: np.ndarray,
    gamma: float,
    eps: float,
    max_inner: int,
    yrow: np.ndarray,
    ybuf: np.ndarray,
    y: np.ndarray,
    gpo: np.ndarray,
    gp: np.ndarray,
    lam: float,
) -> int:  # pragma: no cover
    """A cyclic component of several states (positions ``m0:m1``), iterated to ``eps``.

    Its states' incoming ``y`` from deeper components is complete; the part from inside
    the component is iterated with ``mu`` (Jacobi, from ``mu = g``) until a change of at
    most ``eps (1 - gamma)``: a Jacobi change bounds its error only by ``1 / (1 - gamma)``
    times itself. Returns 1 if not converged within ``max_inner`` iterations, else 0.
    """
    n_a = table.shape[1]
    n_b = table.shape[2]
    size = m1 - m0
    y_in = np.empty(size)
    y_int = np.zeros(size)
    mu_c = np.empty((size, n_a))  # mu_c[n - m0, a]
    for n in range(m0, m1):
        y_in[n - m0] = _incoming(ybuf, n)
        for a in range(n_a):
            mu_c[n - m0, a] = g[perm[n], a]
    failed = 1
    for _ in range(max_inner + 1):
        y_int[:] = 0.0
        for n in range(m0, m1):
            t = perm[n]
            for a in range(n_a):
                for b in range(n_b):
                    sp = table[n, a, b]
                    if m0 <= sp < m1:
                        y_int[sp - m0] += pi[t, b] * mu_c[n - m0, a]
        if failed == 0:
            break  # y_int of the final mu
        delta = 0.0
        for n in range(m0, m1):
            t = perm[n]
            f = gamma * cont[t] * (y_in[n - m0] + y_int[n - m0])
            for a in range(n_a):
                v = g[t, a] + f * wts[t, a]
                diff = abs(v - mu_c[n - m0, a])
                if not diff <= delta:
                    delta = diff if diff == diff else np.inf
                mu_c[n - m0, a] = v
        if delta <= eps * (1.0 - gamma):
            failed = 0
    for n in range(m0, m1):
        t = perm[n]
        y[t] = y_in[n - m0] + y_int[n - m0]
        _push_row(table, n, perm[n], pi, mu_c[n - m0], bk_p, yrow, gp, m0, m1)
        _emit(gpo, t, gp, pi, lam)
    return failed


@njit(cache=True, inline="always")
def _single_push(
    table: np.ndarray,
    perm: np.ndarray,
    m0: int,
    cyclic: bool,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    bk_p: np.ndarray,
    gamma: float,
    yrow: np.ndarray,
    ybuf: np.ndarray,
    y: np.ndarray,
    gpo: np.ndarray,
    mu: np.ndarray,
    gp: np.ndarray,
    lam: float,
) -> None:  # pragma: no cover
    """The adjoint of the one-state component at position ``m0`` (active), then its push.

    Its policy adjoint goes to ``gpo`` by :func:`_emit`. Without a cycle ``y`` is the
    incoming sum; with self-loops it is in closed form (the adjoint is linear):
    ``y = (y_in + sum_self pi g) / (1 - gamma cont sum_self pi wts)``.
    """
    n_a = table.shape[1]
    n_b = table.shape[2]
    t = perm[m0]
    f = gamma * cont[t]
    yt = _incoming(ybuf, m0)
    if cyclic:
        s_g = 0.0
        s_w = 0.0
        for a in range(n_a):
            for b in range(n_b):
                if table[m0, a, b] == m0:
                    s_g += pi[t, b] * g[t, a]
                    s_w += pi[t, b] * wts[t, a]
        yt = (yt + s_g) / (1.0 - f * s_w)
    y[t] = yt
    for a in range(n_a):
        mu[a] = g[t, a] + f * yt * wts[t, a]
    _push_row(table, m0, t, pi, mu, bk_p, yrow, gp, m0, m0 + 1)
    _emit(gpo, t, gp, pi, lam)


@njit(parallel=True, cache=True)
def push_adjoint(
    table: np.ndarray,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    pi: np.ndarray,
    g: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    bk_p: np.ndarray,
    gamma: float,
    eps: float,
    max_inner: int,
    ybuf: np.ndarray,
    y: np.ndarray,
    gpo: np.ndarray,
) -> int:  # pragma: no cover
    """The adjoint of one level in dependency order, deepest first; returns failures.

    ``table`` is :attr:`~qlk.backends._dependency_order.Ordering.table` (solve order,
    position ``n`` = state ``perm[n]``), ``bk_p[n]`` the backup ``reward + gamma cont V`` in
    solve order; ``pi[s, b]`` (the others' policy), ``g``, ``cont`` and ``wts`` in state
    order. Writes the occupancy ``y[s]`` (every state) and ``gpo[s, b] = dJ/dpi_others[s,
    b] = sum_a mu[s, a] bk[ns[s, a, b]]`` (0 for inactive ``s``), both in state order;
    ``ybuf[c, n]`` (``[NCHUNK, S]``) is workspace.
    """
    n_s, n_a, n_b = table.shape
    nchunk = ybuf.shape[0]
    for n in prange(n_s):
        for c in range(nchunk):
            ybuf[c, n] = 0.0
    fails = np.zeros(nchunk, dtype=np.int64)
    n_levels = level_ptr.size - 1
    for dd in range(n_levels):
        d = n_levels - 1 - dd
        lo = level_ptr[d]
        cnt = level_ptr[d + 1] - lo
        for c in prange(nchunk):
            mu = np.empty(n_a)
            gp = np.empty(n_b)
            yrow = ybuf[c]
            for j in range(lo + cnt * c // nchunk, lo + cnt * (c + 1) // nchunk):
                m0 = comp_ptr[j]
                t = perm[m0]
                if cont[t] == 0.0:
                    continue  # inactive states: y after the loop
                if comp_cyclic[j] and comp_ptr[j + 1] - m0 > 1:
                    fails[c] += _cyclic_push(
                        table, perm, m0, comp_ptr[j + 1], pi, g, cont, wts, bk_p, gamma, eps,
                        max_inner, yrow, ybuf, y, gpo, gp, 0.0,
                    )  # fmt: skip
                    continue
                _single_push(table, perm, m0, comp_cyclic[j], pi, g, cont, wts, bk_p, gamma,
                             yrow, ybuf, y, gpo, mu, gp, 0.0)  # fmt: skip
    for n in prange(n_s):  # inactive states last: every active state precedes them
        t = perm[n]
        if cont[t] == 0.0:
            y[t] = _incoming(ybuf, n)
            for b in range(n_b):
                gpo[t, b] = 0.0
    return int(fails.sum())
