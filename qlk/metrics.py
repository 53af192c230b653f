"""Evaluation metrics: weight recovery (Pearson, Spearman) and log-likelihoods.

Weights are compared per agent and overall (the concatenation ``theta = [w_1, ..., w_n]``);
reward weights are identified only up to scale under the quantal model with a fixed
lambda, so correlations, not distances, are the primary metric (as in Tian, Tomizuka and
Sun, IROS 2021, which reports normalised weights).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from qlk.demonstration import Demonstration
from qlk.hierarchy import Hierarchy
from qlk.inference import step_logliks

__all__ = [
    "WeightCorrelation",
    "log_likelihood",
    "mean_step_loglik",
    "unit_weights",
    "weight_correlation",
    "weight_recovery",
]


@dataclass(frozen=True)
class WeightCorrelation:
    """Correlation between learned and true weights (``nan`` where undefined)."""

    pearson: tuple[float, ...]
    """Pearson correlation coefficient per agent."""
    spearman: tuple[float, ...]
    """Spearman rank correlation per agent."""
    pearson_all: float
    """Pearson over the concatenated weights of all agents."""
    spearman_all: float
    """Spearman over the concatenated weights of all agents."""

    def as_dict(self) -> dict[str, float | list[float]]:
        """JSON-friendly form."""
        return {
            "pearson": list(self.pearson),
            "spearman": list(self.spearman),
            "pearson_all": self.pearson_all,
            "spearman_all": self.spearman_all,
        }


def _corr(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    from scipy import stats  # imported on use: it is 1 s of a command's start-up
    if a.size < 2 or np.ptp(a) == 0 or np.ptp(b) == 0:
        return math.nan, math.nan
    return float(stats.pearsonr(a, b)[0]), float(stats.spearmanr(a, b)[0])


def weight_correlation(
    learned: Sequence[np.ndarray | Sequence[float]], true: Sequence[np.ndarray | Sequence[float]]
) -> WeightCorrelation:
    """Pearson and Spearman correlation of learned vs true weights, per agent and overall.

    Args:
        learned: per-agent learned weight vectors ``w_i[f]``.
        true: per-agent true weight vectors (same shapes).

    Raises:
        ValueError: if the agent counts or shapes differ.
    """
    if len(learned) != len(true):
        raise ValueError(f"learned: {len(learned)} agents, true: {len(true)} agents")
    ls = [np.asarray(w, dtype=np.float64) for w in learned]
    ts = [np.asarray(w, dtype=np.float64) for w in true]
    for i, (a, b) in enumerate(zip(ls, ts)):
        if a.shape != b.shape or a.ndim != 1:
            raise ValueError(f"learned[{i}]: shape {a.shape} does not match true {b.shape}")
    per = [_corr(a, b) for a, b in zip(ls, ts)]
    allp, alls = _corr(np.concatenate(ls), np.concatenate(ts))
    return WeightCorrelation(
        pearson=tuple(p for p, _ in per),
        spearman=tuple(s for _, s in per),
        pearson_all=allp,
        spearman_all=alls,
    )


def unit_weights(ws: Sequence[np.ndarray | Sequence[float]]) -> list[np.ndarray]:
    """Per-agent weights scaled to unit L2 norm (the paper's figures normalise so)."""
    out = [np.asarray(w, dtype=np.float64) for w in ws]
    return [w / n if (n := float(np.linalg.norm(w))) > 0 else w for w in out]


def weight_recovery(
    learned: Sequence[np.ndarray | Sequence[float]], true: Sequence[np.ndarray | Sequence[float]]
) -> dict[str, float]:
    """Recovery of true weights by learned ones (the synthetic experiment's metrics).

    ``pcc``/``scc``: Pearson/Spearman of the unit-normalised weights of all agents;
    ``pcc_raw``/``scc_raw``: of the raw weights; ``pcc_agent{i}``/``scc_agent{i}``: per agent.

    Raises:
        ValueError: if the agent counts or shapes differ.
    """
    corr = weight_correlation(learned, true)
    corr_n = weight_correlation(unit_weights(learned), unit_weights(true))
    row = {
        "pcc": corr_n.pearson_all,
        "scc": corr_n.spearman_all,
        "pcc_raw": corr.pearson_all,
        "scc_raw": corr.spearman_all,
    }
    for i, (p, s) in enumerate(zip(corr.pearson, corr.spearman)):
        row[f"pcc_agent{i}"] = p
        row[f"scc_agent{i}"] = s
    return row


def log_likelihood(
    hierarchy: Hierarchy, demos: Sequence[Demonstration], levels: Sequence[int]
) -> float:
    """Plain log-likelihood (eq. 1) of ``demos`` with agent ``i`` at level ``levels[i]``."""
    levels = tuple(int(k) for k in levels)
    if len(levels) != hierarchy.n_agents:
        raise ValueError(f"levels: expected {hierarchy.n_agents} entries, got {len(levels)}")
    total = 0.0
    for demo in demos:
        ll, _ = step_logliks(hierarchy, demo, sorted(set(levels)), gradients=False)
        order = sorted(set(levels))
        total += float(sum(ll[:, i, order.index(k)].sum() for i, k in enumerate(levels)))
    return total


def mean_step_loglik(total_loglik: float, demos: Sequence[Demonstration]) -> float:
    """A log-likelihood divided by the number of joint transitions (``nan`` if none)."""
    n = sum(d.n_steps for d in demos)
    return total_loglik / n if n else math.nan
