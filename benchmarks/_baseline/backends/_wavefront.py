"""Level solves that follow a dependency order: values (eq. 3) and gradients (eq. 6-7).

Private to :mod:`benchmarks._baseline.backends.fast`. The states are solved component by component of the
:class:`~benchmarks._baseline.backends._dependency_order.Ordering`, depth by depth: the components of one
depth in parallel (``prange``, :data:`_BLOCK` components per task), an acyclic component
in a single evaluation from its final successors, a cyclic one iterated in place (a
one-state cycle by Newton's method for the values and in closed form for the gradient).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import benchmarks._baseline.backends._threads  # noqa: F401  (thread policy before the first launch)
from benchmarks._baseline.backends._dependency_order import Ordering
from benchmarks._baseline.backends._kernels import dq_state, q_row, q_state, smooth_row, smooth_weights_row
from benchmarks._baseline.backends._workspace import scratch

__all__ = ["wave_grad", "wave_value"]

_BLOCK = 32
"""Components per parallel task within one depth (temporaries are allocated per task)."""


@njit(cache=True)
def _value_self_loop(
    table: np.ndarray,
    perm: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    n: int,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bkp: np.ndarray,
) -> int:  # pragma: no cover
    """A one-state cycle (e.g. both cars stopped) by Newton's method on its scalar backup.

    With the successors other than the state itself final, ``Q[s, a] = c[a] + p[a] x`` for
    the state's own ``x = bk[s]`` (``p[a]`` = probability of staying), so the fixed point is
    the root of ``F(x) = x - reward - gamma V(c + p x)``. ``F`` is increasing
    (``F' = 1 - gamma sum_a dV/dQ_a p_a >= 1 - gamma |A|^(1/kappa) > 0`` under the
    contraction condition) and concave (``V`` is convex), so Newton converges from any
    start, monotonically after the first step, and quadratically: a few steps instead of
    the ~20-180 sweeps of the fixed-point iteration. Stops when the change of ``Q`` is
    ``<= eps``; returns the steps (-1: not converged in ``max_inner``).
    """
    n_a = table.shape[1]
    n_b = table.shape[2]
    s = perm[n]
    c = np.zeros(n_a)
    p = np.zeros(n_a)
    wts = np.empty((1, n_a))
    p_max = 0.0
    for a in range(n_a):
        for b in range(n_b):
            sp = table[n, a, b]
            if sp == n:
                p[a] += pi[s, b]
            else:
                c[a] += pi[s, b] * bkp[sp]
        if p[a] > p_max:
            p_max = p[a]
    f = gamma * cont[s]
    x = reward[s] + f * smooth_row(q, s, kind, param) if have_init else reward[s]
    it = 0
    while it < max_inner:
        it += 1
        for a in range(n_a):
            q[s, a] = c[a] + p[a] * x
        resid = x - reward[s] - f * smooth_row(q, s, kind, param)
        smooth_weights_row(q[s : s + 1], 0, kind, param, wts)  # dV/dQ[s, :]
        slope = 0.0
        for a in range(n_a):
            slope += wts[0, a] * p[a]
        step = resid / (1.0 - f * slope)
        x -= step
        change = abs(step) * p_max
        if not change <= eps and change == change:
            continue
        for a in range(n_a):
            q[s, a] = c[a] + p[a] * x
        bkp[n] = reward[s] + f * smooth_row(q, s, kind, param)
        return it if change == change else -1
    bkp[n] = reward[s] + f * smooth_row(q, s, kind, param)
    return -1


@njit(cache=True)
def _value_comp(
    table: np.ndarray,
    perm: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    m0: int,
    m1: int,
    cyc: bool,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bkp: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the values of the component at positions ``m0:m1``.

    ``bkp`` is in solve order, ``q`` in state order. Returns the inner iterations (-1: not
    converged).
    """
    n_a = table.shape[1]
    if not cyc:
        s = perm[m0]
        if cont[s] == 0.0:
            return 0
        for a in range(n_a):
            q[s, a] = q_row(table, m0, a, pi, s, bkp)
        bkp[m0] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
        return 1
    if m1 - m0 == 1:
        return _value_self_loop(
            table, perm, pi, reward, cont, gamma, kind, param, m0, have_init, eps, max_inner,
            q, bkp,
        )  # fmt: skip
    for n in range(m0, m1):
        s = perm[n]
        if have_init:
            bkp[n] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
        else:
            bkp[n] = reward[s]
    it = 0
    while it < max_inner:
        it += 1
        delta = 0.0
        for n in range(m0, m1):
            dd = q_state(
                table, n, perm[n], pi, bkp, reward, cont, gamma, kind, param, q, q, bkp, n
            )
            if not dd <= delta:
                delta = dd
        if (it > 1 or have_init) and delta <= eps:
            return it
    return -1


@njit(parallel=True, cache=True)
def _wave_value(
    table: np.ndarray,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bk: np.ndarray,
    bkp: np.ndarray,
    status: np.ndarray,
) -> None:  # pragma: no cover
    n_a = table.shape[1]
    n_s = table.shape[0]
    for n in prange(n_s):  # inactive states first: their predecessors read them
        s = perm[n]
        if cont[s] == 0.0:
            for a in range(n_a):
                q[s, a] = 0.0
            bkp[n] = reward[s]
    for d in range(level_ptr.size - 1):
        lo = level_ptr[d]
        hi = level_ptr[d + 1]
        for blk in prange((hi - lo + _BLOCK - 1) // _BLOCK):
            for j in range(lo + blk * _BLOCK, min(hi, lo + (blk + 1) * _BLOCK)):
                status[j] = _value_comp(
                    table, perm, pi, reward, cont, gamma, kind, param, comp_ptr[j],
                    comp_ptr[j + 1], comp_cyclic[j], have_init, eps, max_inner, q, bkp,
                )  # fmt: skip
    for n in prange(n_s):
        bk[perm[n]] = bkp[n]


def wave_value(
    order: Ordering,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    have_init: bool,
    eps: float,
    max_inner: int,
    q: np.ndarray,
    bk: np.ndarray,
) -> int:
    """Solve the value fixed point component by component in dependency order.

    ``q[s, a]`` holds the warm start on entry if ``have_init`` (used for cyclic components
    only) and the solution on exit; ``bk[s] = reward[s] + gamma cont[s] V[s]`` on exit
    (both in state order). Returns the number of components not converged within
    ``max_inner`` inner sweeps.
    """
    n_s = order.perm.size
    bkp = scratch("order.bkp", (n_s,))
    status = scratch("order.status", (order.comp_cyclic.size,), np.int64)
    _wave_value(
        order.table, order.perm, order.level_ptr, order.comp_ptr, order.comp_cyclic, pi,
        reward, cont, gamma, kind, param, have_init, eps, max_inner, q, bk, bkp, status,
    )  # fmt: skip
    return int(np.count_nonzero(status < 0))


@njit(cache=True)
def _grad_self_loop(
    table: np.ndarray,
    perm: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bkp: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    n: int,
    dq: np.ndarray,
    extp: np.ndarray,
) -> int:  # pragma: no cover
    """The gradient of a one-state cycle in closed form (the recursion is linear).

    ``dq[s, a, :] = C[a, :] + P[a] ext[s, :]`` (``P[a]`` = probability of staying, ``C`` the
    final successors' part) and ``ext[s, :] = dreward[s, :] + f sum_a wts[s, a] dq[s, a, :]``
    give ``ext[s, :] = (dreward + f sum_a wts C) / (1 - f sum_a wts P)``, ``f = gamma cont``.
    """
    n_a = table.shape[1]
    n_b = table.shape[2]
    n_w = dreward.shape[1]
    s = perm[n]
    stay = np.zeros(n_a)
    for a in range(n_a):
        for w in range(n_w):
            dq[s, a, w] = 0.0
        for b in range(n_b):
            sp = table[n, a, b]
            p = pi[s, b]
            if has_dpi:
                bv = bkp[sp]
                for w in range(n_w):
                    dq[s, a, w] += dpi[s, b, w] * bv
            if sp == n:
                stay[a] += p
            else:
                for w in range(n_w):
                    dq[s, a, w] += p * extp[sp, w]
    f = gamma * cont[s]
    denom = 1.0
    for a in range(n_a):
        denom -= f * wts[s, a] * stay[a]
    for w in range(n_w):
        acc = 0.0
        for a in range(n_a):
            acc += wts[s, a] * dq[s, a, w]
        extp[n, w] = (dreward[s, w] + f * acc) / denom
    for a in range(n_a):
        for w in range(n_w):
            dq[s, a, w] += stay[a] * extp[n, w]
    return 1


@njit(cache=True)
def _grad_comp(
    table: np.ndarray,
    perm: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bkp: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    m0: int,
    m1: int,
    cyc: bool,
    have_init: bool,
    eps: float,
    max_inner: int,
    dq: np.ndarray,
    extp: np.ndarray,
    tmp: np.ndarray,
    tot: np.ndarray,
) -> int:  # pragma: no cover
    """Solve the gradient of the component at positions ``m0:m1``.

    ``bkp`` and ``extp`` are in solve order, the rest in state order. Returns the inner
    iterations (-1: not converged).
    """
    n_a = table.shape[1]
    n_w = dreward.shape[1]
    if cyc and m1 - m0 == 1 and cont[perm[m0]] != 0.0:
        return _grad_self_loop(
            table, perm, pi, dpi, has_dpi, bkp, cont, wts, gamma, dreward, m0, dq, extp
        )
    if cyc:
        for n in range(m0, m1):
            s = perm[n]
            f = gamma * cont[s]
            for w in range(n_w):
                acc = 0.0
                if have_init and f != 0.0:
                    for a in range(n_a):
                        acc += wts[s, a] * dq[s, a, w]
                extp[n, w] = dreward[s, w] + f * acc
    it = 0
    while it < max_inner:
        it += 1
        delta = 0.0
        for n in range(m0, m1):
            s = perm[n]
            if cont[s] == 0.0:
                continue
            dd = dq_state(
                table, n, s, pi, dpi, has_dpi, bkp, extp, wts, gamma, cont, dreward, dq, dq,
                extp, n, tmp, tot,
            )  # fmt: skip
            if not dd <= delta:
                delta = dd
        if not cyc or ((it > 1 or have_init) and delta <= eps):
            return it
    return -1


@njit(parallel=True, cache=True)
def _wave_grad(
    table: np.ndarray,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    have_init: bool,
    eps: float,
    max_inner: int,
    dq: np.ndarray,
    ext: np.ndarray,
    bkp: np.ndarray,
    extp: np.ndarray,
    status: np.ndarray,
) -> None:  # pragma: no cover
    n_a = table.shape[1]
    n_s = table.shape[0]
    n_w = dreward.shape[1]
    for n in prange(n_s):  # inactive states first: their predecessors read them
        s = perm[n]
        bkp[n] = bk[s]
        if cont[s] == 0.0:
            for a in range(n_a):
                for w in range(n_w):
                    dq[s, a, w] = 0.0
            for w in range(n_w):
                extp[n, w] = dreward[s, w]
    for d in range(level_ptr.size - 1):
        lo = level_ptr[d]
        hi = level_ptr[d + 1]
        for blk in prange((hi - lo + _BLOCK - 1) // _BLOCK):
            tmp = np.empty(n_w)
            tot = np.empty(n_w)
            for j in range(lo + blk * _BLOCK, min(hi, lo + (blk + 1) * _BLOCK)):
                status[j] = _grad_comp(
                    table, perm, pi, dpi, has_dpi, bkp, cont, wts, gamma, dreward,
                    comp_ptr[j], comp_ptr[j + 1], comp_cyclic[j], have_init, eps, max_inner,
                    dq, extp, tmp, tot,
                )  # fmt: skip
    for n in prange(n_s):
        s = perm[n]
        for w in range(n_w):
            ext[s, w] = extp[n, w]


def wave_grad(
    order: Ordering,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    have_init: bool,
    eps: float,
    max_inner: int,
    dq: np.ndarray,
    ext: np.ndarray,
) -> int:
    """Solve the linear gradient recursion (eq. 6-7) in dependency order at fixed ``Q``.

    ``dq[s, a, w] = sum_b dpi[s, b, w] bk[s'] + pi[s, b] ext[s', w]`` with
    ``ext[s, w] = dreward[s, w] + gamma cont[s] sum_a wts[s, a] dq[s, a, w]``. ``dq`` holds
    the warm start on entry if ``have_init`` (cyclic components only), the solution on
    exit; ``ext`` matches it on exit (state order). Returns as :func:`wave_value`.
    """
    n_s = order.perm.size
    n_w = dreward.shape[1]
    bkp = scratch("order.bkp", (n_s,))
    extp = scratch("order.extp", (n_s, n_w))
    status = scratch("order.status", (order.comp_cyclic.size,), np.int64)
    _wave_grad(
        order.table, order.perm, order.level_ptr, order.comp_ptr, order.comp_cyclic, pi,
        dpi, has_dpi, bk, cont, wts, gamma, dreward, have_init, eps, max_inner, dq, ext,
        bkp, extp, status,
    )  # fmt: skip
    return int(np.count_nonzero(status < 0))
