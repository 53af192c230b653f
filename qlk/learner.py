"""Learning reward weights by maximising the cognition-aware IRL objective.

The optimiser (:func:`maximize`) and the ql-k core (:func:`fit_qlk`) under the one fitting
entry point :func:`qlk.fit.fit`, which runs ql-k and PR2 through :func:`fit_qlk` and
LF-MaxEnt through :func:`maximize`. A thin layer over :func:`qlk.objective.objective`
(Tian, Tomizuka and Sun, IROS 2021, eq. 2). The maximised function is the per-transition
objective with an L2 penalty,

    ``F(theta) = J(theta) / N - (l2 / 2) ||theta||^2``,

with ``J`` the expected log-likelihood (eq. 2, or eq. 1 with ``fixed_levels``) and ``N``
the total number of demonstrated transitions (so the learning rate and ``l2`` do not
depend on the data size). Methods:

* ``"gd"``: gradient ascent ``theta += learning_rate * dF``; a step that lowers ``F`` is
  rejected and the learning rate halved (the iteration still counts).
* ``"lbfgs"``: scipy's L-BFGS-B on ``-F``.

Both warm-start each hierarchy solve from the previous one. Stopping: gradient norm
``||dF|| <= tol_grad``, objective change ``|F_new - F| <= tol_obj`` or ``max_iter``
iterations. Initial weights are drawn from the passed ``np.random.Generator`` (standard
normal; pass ``init=`` for the p-norm, which needs positive rewards).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any, Literal

import numpy as np

from qlk.demonstration import Demonstration, validate_demonstrations
from qlk.game import Game
from qlk.hierarchy import Hierarchy, QLKSettings
from qlk.objective import ObjectiveResult, objective

__all__ = [
    "Evaluate",
    "FitResult",
    "History",
    "IterationRecord",
    "fit_qlk",
    "maximize",
    "normalize_weights",
]


def normalize_weights(game: Game, theta: np.ndarray) -> tuple[np.ndarray, ...]:
    """Per-agent weights scaled to unit L2 norm (zero vectors are left at zero)."""
    out = []
    for w in game.split_weights(theta):
        norm = float(np.linalg.norm(w))
        out.append(w / norm if norm > 0 else w.copy())
    return tuple(out)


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


@dataclass(frozen=True, eq=False)
class History:
    """Per-iteration records of a fit."""

    records: tuple[IterationRecord, ...]
    """One record per iteration, the initial point first."""

    def __len__(self) -> int:
        return len(self.records)

    @property
    def objective(self) -> np.ndarray:
        """``objective[iter]``."""
        return np.array([r.objective for r in self.records])

    @property
    def marginal_loglik(self) -> np.ndarray:
        """``marginal_loglik[iter]``."""
        return np.array([r.marginal_loglik for r in self.records])

    @property
    def weights(self) -> np.ndarray:
        """``weights[iter, w]``."""
        return np.array([r.theta for r in self.records])

    @property
    def posteriors(self) -> np.ndarray:
        """``posteriors[iter, d, i, k]``."""
        return np.array([r.posterior for r in self.records])


@dataclass(frozen=True, eq=False)
class FitResult:
    """Result of :func:`fit_qlk`."""

    theta: np.ndarray
    """Learned flat weights ``[W]``."""
    weights: tuple[np.ndarray, ...]
    """Learned weights per agent."""
    normalized_weights: tuple[np.ndarray, ...]
    """Per-agent weights scaled to unit L2 norm (as in the paper's figures)."""
    posterior: np.ndarray
    """Final level posteriors ``posterior[d, i, k]``."""
    levels: tuple[int, ...]
    """Level set the posterior's ``k`` axis indexes."""
    history: History
    """Per-iteration records."""
    converged: bool
    """True if a tolerance (not ``max_iter``) stopped the fit."""
    reason: str
    """Why the fit stopped: ``"grad"``, ``"obj"``, ``"max_iter"`` (or scipy's message)."""
    result: ObjectiveResult
    """The objective at ``theta``."""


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

    Returns:
        ``(records, converged, reason)``; ``records[0]`` is the initial point and
        ``reason`` is ``"grad"``, ``"obj"``, ``"max_iter"`` or scipy's message.

    Raises:
        ValueError: bad hyperparameters.
    """
    _check_options(learning_rate, l2, max_iter, method)
    full, free = _held_weights(theta, fixed)
    record = _recorder(evaluate, full, free, max(int(n_transitions), 1), l2)
    records: list[IterationRecord] = []
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=int(max_iter), desc=desc, leave=False, disable=None)  # off if no TTY
    emit = _emitter(records, callback, bar)
    theta = full[free]
    try:
        if method == "gd":
            reason = _gd(record, emit, theta, learning_rate, max_iter, tol_grad, tol_obj)
        else:
            reason = _lbfgs(record, emit, theta, max_iter, tol_grad, tol_obj)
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
    evaluate: Evaluate, full: np.ndarray, free: np.ndarray, n: int, l2: float
) -> _Record:
    """``(iteration, free weights, learning rate) -> (record, F, dF)`` over the free weights."""

    def record(it: int, xf: np.ndarray, lr: float) -> tuple[IterationRecord, float, np.ndarray]:
        x = full.copy()
        x[free] = np.asarray(xf, dtype=np.float64)
        j, dj, marg, post = evaluate(x)
        xr = x[free]
        f = float(j) / n - 0.5 * l2 * float(xr @ xr)
        g = np.asarray(dj, dtype=np.float64)[free] / n - l2 * xr
        rec = IterationRecord(
            iteration=it,
            objective=float(j),
            regularised=f,
            marginal_loglik=float(marg),
            grad_norm=float(np.linalg.norm(g)),
            theta=x,
            posterior=np.array(post),
            learning_rate=lr,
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
) -> str:
    rec, f, g = record(0, theta, lr)
    emit(rec)
    for it in range(1, int(max_iter) + 1):
        if rec.grad_norm <= tol_grad:
            return "grad"
        cand = theta + lr * g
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


def fit_qlk(
    game: Game,
    demos: Sequence[Demonstration],
    settings: QLKSettings,
    *,
    rng: np.random.Generator,
    learning_rate: float = 0.5,
    l2: float = 0.0,
    max_iter: int = 200,
    tol_grad: float = 1e-6,
    tol_obj: float = 1e-10,
    method: Literal["gd", "lbfgs"] = "gd",
    init: np.ndarray | Sequence[float] | None = None,
    callback: Callable[[IterationRecord], None] | None = None,
    progress: bool = False,
    prior: np.ndarray | Sequence[float] | None = None,
    fixed_levels: Sequence[int] | None = None,
    fixed_weights: Mapping[int, float] | None = None,
) -> FitResult:
    """Learn the reward weights of all agents from demonstrations (see the module doc).

    Args:
        game: the game.
        demos: the demonstrations (validated once here).
        settings: ql-k settings (level set K, rationality, smooth max, backend).
        rng: source of the random initial weights.
        learning_rate: gd step size (> 0).
        l2: L2 penalty (>= 0) on the flat weights.
        max_iter: maximum iterations.
        tol_grad: stop when ``||dF|| <= tol_grad``.
        tol_obj: stop when ``|F_new - F| <= tol_obj`` after an accepted step.
        method: ``"gd"`` or ``"lbfgs"``.
        init: initial weights ``[W]``; default ``rng.standard_normal(W)``.
        callback: called with every :class:`IterationRecord`.
        progress: show a tqdm progress bar.
        prior: level prior (see :func:`qlk.inference.resolve_prior`).
        fixed_levels: fixed level per agent (plain likelihood, eq. 1).
        fixed_weights: flat weight index -> value of weights held fixed (see
            :func:`maximize`).

    Returns:
        The :class:`FitResult`.

    Raises:
        ValueError: bad hyperparameters or initial weights.
    """
    if init is None:
        theta = rng.standard_normal(game.n_weights)
    else:
        theta = game.join_weights(game.split_weights(init))
    validate_demonstrations(game, demos, "demos")
    qlk = _QLKObjective(game, demos, settings, prior, fixed_levels)
    records, converged, reason = maximize(
        qlk.evaluate, theta, n_transitions=sum(d.n_steps for d in demos),
        learning_rate=learning_rate, l2=l2, max_iter=max_iter, tol_grad=tol_grad,
        tol_obj=tol_obj, method=method, callback=callback, progress=progress, desc="fit_qlk",
        fixed=fixed_weights,
    )  # fmt: skip
    final = records[-1].theta
    res = qlk.at(final)
    return FitResult(
        theta=final,
        weights=game.split_weights(final),
        normalized_weights=normalize_weights(game, final),
        posterior=res.posterior,
        levels=res.levels,
        history=History(tuple(records)),
        converged=converged,
        reason=reason,
        result=res,
    )


class _QLKObjective:
    """Eq. 2 (or eq. 1) as :data:`Evaluate`, warm-starting each solve from the previous one.

    The last few results are kept by weights, so that the final one is not solved twice.
    """

    def __init__(
        self,
        game: Game,
        demos: Sequence[Demonstration],
        settings: QLKSettings,
        prior: np.ndarray | Sequence[float] | None,
        fixed_levels: Sequence[int] | None,
    ) -> None:
        self.game, self.demos, self.settings = game, demos, settings
        self.prior, self.fixed_levels = prior, fixed_levels
        self.results: dict[bytes, ObjectiveResult] = {}
        self.last: Hierarchy | None = None

    def evaluate(self, x: np.ndarray) -> tuple[float, np.ndarray, float, np.ndarray]:
        """``(J, dJ, marginal log-likelihood, posterior)`` at flat weights ``x``."""
        res = objective(
            self.game, x, self.demos, self.settings, prior=self.prior,
            fixed_levels=self.fixed_levels, warm=self.last, validate=False,
        )  # fmt: skip
        self.last = res.hierarchy
        if len(self.results) >= 4:
            self.results.pop(next(iter(self.results)))
        self.results[x.tobytes()] = res
        assert res.grad is not None
        return res.value, res.grad, res.marginal_loglik, res.posterior

    def at(self, x: np.ndarray) -> ObjectiveResult:
        """The result at ``x``: a kept one, or solved once more (warm-started)."""
        res = self.results.get(x.tobytes())
        if res is None:
            res = objective(
                self.game, x, self.demos, self.settings, prior=self.prior,
                fixed_levels=self.fixed_levels, warm=self.last, validate=False,
            )  # fmt: skip
        return res
