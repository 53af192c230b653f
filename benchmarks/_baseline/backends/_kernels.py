"""Numba kernels for Jacobi sweeps of one ql-k level (paper eq. 3) and its gradient (eq. 6-7).

Private to :mod:`benchmarks._baseline.backends.fast`. Index order as in :mod:`benchmarks._baseline.backends.reference`:
``ns[s, a, b]`` (own action ``a``, others' joint action ``b``), ``pi[s, b]``, ``q[s, a]``,
``dq[s, a, w]``, ``dpi[s, b, w]``, ``dreward[s, w]``.

Every sweep is fused: one pass over the states gathers the *backup*
``bk[s'] = reward[s'] + gamma cont[s'] V[s']`` of the successors, writes ``Q_new[s, :]``,
takes the residual against ``Q_old`` and immediately computes ``bk_new[s]`` from the fresh
row (so ``Q`` is read once per sweep). The gradient sweep works on
``ext[s', w] = dreward[s', w] + gamma cont[s'] sum_a' dV/dQ[s', a'] dQ[s', a', w]``
the same way. States are split into ``nchunk`` contiguous chunks run with ``prange``
(the grid's locality keeps the gathers in cache); nothing is allocated per state.

Smooth-max kinds: ``kind = 0`` log-sum-exp with temperature ``param``; ``kind = 1`` the
p-norm with exponent ``param`` (row maximum factored out, as :mod:`qlk.smoothmax`).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import benchmarks._baseline.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = [
    "backup",
    "ext_from_dq",
    "grad_residual_at",
    "grad_sweep",
    "value_residual_at",
    "value_sweep",
]


@njit(cache=True, inline="always")
def smooth_row(q: np.ndarray, s: int, kind: int, param: float) -> float:  # pragma: no cover
    """Smooth maximum of the row ``q[s, :]`` (0 for a p-norm row without a positive entry)."""
    n_a = q.shape[1]
    m = q[s, 0]
    for a in range(1, n_a):
        if q[s, a] > m:
            m = q[s, a]
    if kind == 0:
        acc = 0.0
        for a in range(n_a):
            acc += np.exp((q[s, a] - m) / param)
        return m + param * np.log(acc)
    if m <= 0.0:
        return 0.0
    acc = 0.0
    for a in range(n_a):
        r = q[s, a] / m
        if r > 0.0:
            acc += r**param
    return m * acc ** (1.0 / param)


@njit(cache=True, inline="always")
def row_bad(q: np.ndarray, s: int, kind: int) -> bool:  # pragma: no cover
    """p-norm only: ``True`` if the row has a non-positive entry (the smooth max needs Q > 0)."""
    if kind == 0:
        return False
    for a in range(q.shape[1]):
        if not q[s, a] > 0.0:
            return True
    return False


@njit(cache=True, inline="always")
def smooth_weights_row(
    q: np.ndarray, s: int, kind: int, param: float, out: np.ndarray
) -> None:  # pragma: no cover
    """``out[s, a] = dV[s] / dQ[s, a]`` (softmax for lse, ``(q / V)**(kappa - 1)`` p-norm)."""
    n_a = q.shape[1]
    m = q[s, 0]
    for a in range(1, n_a):
        if q[s, a] > m:
            m = q[s, a]
    if kind == 0:
        acc = 0.0
        for a in range(n_a):
            e = np.exp((q[s, a] - m) / param)
            out[s, a] = e
            acc += e
        for a in range(n_a):
            out[s, a] /= acc
        return
    if m <= 0.0:
        for a in range(n_a):
            out[s, a] = 0.0
        return
    acc = 0.0
    for a in range(n_a):
        r = q[s, a] / m
        if r > 0.0:
            acc += r**param
    norm = acc ** (1.0 / param)
    for a in range(n_a):
        r = q[s, a] / m
        out[s, a] = (r / norm) ** (param - 1.0) if r > 0.0 else 0.0


@njit(cache=True, inline="always")
def q_row(
    tab: np.ndarray, r: int, a: int, pi: np.ndarray, s: int, bk: np.ndarray
) -> float:  # pragma: no cover
    """``sum_b pi[s, b] bk[tab[r, a, b]]``: the image of ``Q[s, a]`` (eq. 3).

    ``r`` is the row of state ``s`` in ``tab`` (``s`` itself, or its position in a solve
    order, with ``bk`` in the same order as ``tab``'s entries).
    """
    acc = 0.0
    for b in range(tab.shape[2]):
        acc += pi[s, b] * bk[tab[r, a, b]]
    return acc


@njit(cache=True, inline="always")
def dq_row(
    tab: np.ndarray,
    r: int,
    a: int,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    s: int,
    bk: np.ndarray,
    ext: np.ndarray,
    tmp: np.ndarray,
) -> None:  # pragma: no cover
    """``tmp[w] = sum_b dpi[s, b, w] bk[s'] + pi[s, b] ext[s', w]``, ``s' = tab[r, a, b]``.

    The image of ``dQ[s, a, :]`` (eq. 6-7; the ``dpi`` term only if ``has_dpi``); rows and
    orders as :func:`q_row`.
    """
    n_w = tmp.shape[0]
    for w in range(n_w):
        tmp[w] = 0.0
    for b in range(tab.shape[2]):
        sp = tab[r, a, b]
        p = pi[s, b]
        if has_dpi:
            bv = bk[sp]
            for w in range(n_w):
                tmp[w] += dpi[s, b, w] * bv + p * ext[sp, w]
        else:
            for w in range(n_w):
                tmp[w] += p * ext[sp, w]


@njit(cache=True, inline="always")
def q_state(
    tab: np.ndarray,
    r: int,
    s: int,
    pi: np.ndarray,
    bk: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    q_old: np.ndarray,
    q_new: np.ndarray,
    bk_new: np.ndarray,
    r_new: int,
) -> float:  # pragma: no cover
    """One active state's value update (eq. 3); returns ``max |q_new - q_old|``.

    ``q_new[s, a]`` = :func:`q_row` for every action, then
    ``bk_new[r_new] = reward[s] + gamma cont[s] V(q_new[s, :])``. ``q_old`` may be ``q_new``
    (in place). A non-finite change counts as ``inf``.
    """
    res = 0.0
    for a in range(tab.shape[1]):
        acc = q_row(tab, r, a, pi, s, bk)
        d = abs(acc - q_old[s, a])
        if not d <= res:
            res = d if d == d else np.inf
        q_new[s, a] = acc
    bk_new[r_new] = reward[s] + gamma * cont[s] * smooth_row(q_new, s, kind, param)
    return res


@njit(cache=True, inline="always")
def dq_state(
    tab: np.ndarray,
    r: int,
    s: int,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    ext: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    cont: np.ndarray,
    dreward: np.ndarray,
    dq_old: np.ndarray,
    dq_new: np.ndarray,
    ext_new: np.ndarray,
    r_new: int,
    tmp: np.ndarray,
    tot: np.ndarray,
) -> float:  # pragma: no cover
    """One active state's gradient update (eq. 6-7); returns ``max |dq_new - dq_old|``.

    ``dq_new[s, a, :]`` = :func:`dq_row` for every action, then
    ``ext_new[r_new, :] = dreward[s, :] + gamma cont[s] sum_a wts[s, a] dq_new[s, a, :]``.
    ``dq_old`` may be ``dq_new`` (an in-place update: each entry is compared before it is
    overwritten). A non-finite change counts as ``inf``.
    """
    n_a = tab.shape[1]
    n_w = tmp.shape[0]
    res = 0.0
    for w in range(n_w):
        tot[w] = 0.0
    for a in range(n_a):
        dq_row(tab, r, a, pi, dpi, has_dpi, s, bk, ext, tmp)
        g = wts[s, a]
        for w in range(n_w):
            d = abs(tmp[w] - dq_old[s, a, w])
            if not d <= res:
                res = d if d == d else np.inf
            dq_new[s, a, w] = tmp[w]
            tot[w] += g * tmp[w]
    f = gamma * cont[s]
    for w in range(n_w):
        ext_new[r_new, w] = dreward[s, w] + f * tot[w]
    return res


@njit(parallel=True, cache=True)
def value_sweep(
    ns: np.ndarray,
    pi: np.ndarray,
    bk_old: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    q_old: np.ndarray,
    q_new: np.ndarray,
    bk_new: np.ndarray,
    nchunk: int,
) -> tuple[float, int]:  # pragma: no cover
    """One fused Jacobi sweep ``Q_new = T(Q_old)`` given ``bk_old = backup(Q_old)``.

    Returns ``(max |Q_new - Q_old|, number of active p-norm rows of Q_new that are not
    positive)``; a non-finite difference counts as ``inf``. Writes ``bk_new = backup(Q_new)``.
    """
    n_s, n_a, n_b = ns.shape
    res_c = np.zeros(nchunk)
    bad_c = np.zeros(nchunk, dtype=np.int64)
    step = (n_s + nchunk - 1) // nchunk
    for c in prange(nchunk):
        res = 0.0
        bad = 0
        for s in range(c * step, min(n_s, (c + 1) * step)):
            if cont[s] == 0.0:
                for a in range(n_a):
                    d = abs(q_old[s, a])
                    if not d <= res:
                        res = d if d == d else np.inf
                    q_new[s, a] = 0.0
                bk_new[s] = reward[s]
                continue
            d = q_state(
                ns, s, s, pi, bk_old, reward, cont, gamma, kind, param, q_old, q_new, bk_new, s
            )
            if not d <= res:
                res = d
            if row_bad(q_new, s, kind):
                bad += 1
        res_c[c] = res
        bad_c[c] = bad
    return res_c.max(), int(bad_c.sum())


@njit(parallel=True, cache=True)
def backup(
    q: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    bk: np.ndarray,
    wts: np.ndarray,
    want_wts: bool,
    nchunk: int,
) -> int:  # pragma: no cover
    """``bk[s] = reward[s] + gamma cont[s] V[s]`` and optionally ``wts[s, a] = dV/dQ``.

    Rows of inactive states (``cont == 0``) get ``V = 0`` and zero weights. Returns the
    number of active p-norm rows that are not positive.
    """
    n_s, n_a = q.shape
    bad_c = np.zeros(nchunk, dtype=np.int64)
    step = (n_s + nchunk - 1) // nchunk
    for c in prange(nchunk):
        bad = 0
        for s in range(c * step, min(n_s, (c + 1) * step)):
            if cont[s] == 0.0:
                bk[s] = reward[s]
                if want_wts:
                    for a in range(n_a):
                        wts[s, a] = 0.0
                continue
            if row_bad(q, s, kind):
                bad += 1
            bk[s] = reward[s] + gamma * cont[s] * smooth_row(q, s, kind, param)
            if want_wts:
                smooth_weights_row(q, s, kind, param, wts)
        bad_c[c] = bad
    return int(bad_c.sum())


@njit(parallel=True, cache=True)
def ext_from_dq(
    dq: np.ndarray,
    wts: np.ndarray,
    dreward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    ext: np.ndarray,
    nchunk: int,
) -> None:  # pragma: no cover
    """``ext[s, w] = dreward[s, w] + gamma cont[s] sum_a wts[s, a] dq[s, a, w]``."""
    n_s, n_a, n_w = dq.shape
    step = (n_s + nchunk - 1) // nchunk
    for c in prange(nchunk):
        for s in range(c * step, min(n_s, (c + 1) * step)):
            f = gamma * cont[s]
            for w in range(n_w):
                acc = 0.0
                if f != 0.0:
                    for a in range(n_a):
                        acc += wts[s, a] * dq[s, a, w]
                ext[s, w] = dreward[s, w] + f * acc


@njit(parallel=True, cache=True)
def grad_sweep(
    ns: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    ext_old: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dreward: np.ndarray,
    dq_old: np.ndarray,
    dq_new: np.ndarray,
    ext_new: np.ndarray,
    nchunk: int,
) -> float:  # pragma: no cover
    """One fused Jacobi sweep of the linear gradient recursion (eq. 6-7) at fixed ``Q``.

    ``dq_new[s, a, w] = sum_b dpi[s, b, w] bk[s'] + pi[s, b] ext_old[s', w]`` (the ``dpi``
    term only if ``has_dpi``), then ``ext_new = ext(dq_new)``. Returns
    ``max |dq_new - dq_old|`` (``inf`` if not finite).
    """
    n_s, n_a, n_b = ns.shape
    n_w = ext_old.shape[1]
    res_c = np.zeros(nchunk)
    step = (n_s + nchunk - 1) // nchunk
    for c in prange(nchunk):
        res = 0.0
        tmp = np.empty(n_w)
        tot = np.empty(n_w)
        for s in range(c * step, min(n_s, (c + 1) * step)):
            if cont[s] == 0.0:
                for a in range(n_a):
                    for w in range(n_w):
                        d = abs(dq_old[s, a, w])
                        if not d <= res:
                            res = d if d == d else np.inf
                        dq_new[s, a, w] = 0.0
                for w in range(n_w):
                    ext_new[s, w] = dreward[s, w]
                continue
            d = dq_state(
                ns, s, s, pi, dpi, has_dpi, bk, ext_old, wts, gamma, cont, dreward, dq_old,
                dq_new, ext_new, s, tmp, tot,
            )  # fmt: skip
            if not d <= res:
                res = d
        res_c[c] = res
    return res_c.max()


@njit(cache=True)
def value_residual_at(
    ns: np.ndarray,
    pi: np.ndarray,
    bk: np.ndarray,
    cont: np.ndarray,
    q: np.ndarray,
    states: np.ndarray,
) -> float:  # pragma: no cover
    """``max |T(Q) - Q|`` over ``states`` only (same arithmetic as :func:`value_sweep`)."""
    n_a = ns.shape[1]
    res = 0.0
    for s in states:
        for a in range(n_a):
            acc = q_row(ns, s, a, pi, s, bk) if cont[s] != 0.0 else 0.0
            d = abs(acc - q[s, a])
            if not d <= res:
                res = d if d == d else np.inf
    return res


@njit(cache=True)
def grad_residual_at(
    ns: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    ext: np.ndarray,
    cont: np.ndarray,
    dq: np.ndarray,
    states: np.ndarray,
) -> float:  # pragma: no cover
    """``max |T(dQ) - dQ|`` over ``states`` only (same arithmetic as :func:`grad_sweep`)."""
    n_a = ns.shape[1]
    n_w = ext.shape[1]
    tmp = np.empty(n_w)
    res = 0.0
    for s in states:
        for a in range(n_a):
            if cont[s] != 0.0:
                dq_row(ns, s, a, pi, dpi, has_dpi, s, bk, ext, tmp)
            else:
                tmp[:] = 0.0
            for w in range(n_w):
                d = abs(tmp[w] - dq[s, a, w])
                if not d <= res:
                    res = d if d == d else np.inf
    return res
