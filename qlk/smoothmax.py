"""Smooth maxima over actions: the soft state value ``V[s] = smoothmax_a Q[s, a]``.

Two kinds (Tian, Tomizuka and Sun, IROS 2021, eq. 3 uses a smooth max in the ql-k
Bellman equation):

* ``"lse"``: log-sum-exp with temperature ``tau``,
  ``V[s] = tau * log sum_a exp(Q[s, a] / tau)``. Stable for any sign of ``Q``; it
  over-estimates ``max_a Q`` by at most ``tau * log|A|`` per step, i.e. at most
  ``gamma * tau * log|A| / (1 - gamma)`` in the discounted value. With ``tau = 1/lambda``
  (the default, filled in by :meth:`SmoothMax.resolve`) ``V`` is the soft value that is
  consistent with the quantal policy ``softmax(lambda Q)`` (eq. 4).
* ``"pnorm"``: the paper's p-norm ``V[s] = (sum_a Q[s, a]**kappa)**(1/kappa)``. It needs
  strictly positive ``Q`` and lies in ``[max Q, |A|**(1/kappa) max Q]``, so value iteration
  contracts only if ``gamma * |A|**(1/kappa) < 1`` (:meth:`SmoothMax.check_contraction`).

Both are computed with the row maximum factored out. Index order: ``q[s, a]`` in,
``V[s]`` and the weights ``dV/dQ[s, a]`` out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

__all__ = ["SmoothMax", "smooth_max", "smooth_max_weights"]


@dataclass(frozen=True)
class SmoothMax:
    """Settings of the smooth maximum used in the ql-k Bellman equation (eq. 3).

    Validation happens on construction.
    """

    kind: Literal["lse", "pnorm"] = "lse"
    """``"lse"`` (log-sum-exp with temperature) or ``"pnorm"`` (the paper's p-norm)."""
    temperature: float | None = None
    """lse only: temperature ``tau`` > 0 [units of reward]; ``None`` = ``1/lambda`` of the
    reasoning agent (filled in by :meth:`resolve`)."""
    kappa: float = 100.0
    """pnorm only: the exponent ``kappa`` >= 1 (dimensionless)."""

    def __post_init__(self) -> None:
        if self.kind not in ("lse", "pnorm"):
            raise ValueError(f"kind: expected 'lse' or 'pnorm', got {self.kind!r}")
        if self.temperature is not None:
            t = float(self.temperature)
            if not (math.isfinite(t) and t > 0):
                raise ValueError(f"temperature: expected a finite value > 0 or None, got {t}")
            object.__setattr__(self, "temperature", t)
        k = float(self.kappa)
        if not (math.isfinite(k) and k >= 1.0):
            raise ValueError(f"kappa: expected a finite value >= 1, got {k}")
        object.__setattr__(self, "kappa", k)

    def resolve(self, rationality: float) -> SmoothMax:
        """Return a copy with the temperature filled in (lse: ``1/rationality`` if unset).

        Args:
            rationality: the reasoning agent's lambda (> 0).

        Raises:
            ValueError: if ``rationality`` is not a finite positive number.
        """
        lam = float(rationality)
        if not (math.isfinite(lam) and lam > 0):
            raise ValueError(f"rationality: expected a finite value > 0, got {lam}")
        if self.kind == "lse" and self.temperature is None:
            return replace(self, temperature=1.0 / lam)
        return self

    def check_contraction(self, gamma: float, n_actions: int) -> None:
        """Refuse settings under which value iteration cannot converge.

        The p-norm scales values by up to ``|A|**(1/kappa)``, so the Bellman operator is a
        contraction only if ``gamma * |A|**(1/kappa) < 1``. Log-sum-exp is 1-Lipschitz, so
        it contracts for every ``gamma < 1``.

        Raises:
            ValueError: for the p-norm with ``gamma * n_actions**(1/kappa) >= 1``.
        """
        if self.kind == "pnorm":
            factor = float(gamma) * float(n_actions) ** (1.0 / self.kappa)
            if factor >= 1.0:
                raise ValueError(
                    f"kappa: p-norm value iteration does not contract: gamma * |A|**(1/kappa) = "
                    f"{gamma} * {n_actions}**(1/{self.kappa}) = {factor:.6g} >= 1; "
                    "increase kappa or decrease gamma"
                )


def _check(q: np.ndarray, smooth: SmoothMax, active: np.ndarray | None) -> np.ndarray:
    q = np.asarray(q, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] == 0:
        raise ValueError(f"q: expected shape [S, A] with A >= 1, got {q.shape}")
    if smooth.kind == "lse" and smooth.temperature is None:
        raise ValueError("temperature: unresolved; call SmoothMax.resolve(rationality) first")
    if active is not None:
        active = np.asarray(active, dtype=bool)
        if active.shape != (q.shape[0],):
            raise ValueError(f"active: expected shape ({q.shape[0]},), got {active.shape}")
    if smooth.kind == "pnorm":
        rows = q if active is None else q[active]
        if rows.size and not np.all(rows > 0):
            s = int(np.argwhere(~(rows > 0))[0][0])
            if active is not None:
                s = int(np.flatnonzero(active)[s])
            raise ValueError(
                f"q: the p-norm smooth max needs positive Q; Q[{s}] = {q[s].tolist()} "
                "(make rewards positive or use kind='lse')"
            )
    return q


def smooth_max(q: np.ndarray, smooth: SmoothMax, *, active: np.ndarray | None = None) -> np.ndarray:
    """Smooth maximum over actions, ``V[s] = smoothmax_a q[s, a]``.

    Args:
        q: action values ``q[s, a]``.
        smooth: resolved settings (lse temperature set).
        active: optional bool mask ``[S]`` of the rows to evaluate (non-terminal states);
            other rows get ``V = 0``. ``None`` = all rows.

    Returns:
        ``V[s]`` (float64).

    Raises:
        ValueError: unresolved temperature, wrong shape, or (p-norm) a non-positive ``q``
            on an active row.
    """
    q = _check(q, smooth, active)
    m = q.max(axis=1)
    if smooth.kind == "lse":
        tau = float(smooth.temperature)  # type: ignore[arg-type]
        v = m + tau * np.log(np.exp((q - m[:, None]) / tau).sum(axis=1))
    else:
        kappa = smooth.kappa
        safe = np.where(m > 0, m, 1.0)
        ratio = np.clip(q / safe[:, None], 0.0, None)
        v = np.where(m > 0, safe * np.sum(ratio**kappa, axis=1) ** (1.0 / kappa), 0.0)
    if active is not None:
        v = np.where(np.asarray(active, dtype=bool), v, 0.0)
    return v


def smooth_max_weights(
    q: np.ndarray, smooth: SmoothMax, *, active: np.ndarray | None = None
) -> np.ndarray:
    """Derivative of the smooth maximum, ``dV[s]/dQ[s, a]``.

    lse: ``softmax(q / tau)`` (rows sum to 1); pnorm: ``(q / V)**(kappa - 1)`` (rows sum to
    at most ``|A|**(1/kappa)``). Rows outside ``active`` are 0.

    Args:
        q: action values ``q[s, a]``.
        smooth: resolved settings.
        active: optional bool mask ``[S]`` of rows to evaluate; ``None`` = all rows.

    Returns:
        ``weights[s, a]`` (float64).

    Raises:
        ValueError: as :func:`smooth_max`.
    """
    q = _check(q, smooth, active)
    m = q.max(axis=1, keepdims=True)
    if smooth.kind == "lse":
        tau = float(smooth.temperature)  # type: ignore[arg-type]
        e = np.exp((q - m) / tau)
        wts = e / e.sum(axis=1, keepdims=True)
    else:
        kappa = smooth.kappa
        safe = np.where(m > 0, m, 1.0)
        ratio = np.clip(q / safe, 0.0, None)
        norm = np.sum(ratio**kappa, axis=1, keepdims=True) ** (1.0 / kappa)
        norm = np.where(norm > 0, norm, 1.0)
        wts = np.where(m > 0, (ratio / norm) ** (kappa - 1.0), 0.0)
    if active is not None:
        wts = np.where(np.asarray(active, dtype=bool)[:, None], wts, 0.0)
    return wts
