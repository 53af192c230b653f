"""Both agents of a two-agent level in one ordered pass: values (eq. 3-4) and adjoints.

Private to :mod:`qlk.backends.fast` and :mod:`qlk.adjoint`. At level ``k`` of a two-agent
game each agent's fixed point depends only on the other's level ``k - 1``, and both agents
share one transition table (agent 1 reads it with the action axes swapped) and therefore
one :class:`~qlk.backends._dependency_order.Ordering`. One pass in that order then reads
each table row once for both agents: for the edge ``s' = table[n, a_0, a_1]``

* values: ``Q_0[s, a_0] += pi_1[s, a_1] bk_0[s']`` and ``Q_1[s, a_1] += pi_0[s, a_0]
  bk_1[s']`` (the same sums, in the same order, as the one-agent kernels);
* adjoints: ``y_0[s'] += pi_1[s, a_1] mu_0[s, a_0]``, ``y_1[s'] += pi_0[s, a_0] mu_1[s,
  a_1]`` and the policy adjoints from ``bk_0[s']``, ``bk_1[s']``.

Cyclic components are solved by the one-agent routines, agent by agent. Index order:
``pis[i][s, b]`` the policy agent ``i`` answers (the other's), ``q[i][s, a_i]`` state
order; ``bkp[i][n]``, ``ybuf[i][c, n]`` solve order (position ``n`` = state ``perm[n]``).
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import qlk.backends._threads  # noqa: F401  (thread policy before the first launch)
from qlk.backends import _kernels as K
from qlk.backends import fast as F
from qlk.backends._adjoint import NCHUNK, _cyclic_push, _emit, _incoming, _single_push
from qlk.backends._dependency_order import Ordering
from qlk.backends._wavefront import _value_comp, policy_row
from qlk.backends._workspace import scratch
from qlk.backends.base import LevelSolution
from qlk.smoothmax import SmoothMax

__all__ = ["push_adjoint_pair", "solve_level_pair", "wave_value_pair"]

_BLOCK = 32
"""Components per parallel task within one depth."""


@njit(cache=True, inline="always")
def _acyclic_pair(
    table: np.ndarray,
    n: int,
    s: int,
    pi0: np.ndarray,
    pi1: np.ndarray,
    bkp0: np.ndarray,
    bkp1: np.ndarray,
    q0: np.ndarray,
    q1: np.ndarray,
    acc1: np.ndarray,
) -> None:  # pragma: no cover
    """``q0[s, a] = sum_b pi0[s, b] bkp0[t[n, a, b]]``, ``q1[s, b] = sum_a pi1[s, a] bkp1[.]``.

    ``acc1[b]`` is workspace.
    """
    n_a, n_b = table.shape[1], table.shape[2]
    for b in range(n_b):
        acc1[b] = 0.0
    for a in range(n_a):
        acc = 0.0
        p1 = pi1[s, a]
        for b in range(n_b):
            sp = table[n, a, b]
            acc += pi0[s, b] * bkp0[sp]
            acc1[b] += p1 * bkp1[sp]
        q0[s, a] = acc
    for b in range(n_b):
        q1[s, b] = acc1[b]


@njit(parallel=True, cache=True)
def _wave_value_pair(
    table: np.ndarray,
    table_t: np.ndarray,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    pi0: np.ndarray,
    pi1: np.ndarray,
    r0: np.ndarray,
    r1: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    have_init: bool,
    eps: float,
    max_inner: int,
    lam: float,
    q0: np.ndarray,
    q1: np.ndarray,
    bkp0: np.ndarray,
    bkp1: np.ndarray,
    pio0: np.ndarray,
    pio1: np.ndarray,
    status: np.ndarray,
) -> None:  # pragma: no cover
    n_s, n_a, n_b = table.shape
    for n in prange(n_s):  # inactive states first: their predecessors read them
        s = perm[n]
        if cont[s] == 0.0:
            for a in range(n_a):
                q0[s, a] = 0.0
                pio0[s, a] = 1.0 / n_a
            for b in range(n_b):
                q1[s, b] = 0.0
                pio1[s, b] = 1.0 / n_b
            bkp0[n] = r0[s]
            bkp1[n] = r1[s]
    for d in range(level_ptr.size - 1):
        lo = level_ptr[d]
        hi = level_ptr[d + 1]
        for blk in prange((hi - lo + _BLOCK - 1) // _BLOCK):
            acc1 = np.empty(n_b)
            for j in range(lo + blk * _BLOCK, min(hi, lo + (blk + 1) * _BLOCK)):
                m0 = comp_ptr[j]
                s = perm[m0]
                if comp_cyclic[j]:
                    st0 = _value_comp(
                        table, perm, pi0, r0, cont, gamma, kind, param, m0, comp_ptr[j + 1],
                        True, have_init, eps, max_inner, q0, bkp0, True, lam, pio0,
                    )  # fmt: skip
                    st1 = _value_comp(
                        table_t, perm, pi1, r1, cont, gamma, kind, param, m0, comp_ptr[j + 1],
                        True, have_init, eps, max_inner, q1, bkp1, True, lam, pio1,
                    )  # fmt: skip
                    status[j] = -1 if st0 < 0 or st1 < 0 else st0 + st1
                    continue
                if cont[s] == 0.0:
                    status[j] = 0
                    continue
                _acyclic_pair(table, m0, s, pi0, pi1, bkp0, bkp1, q0, q1, acc1)
                f = gamma * cont[s]
                bkp0[m0] = r0[s] + f * policy_row(q0, s, kind, param, lam, pio0)
                bkp1[m0] = r1[s] + f * policy_row(q1, s, kind, param, lam, pio1)
                status[j] = 1


@njit(parallel=True, cache=True)
def _unpermute(perm: np.ndarray, src: np.ndarray, out: np.ndarray) -> None:  # pragma: no cover
    for n in prange(perm.size):
        out[perm[n]] = src[n]


def wave_value_pair(
    order: Ordering,
    table_t: np.ndarray,
    pis: tuple[np.ndarray, np.ndarray],
    rewards: tuple[np.ndarray, np.ndarray],
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    have_init: bool,
    eps: float,
    max_inner: int,
    rationality: float,
    q: tuple[np.ndarray, np.ndarray],
    bk: tuple[np.ndarray, np.ndarray],
    pi_own: tuple[np.ndarray, np.ndarray],
) -> int:
    """Both agents' value fixed points and quantal policies in one dependency-order pass.

    ``order`` is agent 0's ordering (its table ``[S, A_0, A_1]``), ``table_t`` the same
    table with the action axes swapped (agent 1's). ``q[i]`` holds the warm start on entry
    if ``have_init`` (cyclic components only) and the solution on exit; ``bk[i][s] =
    reward_i[s] + gamma cont[s] V_i[s]`` and ``pi_own[i] = softmax(rationality q[i])`` on
    exit (state order). Returns the number of components not converged.
    """
    n_s = order.perm.size
    bkp = (scratch("pair.bkp.0", (n_s,)), scratch("pair.bkp.1", (n_s,)))
    status = scratch("pair.status", (order.comp_cyclic.size,), np.int64)
    _wave_value_pair(
        order.table, table_t, order.perm, order.level_ptr, order.comp_ptr, order.comp_cyclic,
        pis[0], pis[1], rewards[0], rewards[1], cont, gamma, kind, param, have_init, eps,
        max_inner, float(rationality), q[0], q[1], bkp[0], bkp[1], pi_own[0], pi_own[1],
        status,
    )  # fmt: skip
    for i in range(2):
        _unpermute(order.perm, bkp[i], bk[i])
    return int(np.count_nonzero(status < 0))


@njit(parallel=True, cache=True)
def _push_pair(
    table: np.ndarray,
    table_t: np.ndarray,
    perm: np.ndarray,
    level_ptr: np.ndarray,
    comp_ptr: np.ndarray,
    comp_cyclic: np.ndarray,
    pi0: np.ndarray,
    pi1: np.ndarray,
    g0: np.ndarray,
    g1: np.ndarray,
    cont: np.ndarray,
    wts0: np.ndarray,
    wts1: np.ndarray,
    bk0: np.ndarray,
    bk1: np.ndarray,
    gamma: float,
    eps: float,
    max_inner: int,
    ybuf0: np.ndarray,
    ybuf1: np.ndarray,
    y0: np.ndarray,
    y1: np.ndarray,
    gpo0: np.ndarray,
    gpo1: np.ndarray,
    lam: float,
) -> int:  # pragma: no cover
    n_s, n_a, n_b = table.shape
    nchunk = ybuf0.shape[0]
    for n in prange(n_s):
        for c in range(nchunk):
            ybuf0[c, n] = 0.0
            ybuf1[c, n] = 0.0
    fails = np.zeros(nchunk, dtype=np.int64)
    n_levels = level_ptr.size - 1
    for dd in range(n_levels):
        d = n_levels - 1 - dd
        lo = level_ptr[d]
        cnt = level_ptr[d + 1] - lo
        for c in prange(nchunk):
            mu0 = np.empty(n_a)
            mu1 = np.empty(n_b)
            gp0 = np.empty(n_b)
            gp1 = np.empty(n_a)
            yr0 = ybuf0[c]
            yr1 = ybuf1[c]
            for j in range(lo + cnt * c // nchunk, lo + cnt * (c + 1) // nchunk):
                m0 = comp_ptr[j]
                t = perm[m0]
                if cont[t] == 0.0:
                    continue  # inactive states: y after the loop
                if comp_cyclic[j] and comp_ptr[j + 1] - m0 > 1:
                    fails[c] += _cyclic_push(
                        table, perm, m0, comp_ptr[j + 1], pi0, g0, cont, wts0, bk0, gamma,
                        eps, max_inner, yr0, ybuf0, y0, gpo0, gp0, lam,
                    )  # fmt: skip
                    fails[c] += _cyclic_push(
                        table_t, perm, m0, comp_ptr[j + 1], pi1, g1, cont, wts1, bk1, gamma,
                        eps, max_inner, yr1, ybuf1, y1, gpo1, gp1, lam,
                    )  # fmt: skip
                    continue
                if comp_cyclic[j]:
                    _single_push(table, perm, m0, True, pi0, g0, cont, wts0, bk0, gamma,
                                 yr0, ybuf0, y0, gpo0, mu0, gp0, lam)  # fmt: skip
                    _single_push(table_t, perm, m0, True, pi1, g1, cont, wts1, bk1, gamma,
                                 yr1, ybuf1, y1, gpo1, mu1, gp1, lam)  # fmt: skip
                    continue
                f = gamma * cont[t]
                yt0 = _incoming(ybuf0, m0)
                yt1 = _incoming(ybuf1, m0)
                y0[t] = yt0
                y1[t] = yt1
                for a in range(n_a):
                    mu0[a] = g0[t, a] + f * yt0 * wts0[t, a]
                    gp1[a] = 0.0
                for b in range(n_b):
                    mu1[b] = g1[t, b] + f * yt1 * wts1[t, b]
                    gp0[b] = 0.0
                for a in range(n_a):
                    m_0 = mu0[a]
                    p1 = pi1[t, a]
                    acc1 = 0.0
                    for b in range(n_b):
                        sp = table[m0, a, b]
                        gp0[b] += m_0 * bk0[sp]
                        yr0[sp] += pi0[t, b] * m_0
                        acc1 += mu1[b] * bk1[sp]
                        yr1[sp] += p1 * mu1[b]
                    gp1[a] = acc1
                _emit(gpo0, t, gp0, pi0, lam)
                _emit(gpo1, t, gp1, pi1, lam)
    for n in prange(n_s):  # inactive states last: every active state precedes them
        t = perm[n]
        if cont[t] == 0.0:  # their policy adjoints are 0
            y0[t] = _incoming(ybuf0, n)
            y1[t] = _incoming(ybuf1, n)
    return int(fails.sum())


def push_adjoint_pair(
    order: Ordering,
    table_t: np.ndarray,
    pis: tuple[np.ndarray, np.ndarray],
    g: tuple[np.ndarray, np.ndarray],
    cont: np.ndarray,
    wts: tuple[np.ndarray, np.ndarray],
    bk_p: tuple[np.ndarray, np.ndarray],
    gamma: float,
    eps: float,
    max_inner: int,
    rationality: float,
    y: tuple[np.ndarray, np.ndarray],
    g_below: tuple[np.ndarray, np.ndarray],
) -> int:
    """Both agents' adjoints of one level (:func:`qlk.backends._adjoint.push_adjoint` each).

    ``pis[i]`` (the policy agent ``i`` answers: the other's level ``k - 1``, a softmax at
    ``rationality``), ``g[i]``, ``wts[i]``, ``cont`` in state order, ``bk_p[i]`` in solve
    order. Writes ``y[i]`` and adds agent ``i``'s policy adjoint, pushed through that
    softmax, to ``g_below[i]``: the source ``dJ/dQ`` of the other agent's level ``k - 1``
    (state order). Returns the components not converged.
    """
    n_s = order.perm.size
    ybuf = (scratch("pair.ybuf.0", (NCHUNK, n_s)), scratch("pair.ybuf.1", (NCHUNK, n_s)))
    return int(_push_pair(
        order.table, table_t, order.perm, order.level_ptr, order.comp_ptr, order.comp_cyclic,
        pis[0], pis[1], g[0], g[1], cont, wts[0], wts[1], bk_p[0], bk_p[1], gamma, eps,
        max_inner, ybuf[0], ybuf[1], y[0], y[1], g_below[0], g_below[1], float(rationality),
    ))  # fmt: skip


def solve_level_pair(
    next_states: tuple[np.ndarray, np.ndarray],
    rewards: tuple[np.ndarray, np.ndarray],
    cont: np.ndarray,
    pis: tuple[np.ndarray, np.ndarray],
    *,
    gamma: float,
    smooth: SmoothMax,
    tol: float,
    max_sweeps: int,
    q_inits: tuple[np.ndarray | None, np.ndarray | None],
    rationality: float,
) -> tuple[LevelSolution, LevelSolution] | None:
    """Both agents' :func:`qlk.backends.fast.solve_level` (values only) in one pass.

    ``next_states[i]``, ``rewards[i]``, ``pis[i]`` (the other agent's policy) and
    ``q_inits[i]`` as there. Applies when both tables share one ordering that suits the
    ordered solve (agent 1's table is agent 0's with the action axes swapped); returns
    ``None`` otherwise (the caller solves agent by agent). Each result is what
    ``solve_level`` returns for that agent (``pi`` and ``backup`` included), within its
    tolerance; an agent whose residual after the pass exceeds ``tol`` continues with
    Jacobi sweeps (its ``pi`` is then ``None``).

    Raises:
        ValueError, RuntimeError: as ``solve_level``.
    """
    lvs = [
        F._level(ns, r, cont, pi, gamma, smooth, tol, max_sweeps, "auto")
        for ns, r, pi in zip(next_states, rewards, pis, strict=True)
    ]
    starts = [
        F._warm_starts(lv, q0, None, None, None)[0] for lv, q0 in zip(lvs, q_inits, strict=True)
    ]
    for lv in lvs:
        F._choose_order(lv, "auto")
    o0, o1 = lvs[0].order, lvs[1].order
    if not (
        o0 is not None and o1 is not None and lvs[0].use_ordered and lvs[1].use_ordered
        and o1.perm is o0.perm and o0.table.flags.c_contiguous
    ):  # fmt: skip
        return None
    have_init = starts[0] is not None and starts[1] is not None
    n_s = o0.perm.size
    q = tuple(
        st if have_init and st is not None else np.empty((n_s, lv.ns.shape[1]))
        for lv, st in zip(lvs, starts, strict=True)
    )
    bk = (np.empty(n_s), np.empty(n_s))
    pi_own = tuple(np.empty_like(qi) for qi in q)
    lv0 = lvs[0]
    fails = wave_value_pair(
        o0, o1.table, (lvs[0].pi, lvs[1].pi), (lvs[0].reward, lvs[1].reward), lv0.cont,
        lv0.gamma, lv0.kind, lv0.param, have_init, tol * (1.0 - lv0.gamma), max_sweeps,
        rationality, (q[0], q[1]), bk, (pi_own[0], pi_own[1]),
    )  # fmt: skip
    if fails:
        raise RuntimeError(
            f"solve_level: value iteration not converged in {fails} cyclic components "
            f"after {max_sweeps} inner sweeps (tol {tol:.3g})"
        )
    out = [_finish(lv, qi, bki, pio) for lv, qi, bki, pio in zip(lvs, q, bk, pi_own, strict=True)]
    return out[0], out[1]


def _finish(lv: F._Level, q: np.ndarray, bk: np.ndarray, pi_own: np.ndarray) -> LevelSolution:
    """One agent's result after the pair pass: its residual, Jacobi sweeps if needed."""
    assert lv.order is not None
    residual = K.value_residual_at(lv.ns, lv.pi, bk, lv.cont, q, lv.order.cyclic_states)
    if lv.kind == 1 and not np.all(q[lv.active] > 0):
        F._raise_pnorm(q, lv.active)
    sweeps = 1
    pi: np.ndarray | None = pi_own
    if not residual <= lv.tol:
        q, bk, residual, n = F._jacobi_values(
            lv.ns, lv.pi, lv.reward, lv.cont, lv.gamma, lv.kind, lv.param, q, bk, lv.tol,
            lv.max_sweeps, lv.active,
        )  # fmt: skip
        sweeps += n
        pi = None  # q changed after the pass
    return LevelSolution(q=q, dq=None, sweeps=sweeps, residual=float(residual), pi=pi, backup=bk)
