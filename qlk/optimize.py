"""The optimiser of every learner: gradient ascent or L-BFGS-B on a per-transition objective.

:func:`maximize` maximises ``F(x) = J(x) / N - (l2 / 2) ||theta||^2`` for any objective
``J`` with its gradient (:mod:`qlk.learner` documents the rules: gd with step halving,
scipy's L-BFGS-B, the stopping tests, held weights). ``x = [theta, p]``: the flat weights
and, with ``n_level_params = P > 0``, ``P`` switch probabilities of the Markov level model
(:mod:`qlk.level_dynamics`) that are kept in ``[0, RHO_MAX]`` (clipped by gd, bounds in
L-BFGS-B) and not penalised.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np

from qlk.level_dynamics import RHO_MAX

__all__ = ["Evaluate", "IterationRecord", "maximize"]


@dataclass(frozen=True, eq=False)
class IterationRecord:
    """The state after one iteration (index 0 = the initial weights)."""

    iteration: int
    """Iteration number (0 = initial point)."""
    objective: float
    """``J(theta)``: expected log-likelihood eq. 2 (or eq. 1), summed over demonstrations."""
    regularised: float
    """``F(theta) = J / N - (l2 / 2) ||theta||^2``, the maximised function."""
    marginal_loglik: float
    """``sum_xi log sum_kbar P(xi | w, kbar) P(kbar)``."""
    grad_norm: float
    """``||dF / dtheta||``."""
    theta: np.ndarray
    """Flat weights ``[W]``."""
    posterior: np.ndarray
    """Level posteriors ``posterior[d, i, k]``."""
    learning_rate: float
    """Learning rate in use (gd) or ``nan`` (lbfgs)."""
    level_switch: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """The learned switch probabilities ``p[j]`` (the last ``n_level_params`` entries of the
    optimised vector; empty without them)."""


Evaluate = Callable[[np.ndarray], tuple[float, np.ndarray, float, np.ndarray]]
"""``theta -> (J, dJ/dtheta, marginal log-likelihood, posterior[d, i, k])``."""

_Record = Callable[[int, np.ndarray, float], tuple[IterationRecord, float, np.ndarray]]
"""``(iteration, free weights, learning rate) -> (record, F, dF)``."""


def maximize(
    evaluate: Evaluate,
    theta: np.ndarray,
    *,
    n_transitions: int,
    learning_rate: float = 0.5,
    l2: float = 0.0,
    max_iter: int = 200,
    tol_grad: float = 1e-6,
    tol_obj: float = 1e-10,
    method: Literal["gd", "lbfgs"] = "gd",
    callback: Callable[[IterationRecord], None] | None = None,
    progress: bool = False,
    desc: str = "fit",
    fixed: Mapping[int, float] | None = None,
    n_level_params: int = 0,
) -> tuple[list[IterationRecord], bool, str]:
    """Maximise ``F = J / N - (l2/2) ||theta||^2`` for any objective ``J`` (module doc rules).

    The optimiser of :func:`fit_qlk`, reusable for other likelihoods (e.g. the baselines).

    Args:
        evaluate: ``theta -> (J, dJ, marginal log-likelihood, posterior[d, i, k])``;
            a ``ValueError``/``RuntimeError`` on a gd candidate counts as a failed step.
        theta: initial flat weights.
        n_transitions: ``N`` (the objective is divided by it).
        learning_rate: gd step size (> 0).
        l2: L2 penalty (>= 0).
        max_iter: maximum iterations (>= 0).
        tol_grad: stop when ``||dF|| <= tol_grad``.
        tol_obj: stop when ``|F_new - F| <= tol_obj`` (gd) / scipy's ``ftol`` (lbfgs).
        method: ``"gd"`` or ``"lbfgs"``.
        callback: called with every :class:`IterationRecord`.
        progress: show a tqdm bar.
        desc: the bar's label.
        fixed: flat weight index -> value of weights that are not learned (e.g. a merge
            game's fixed crash weight): they are set to the value and held there; the
            optimiser, ``||dF||`` and the L2 penalty see only the free weights.
        n_level_params: the last ``P`` entries of ``theta`` are switch probabilities (module
            doc), recorded in :attr:`IterationRecord.level_switch`.

    Returns:
        ``(records, converged, reason)``; ``records[0]`` is the initial point and
        ``reason`` is ``"grad"``, ``"obj"``, ``"max_iter"`` or scipy's message.

    Raises:
        ValueError: bad hyperparameters.
    """
    _check_options(learning_rate, l2, max_iter, method)
    full, free = _held_weights(theta, fixed)
    n_p = int(n_level_params)
    if not 0 <= n_p <= full.size:
        raise ValueError(f"n_level_params: expected 0..{full.size}, got {n_level_params}")
    level = np.zeros(full.size, dtype=bool)
    level[full.size - n_p :] = True
    full[level] = np.clip(full[level], 0.0, RHO_MAX)
    record = _recorder(evaluate, full, free, max(int(n_transitions), 1), l2, level)
    bounds: list[tuple[float | None, float | None]] = [
        (0.0, RHO_MAX) if b else (None, None) for b in level[free]
    ]
    records: list[IterationRecord] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(max_iter), desc=desc, leave=False, disable=None)  # off if no TTY
    emit = _emitter(records, callback, bar)
    theta = full[free]
    try:
        if method == "gd":
            reason = _gd(record, emit, theta, learning_rate, max_iter, tol_grad, tol_obj, bounds)
        else:
            reason = _lbfgs(record, emit, theta, max_iter, tol_grad, tol_obj, bounds)
    finally:
        if bar is not None:
            bar.close()
    return records, reason in ("grad", "obj"), reason


def _check_options(learning_rate: float, l2: float, max_iter: int, method: str) -> None:
    """Refuse bad hyperparameters of :func:`maximize` (``ValueError`` naming the option)."""
    if not learning_rate > 0:
        raise ValueError(f"learning_rate: expected > 0, got {learning_rate}")
    if not l2 >= 0:
        raise ValueError(f"l2: expected >= 0, got {l2}")
    if int(max_iter) < 0:
        raise ValueError(f"max_iter: expected >= 0, got {max_iter}")
    if method not in ("gd", "lbfgs"):
        raise ValueError(f"method: expected 'gd' or 'lbfgs', got {method!r}")


def _held_weights(
    theta: np.ndarray, fixed: Mapping[int, float] | None
) -> tuple[np.ndarray, np.ndarray]:
    """The full weights with the fixed ones set, and the mask of the free ones.

    Raises:
        ValueError: a fixed index out of range or a non-finite fixed value.
    """
    full = np.array(theta, dtype=np.float64)
    free = np.ones(full.size, dtype=bool)
    for j, v in (fixed or {}).items():
        if not 0 <= int(j) < full.size or not math.isfinite(float(v)):
            raise ValueError(f"fixed: bad entry {j}: {v} for {full.size} weights")
        full[int(j)] = float(v)
        free[int(j)] = False
    return full, free


def _recorder(
    evaluate: Evaluate, full: np.ndarray, free: np.ndarray, n: int, l2: float, level: np.ndarray
) -> _Record:
    """``(iteration, free entries, learning rate) -> (record, F, dF)`` over the free entries.

    ``level`` marks the switch probabilities: not penalised, recorded apart from ``theta``.
    """
    lvl = level[free]
    pen = (~lvl).astype(np.float64)

    def record(it: int, xf: np.ndarray, lr: float) -> tuple[IterationRecord, float, np.ndarray]:
        x = full.copy()
        x[free] = np.asarray(xf, dtype=np.float64)
        j, dj, marg, post = evaluate(x)
        xr = x[free] * pen
        f = float(j) / n - 0.5 * l2 * float(xr @ xr)
        g = np.asarray(dj, dtype=np.float64)[free] / n - l2 * xr
        shown = g.copy()  # the projected gradient: zero where a bound holds a probability
        at_lo, at_hi = lvl & (x[free] <= 0.0), lvl & (x[free] >= RHO_MAX)
        shown[(at_lo & (g < 0)) | (at_hi & (g > 0))] = 0.0
        rec = IterationRecord(
            iteration=it,
            objective=float(j),
            regularised=f,
            marginal_loglik=float(marg),
            grad_norm=float(np.linalg.norm(shown)),
            theta=x[~level],
            posterior=np.array(post),
            learning_rate=lr,
            level_switch=x[level],
        )
        return rec, f, g

    return record


def _emitter(
    records: list[IterationRecord],
    callback: Callable[[IterationRecord], None] | None,
    bar: Any,
) -> Callable[[IterationRecord], None]:
    """Keep each record, pass it to ``callback`` and advance the progress ``bar`` (if any)."""

    def emit(rec: IterationRecord) -> None:
        records.append(rec)
        if callback is not None:
            callback(rec)
        if bar is not None and rec.iteration > 0:
            bar.update(1)
            bar.set_postfix(F=f"{rec.regularised:.6g}", g=f"{rec.grad_norm:.3g}")

    return emit



def _gd(
    record: _Record,
    emit: Callable[[IterationRecord], None],
    theta: np.ndarray,
    lr: float,
    max_iter: int,
    tol_grad: float,
    tol_obj: float,
    bounds: list[tuple[float | None, float | None]],
) -> str:
    lo = np.array([-np.inf if b[0] is None else b[0] for b in bounds])
    hi = np.array([np.inf if b[1] is None else b[1] for b in bounds])
    rec, f, g = record(0, theta, lr)
    emit(rec)
    for it in range(1, int(max_iter) + 1):
        if rec.grad_norm <= tol_grad:
            return "grad"
        cand = np.clip(theta + lr * g, lo, hi)
        try:
            rec_c, f_c, g_c = record(it, cand, lr)
            ok = f_c >= f - 1e-12 * max(1.0, abs(f))
        except (ValueError, RuntimeError):
            ok = False  # e.g. the p-norm left its domain: a failed step
        if not ok:
            lr *= 0.5
            rec = replace(rec, iteration=it, learning_rate=lr)
            emit(rec)
            continue
        change = abs(f_c - f)
        theta, rec, f, g = cand, rec_c, f_c, g_c
        emit(rec)
        if change <= tol_obj:
            return "obj"
    return "grad" if rec.grad_norm <= tol_grad else "max_iter"


def _lbfgs(
    record: _Record,
    emit: Callable[[IterationRecord], None],
    theta: np.ndarray,
    max_iter: int,
    tol_grad: float,
    tol_obj: float,
    bounds: list[tuple[float | None, float | None]],
) -> str:
    from scipy.optimize import minimize

    cache: dict[bytes, tuple[IterationRecord, float, np.ndarray]] = {}

    def evaluate(x: np.ndarray) -> tuple[IterationRecord, float, np.ndarray]:
        key = np.asarray(x, dtype=np.float64).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = record(0, x, float("nan"))
        return cache[key]

    def fun(x: np.ndarray) -> tuple[float, np.ndarray]:
        _, f, g = evaluate(x)
        return -f, -g

    emit(evaluate(theta)[0])
    if int(max_iter) == 0:
        return "max_iter"
    count = [0]

    def on_iter(xk: np.ndarray) -> None:
        count[0] += 1
        emit(replace(evaluate(xk)[0], iteration=count[0]))

    out = minimize(
        fun,
        theta,
        jac=True,
        method="L-BFGS-B",
        bounds=bounds if any(b != (None, None) for b in bounds) else None,
        callback=on_iter,
        options={"maxiter": int(max_iter), "gtol": tol_grad, "ftol": tol_obj},
    )
    rec = evaluate(out.x)[0]
    if rec.grad_norm <= tol_grad:
        return "grad"
    if out.nit >= int(max_iter):
        return "max_iter"
    if out.success:
        return "obj"
    return str(out.message)
