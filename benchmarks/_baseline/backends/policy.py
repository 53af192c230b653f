"""Fused numba versions of the quantal policy (paper eq. 4) and its gradient.

Same results as :func:`benchmarks._baseline.hierarchy.quantal_policy` and
:func:`benchmarks._baseline.hierarchy.quantal_policy_grad` (to rounding), in one parallel pass over the
states instead of several full-size numpy temporaries (at 250,000 states with 10 actions
and 6 weights each temporary is 120 MB). Index order: ``q[s, a]``, ``pi[s, a]``,
``dq[s, a, w]``, ``dpi[s, a, w]``.
"""

from __future__ import annotations

import numpy as np
from numba import njit, prange

import benchmarks._baseline.backends._threads  # noqa: F401  (thread policy before the first launch)

__all__ = ["quantal_policy", "quantal_policy_grad"]


@njit(parallel=True, cache=True)
def _policy(q: np.ndarray, lam: float, out: np.ndarray) -> None:  # pragma: no cover
    n_s, n_a = q.shape
    for s in prange(n_s):
        m = q[s, 0]
        for a in range(1, n_a):
            if q[s, a] > m:
                m = q[s, a]
        tot = 0.0
        for a in range(n_a):
            e = np.exp(lam * (q[s, a] - m))
            out[s, a] = e
            tot += e
        for a in range(n_a):
            out[s, a] /= tot


@njit(parallel=True, cache=True)
def _policy_grad(
    pi: np.ndarray, dq: np.ndarray, lam: float, out: np.ndarray
) -> None:  # pragma: no cover
    n_s, n_a, n_w = dq.shape
    for s in prange(n_s):
        for w in range(n_w):
            mean = 0.0
            for a in range(n_a):
                mean += pi[s, a] * dq[s, a, w]
            for a in range(n_a):
                out[s, a, w] = lam * pi[s, a] * (dq[s, a, w] - mean)


def _readonly(arr: np.ndarray) -> np.ndarray:
    view = arr.view()
    view.setflags(write=False)  # one numba specialisation for frozen and writeable inputs
    return view


def quantal_policy(q: np.ndarray, rationality: float) -> np.ndarray:
    """Quantal best response (eq. 4): ``pi[s, a] = softmax_a(lambda q[s, a])`` (stable).

    Raises:
        ValueError: if ``q`` is not 2-D.
    """
    q = np.ascontiguousarray(q, dtype=np.float64)
    if q.ndim != 2:
        raise ValueError(f"q: expected shape [S, A], got {q.shape}")
    out = np.empty_like(q)
    _policy(_readonly(q), float(rationality), out)
    return out


def quantal_policy_grad(pi: np.ndarray, dq: np.ndarray, rationality: float) -> np.ndarray:
    """``dpi[s, a, w] = lambda pi[s, a] (dq[s, a, w] - sum_a' pi[s, a'] dq[s, a', w])``.

    Raises:
        ValueError: if the shapes of ``pi`` ``[S, A]`` and ``dq`` ``[S, A, W]`` disagree.
    """
    pi = np.ascontiguousarray(pi, dtype=np.float64)
    dq = np.ascontiguousarray(dq, dtype=np.float64)
    if dq.ndim != 3 or pi.shape != dq.shape[:2]:
        raise ValueError(f"dq: expected shape {pi.shape + ('W',)}, got {dq.shape}")
    out = np.empty_like(dq)
    _policy_grad(_readonly(pi), _readonly(dq), float(rationality), out)
    return out
