"""Fast backend: numba kernels with the contract of :mod:`benchmarks._baseline.backends.reference`.

Solves one level of the ql-k hierarchy (Tian, Tomizuka and Sun, IROS 2021, eq. 3) and,
optionally, its forward gradient (eq. 6-7), the same fixed points as the reference, by one
of two methods:

* ``"ordered"``: the states' dependency graph (``s -> next_state[s, a, b]``, active states
  only) is split into strongly connected components, solved in dependency order, each
  component of the same depth in parallel (:mod:`benchmarks._baseline.backends._dependency_order`,
  :mod:`benchmarks._baseline.backends._wavefront`). Acyclic states are exact in one evaluation; cyclic
  components are iterated in place to a change ``<= tol * (1 - gamma)``. On the merge
  grid (cars never move backwards) a level then costs about one sweep. The ordering
  depends only on the table and the terminal set and is cached.
* ``"jacobi"``: fused parallel Jacobi sweeps (:mod:`benchmarks._baseline.backends._kernels`), the same
  iteration and stopping rule as the reference (same sweep counts), for tables with a
  large strongly connected component (e.g. random games).

``"auto"`` (the default) picks ``"ordered"`` when the components are small and the
wavefronts wide, else ``"jacobi"``. Either way the returned residual is the Jacobi
residual ``max |T(Q) - Q|`` (and the same for ``dQ``) of the returned arrays; after an
ordered pass it is evaluated on the cyclic components only, because every other state was
computed once, with the same arithmetic, from final successor values, so its residual is
exactly 0 (the tests check this against a full sweep). If it is not ``<= tol`` Jacobi
sweeps continue from there, so the reference's stopping rule always holds. Results agree
with the reference within its own accuracy (``tol * gamma / (1 - gamma)`` from the fixed
point); the tests check ``<= 1e-9`` at tight tolerances.

All arrays are float64; ``q_init``/``dq_init`` warm starts are used by ``"jacobi"`` and
for the cyclic components of ``"ordered"`` (acyclic states need none).
"""

from __future__ import annotations

import weakref
from dataclasses import dataclass
from typing import Literal

import numba
import numpy as np

from benchmarks._baseline.backends import _kernels as K
from benchmarks._baseline.backends._dependency_order import Ordering, get_ordering
from benchmarks._baseline.backends._wavefront import wave_grad, wave_value
from benchmarks._baseline.backends.base import LevelSolution
from qlk.smoothmax import SmoothMax

__all__ = ["METHODS", "THREADS", "solve_level"]

METHODS: tuple[str, ...] = ("auto", "ordered", "jacobi")
"""Accepted values of ``solve_level(method=...)``."""

THREADS = 2
"""Numba threads used by the kernels (the team machine has 2 cores)."""

_NCHUNK = 64
"""Contiguous state chunks per parallel sweep (load balance over the threads)."""


_CHECKED: weakref.WeakValueDictionary[int, np.ndarray] = weakref.WeakValueDictionary()
"""Read-only tables whose index range was already checked (by identity)."""


def _validate(
    ns: np.ndarray, reward: np.ndarray, cont: np.ndarray, pi_others: np.ndarray
) -> tuple[int, int, int]:
    if ns.ndim != 3 or not np.issubdtype(ns.dtype, np.integer):
        raise ValueError(
            f"next_state: expected an integer array [S, A, B], got {ns.dtype} {ns.shape}"
        )
    n_s, n_a, n_b = ns.shape
    if _CHECKED.get(id(ns)) is not ns:
        if ns.size and (ns.min() < 0 or ns.max() >= n_s):
            raise ValueError(f"next_state: entries must lie in [0, {n_s})")
        if not ns.flags.writeable:
            _CHECKED[id(ns)] = ns
    if reward.shape != (n_s,):
        raise ValueError(f"reward: expected shape ({n_s},), got {reward.shape}")
    if cont.shape != (n_s,):
        raise ValueError(f"cont: expected shape ({n_s},), got {cont.shape}")
    if pi_others.shape != (n_s, n_b):
        raise ValueError(f"pi_others: expected shape ({n_s}, {n_b}), got {pi_others.shape}")
    return n_s, n_a, n_b


def _smooth_params(smooth: SmoothMax) -> tuple[int, float]:
    if smooth.kind == "lse":
        if smooth.temperature is None:
            raise ValueError("temperature: unresolved; call SmoothMax.resolve(rationality) first")
        return 0, float(smooth.temperature)
    return 1, float(smooth.kappa)


def _first_bad_row(q: np.ndarray, active: np.ndarray) -> int:
    bad = active & ~np.all(q > 0, axis=1)
    return int(np.flatnonzero(bad)[0])


def _raise_pnorm(q: np.ndarray, active: np.ndarray) -> None:
    s = _first_bad_row(q, active)
    raise ValueError(
        f"q: the p-norm smooth max needs positive Q; Q[{s}] = {q[s].tolist()} "
        "(make rewards positive or use kind='lse')"
    )


def readonly(arr: np.ndarray) -> np.ndarray:
    """A read-only view of ``arr``.

    Kernel inputs are always passed read-only, so numba compiles (and caches) one
    specialisation per kernel whether callers pass frozen arrays or not.
    """
    view = arr.view()
    view.setflags(write=False)
    return view


def _as_int_table(ns: np.ndarray) -> np.ndarray:
    """The table as C-contiguous int32 (int64 only beyond 2**31 states).

    One numba specialisation; :class:`qlk.game.Game` tables are int32 already (no copy).
    """
    if not np.issubdtype(ns.dtype, np.integer) or ns.ndim != 3:
        return ns  # rejected by _validate
    if ns.shape[0] >= 2**31 - 1:
        return np.ascontiguousarray(ns, dtype=np.int64)
    if ns.dtype == np.int32 and ns.flags.c_contiguous:
        return ns
    if ns.size and (ns.min() < 0 or ns.max() >= ns.shape[0]):
        return ns  # out of range: rejected (with the message) by _validate
    return np.ascontiguousarray(ns, dtype=np.int32)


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
    method: Literal["auto", "ordered", "jacobi"] = "auto",
) -> LevelSolution:
    """Solve the ql-k fixed point of one agent against the others' policy (eq. 3, 6-7).

    Same contract as :func:`benchmarks._baseline.backends.reference.solve_level` (see there for the
    equations and index order: ``next_state[s, a, b]``, ``pi_others[s, b]``, ``q[s, a]``,
    ``dq[s, a, w]``, ``dreward[s, w]``, ``dpi_others[s, b, w]``).

    Args:
        next_state: ``next_state[s, a, b]`` (int).
        reward: ``reward[s]`` for entering ``s``.
        cont: ``cont[s] = 1 - terminal[s]`` (0 or 1).
        pi_others: ``pi_others[s, b]``.
        gamma: discount factor in [0, 1).
        smooth: resolved smooth-max settings.
        tol: absolute tolerance on the final Jacobi residual of ``Q`` (and ``dQ``).
        max_sweeps: maximum Jacobi sweeps for each of the value and the gradient.
        q_init: warm start ``[S, A]``.
        dreward: ``dreward[s, w]``; enables the gradient.
        dpi_others: ``dpi_others[s, b, w]``; ``None`` = zeros.
        dq_init: warm start of the gradient ``[S, A, W]``.
        method: ``"auto"``, ``"ordered"`` or ``"jacobi"`` (module docstring).

    Returns:
        The :class:`LevelSolution`; ``sweeps`` counts Jacobi sweeps plus ordered passes
        (value and gradient).

    Raises:
        ValueError: shape mismatches, unknown method, p-norm without contraction or with
            non-positive Q.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    lv = _level(next_state, reward, cont, pi_others, gamma, smooth, tol, max_sweeps, method)
    q_start, dr, dpi, dq_start = _warm_starts(lv, q_init, dreward, dpi_others, dq_init)
    _choose_order(lv, method)
    q, bk, residual, sweeps = _solve_values(lv, q_start)
    if dr is None:
        return LevelSolution(q=q, dq=None, sweeps=sweeps, residual=residual)
    dq, d_residual, g_sweeps = _solve_gradient(lv, q, bk, dr, dpi, dq_start)
    return LevelSolution(
        q=q, dq=dq, sweeps=sweeps + g_sweeps, residual=max(residual, d_residual)
    )


@dataclass(eq=False)
class _Level:
    """One level solve's validated, read-only inputs and how it is solved."""

    ns: np.ndarray
    """``next_state[s, a, b]`` (read-only view)."""
    ns_key: np.ndarray
    """The table as given to the ordering cache (its identity keys the cache)."""
    reward: np.ndarray
    cont: np.ndarray
    pi: np.ndarray
    gamma: float
    kind: int
    """Smooth-max kind (:func:`_smooth_params`)."""
    param: float
    """Smooth-max parameter (:func:`_smooth_params`)."""
    active: np.ndarray
    """``cont > 0``: the non-terminal states."""
    tol: float
    max_sweeps: int
    order: Ordering | None = None
    """The dependency ordering (``None`` with ``method="jacobi"``)."""
    use_ordered: bool = False
    """Solve in dependency order (else Jacobi sweeps only)."""


def _level(
    next_state: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    pi_others: np.ndarray,
    gamma: float,
    smooth: SmoothMax,
    tol: float,
    max_sweeps: int,
    method: str,
) -> _Level:
    """Validate the inputs of :func:`solve_level` and set the kernels' thread count.

    Raises:
        ValueError: shape mismatches, a bad ``gamma``, ``max_sweeps`` or method, or a
            p-norm without contraction.
    """
    ns = _as_int_table(np.asarray(next_state))
    reward = np.ascontiguousarray(reward, dtype=np.float64)
    cont = np.ascontiguousarray(cont, dtype=np.float64)
    pi = np.ascontiguousarray(pi_others, dtype=np.float64)
    n_a = _validate(ns, reward, cont, pi)[1]
    ns_key = ns
    ns, reward, cont, pi = readonly(ns), readonly(reward), readonly(cont), readonly(pi)
    gamma = float(gamma)
    if not 0.0 <= gamma < 1.0:
        raise ValueError(f"gamma: expected 0 <= gamma < 1, got {gamma}")
    smooth.check_contraction(gamma, n_a)
    if max_sweeps < 1:
        raise ValueError(f"max_sweeps: expected >= 1, got {max_sweeps}")
    if method not in METHODS:
        raise ValueError(f"method: expected one of {list(METHODS)}, got {method!r}")
    kind, param = _smooth_params(smooth)
    active = cont > 0
    numba.set_num_threads(min(THREADS, numba.config.NUMBA_NUM_THREADS))  # type: ignore[attr-defined]
    return _Level(ns, ns_key, reward, cont, pi, gamma, kind, param, active, tol, max_sweeps)


def _warm_starts(
    lv: _Level,
    q_init: np.ndarray | None,
    dreward: np.ndarray | None,
    dpi_others: np.ndarray | None,
    dq_init: np.ndarray | None,
) -> tuple[np.ndarray | None, np.ndarray | None, np.ndarray | None, np.ndarray | None]:
    """``(q_start, dreward, dpi_others, dq_start)`` checked, contiguous, terminal rows 0.

    Raises:
        ValueError: an array of the wrong shape.
    """
    n_s, n_a, n_b = lv.ns.shape
    active = lv.active
    q_start = None
    if q_init is not None:
        q_start = np.asarray(q_init, dtype=np.float64)
        if q_start.shape != (n_s, n_a):
            raise ValueError(f"q_init: expected shape ({n_s}, {n_a}), got {q_start.shape}")
        q_start = np.ascontiguousarray(q_start * active[:, None])
    dr = dpi = dq_start = None
    if dreward is not None:
        dr = np.ascontiguousarray(dreward, dtype=np.float64)
        if dr.ndim != 2 or dr.shape[0] != n_s:
            raise ValueError(f"dreward: expected shape ({n_s}, W), got {dr.shape}")
        n_w = dr.shape[1]
        if dpi_others is not None:
            dpi = np.ascontiguousarray(dpi_others, dtype=np.float64)
            if dpi.shape != (n_s, n_b, n_w):
                raise ValueError(
                    f"dpi_others: expected shape ({n_s}, {n_b}, {n_w}), got {dpi.shape}"
                )
        if dq_init is not None:
            dq_start = np.asarray(dq_init, dtype=np.float64)
            if dq_start.shape != (n_s, n_a, n_w):
                raise ValueError(
                    f"dq_init: expected shape ({n_s}, {n_a}, {n_w}), got {dq_start.shape}"
                )
            dq_start = np.ascontiguousarray(dq_start * active[:, None, None])
    return q_start, dr, dpi, dq_start


def _choose_order(lv: _Level, method: str) -> None:
    """Set ``lv.order`` and ``lv.use_ordered`` for ``method`` (module docstring)."""
    if method != "jacobi":
        lv.order = get_ordering(lv.ns_key, lv.active)
        lv.use_ordered = method == "ordered" or lv.order.suitable(lv.ns.shape[0])


def _solve_values(
    lv: _Level, q_start: np.ndarray | None
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """The value fixed point: an ordered pass if chosen, then Jacobi sweeps if still needed.

    Returns:
        ``(q, bk, residual, sweeps)``; ``bk[s] = reward[s] + gamma cont[s] V[s]``.

    Raises:
        ValueError: a p-norm with non-positive Q.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    ns, pi, reward, cont, gamma, kind, param = (
        lv.ns, lv.pi, lv.reward, lv.cont, lv.gamma, lv.kind, lv.param
    )
    n_s, n_a, _ = lv.ns.shape
    active, tol, max_sweeps = lv.active, lv.tol, lv.max_sweeps
    sweeps = 0
    residual = np.inf
    bk = np.empty(n_s)
    if lv.use_ordered:
        assert lv.order is not None
        q = q_start if q_start is not None else np.empty((n_s, n_a))
        fails = wave_value(
            lv.order, pi, reward, cont, gamma, kind, param, q_start is not None,
            tol * (1.0 - gamma), max_sweeps, q, bk,
        )  # fmt: skip
        sweeps += 1
        if fails:
            raise RuntimeError(
                f"solve_level: value iteration not converged in {fails} cyclic components "
                f"after {max_sweeps} inner sweeps (tol {tol:.3g})"
            )
        residual = K.value_residual_at(ns, pi, bk, cont, q, lv.order.cyclic_states)
        if kind == 1 and not np.all(q[active] > 0):
            _raise_pnorm(q, active)
    elif q_start is not None:
        q = q_start
        if K.backup(q, reward, cont, gamma, kind, param, bk, np.empty((1, 1)), False, _NCHUNK):
            _raise_pnorm(q, active)
    else:  # the immediate term: one sweep with V = 0 (bk = reward), not counted
        q = np.empty((n_s, n_a))
        _, bad = K.value_sweep(
            ns, pi, np.array(reward), reward, cont, gamma, kind, param, np.zeros((n_s, n_a)),
            q, bk, _NCHUNK,
        )  # fmt: skip
        if bad:
            _raise_pnorm(q, active)
    if not (lv.use_ordered and residual <= tol):
        q, bk, residual, n = _jacobi_values(
            ns, pi, reward, cont, gamma, kind, param, q, bk, tol, max_sweeps, active
        )
        sweeps += n
    return q, bk, residual, sweeps


def _solve_gradient(
    lv: _Level,
    q: np.ndarray,
    bk: np.ndarray,
    dr: np.ndarray,
    dpi: np.ndarray | None,
    dq_start: np.ndarray | None,
) -> tuple[np.ndarray, float, int]:
    """The linear gradient recursion at the converged ``q``, solved like the values.

    Returns:
        ``(dq, residual, sweeps)``.

    Raises:
        ValueError: a p-norm with non-positive Q.
        RuntimeError: no convergence within ``max_sweeps``.
    """
    ns, pi, reward, cont, gamma, kind, param = (
        lv.ns, lv.pi, lv.reward, lv.cont, lv.gamma, lv.kind, lv.param
    )
    n_s, n_a, _ = lv.ns.shape
    tol, max_sweeps = lv.tol, lv.max_sweeps
    n_w = dr.shape[1]
    wts = np.empty((n_s, n_a))
    if K.backup(q, reward, cont, gamma, kind, param, bk, wts, True, _NCHUNK):
        _raise_pnorm(q, lv.active)
    has_dpi = dpi is not None
    dpi_arr = readonly(dpi if dpi is not None else np.zeros((1, 1, 1)))
    dr = readonly(dr)
    ext = np.empty((n_s, n_w))
    g_sweeps = 0
    d_residual = np.inf
    if lv.use_ordered:
        assert lv.order is not None
        dq = dq_start if dq_start is not None else np.empty((n_s, n_a, n_w))
        fails = wave_grad(
            lv.order, pi, dpi_arr, has_dpi, bk, cont, wts, gamma, dr, dq_start is not None,
            tol * (1.0 - gamma), max_sweeps, dq, ext,
        )  # fmt: skip
        g_sweeps += 1
        if fails:
            raise RuntimeError(
                f"solve_level: gradient iteration not converged in {fails} cyclic components "
                f"after {max_sweeps} inner sweeps (tol {tol:.3g})"
            )
        d_residual = K.grad_residual_at(
            ns, pi, dpi_arr, has_dpi, bk, ext, cont, dq, lv.order.cyclic_states
        )
    elif dq_start is not None:
        dq = dq_start
        K.ext_from_dq(dq, wts, dr, cont, gamma, ext, _NCHUNK)
    else:  # the immediate term: one sweep with dQ = 0 (ext = dreward), not counted
        dq = np.empty((n_s, n_a, n_w))
        K.grad_sweep(
            ns, pi, dpi_arr, has_dpi, bk, np.array(dr), cont, wts, gamma, dr,
            np.zeros((n_s, n_a, n_w)), dq, ext, _NCHUNK,
        )  # fmt: skip
    if not (lv.use_ordered and d_residual <= tol):
        dq, d_residual, n = _jacobi_grad(
            ns, pi, dpi_arr, has_dpi, bk, cont, wts, gamma, dr, dq, ext, tol, max_sweeps
        )
        g_sweeps += n
    return dq, d_residual, g_sweeps

def _jacobi_values(
    ns: np.ndarray,
    pi: np.ndarray,
    reward: np.ndarray,
    cont: np.ndarray,
    gamma: float,
    kind: int,
    param: float,
    q: np.ndarray,
    bk: np.ndarray,
    tol: float,
    max_sweeps: int,
    active: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, float, int]:
    """Jacobi sweeps from ``q`` (with ``bk = backup(q)``) until the residual is ``<= tol``.

    Returns ``(q, bk, residual, sweeps)``; ``q`` is the last image ``T(q_prev)`` as in the
    reference. At least one sweep is done (it measures the residual).
    """
    q_new = np.empty_like(q)
    bk_new = np.empty_like(bk)
    sweeps = 0
    while True:
        residual, bad = K.value_sweep(
            ns, pi, bk, reward, cont, gamma, kind, param, q, q_new, bk_new, _NCHUNK
        )
        sweeps += 1
        q, q_new = q_new, q
        bk, bk_new = bk_new, bk
        if bad:
            _raise_pnorm(q, active)
        if residual <= tol:
            return q, bk, float(residual), sweeps
        if sweeps >= max_sweeps:
            raise RuntimeError(
                f"solve_level: value iteration not converged after {sweeps} sweeps "
                f"(residual {residual:.3g} > tol {tol:.3g})"
            )


def _jacobi_grad(
    ns: np.ndarray,
    pi: np.ndarray,
    dpi: np.ndarray,
    has_dpi: bool,
    bk: np.ndarray,
    cont: np.ndarray,
    wts: np.ndarray,
    gamma: float,
    dr: np.ndarray,
    dq: np.ndarray,
    ext: np.ndarray,
    tol: float,
    max_sweeps: int,
) -> tuple[np.ndarray, float, int]:
    """Jacobi sweeps of the gradient recursion from ``dq`` (``ext = ext(dq)``) to ``tol``."""
    dq_new = np.empty_like(dq)
    ext_new = np.empty_like(ext)
    sweeps = 0
    while True:
        residual = K.grad_sweep(
            ns, pi, dpi, has_dpi, bk, ext, cont, wts, gamma, dr, dq, dq_new, ext_new, _NCHUNK
        )
        sweeps += 1
        dq, dq_new = dq_new, dq
        ext, ext_new = ext_new, ext
        if residual <= tol:
            return dq, float(residual), sweeps
        if sweeps >= max_sweeps:
            raise RuntimeError(
                f"solve_level: gradient iteration not converged after {sweeps} sweeps "
                f"(residual {residual:.3g} > tol {tol:.3g})"
            )
