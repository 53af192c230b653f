"""Weights of a merge game that the learners hold fixed, and those weight recovery compares.

Why the crash weight is fixed or left out is described in :mod:`qlk.games.merge`.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from qlk.games.merge_config import AGENT_NAMES, CRASH_FEATURE, FEATURE_NAMES, MergeConfig

__all__ = ["fixed_weights", "recovery_weights"]


def fixed_weights(config: MergeConfig) -> dict[int, float]:
    """Flat weight index -> value of the weights the learners hold fixed.

    Indices in ``Game.join_weights`` order (car 1's features, then car 2's): both crash
    weights when :attr:`MergeConfig.crash_weight` is set, else none.
    """
    if not config.crash_feature or config.crash_weight is None:
        return {}
    n_f = len(config.feature_names)
    crash = config.feature_names.index(CRASH_FEATURE)
    return {car * n_f + crash: config.crash_weight for car in range(len(AGENT_NAMES))}


def recovery_weights(
    weights: Sequence[Sequence[float] | np.ndarray],
    names: Sequence[Sequence[str]] | None = None,
) -> list[np.ndarray]:
    """Each car's weights over the original :data:`FEATURE_NAMES` only, for weight recovery.

    The crash price is left out of PCC/SCC and of the per-car normalisation: crash-free
    demonstrations do not identify it (:mod:`qlk.games.merge`), and its size would dominate
    the norm.

    Args:
        weights: per-car weight vectors (3 weights, or 4 with the crash feature).
        names: per-car feature names (default: :data:`FEATURE_NAMES`, then ``"crash"`` for
            a fourth weight).

    Raises:
        ValueError: if a car lacks one of :data:`FEATURE_NAMES` or has an unknown feature.
    """
    known = (*FEATURE_NAMES, CRASH_FEATURE)
    out = []
    for i, w in enumerate(weights):
        arr = np.asarray(w, dtype=np.float64).reshape(-1)
        nm = tuple(names[i]) if names else known[: arr.size]
        if len(nm) != arr.size or not set(nm) <= set(known) or not set(FEATURE_NAMES) <= set(nm):
            raise ValueError(f"weights[{i}]: expected the features {FEATURE_NAMES} "
                             f"(and optionally {CRASH_FEATURE!r}), got {nm}")  # fmt: skip
        out.append(np.array([arr[nm.index(f)] for f in FEATURE_NAMES]))
    return out
