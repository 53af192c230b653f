"""Surrogate safety measures of a driver's interactions, with their confidence intervals.

:func:`ssm_summary` folds ``ssm_pairs.csv`` rows (one per interaction,
:data:`bridge.sim.engine.PAIR_COLUMNS`) into the figures of :data:`SSM_SUMMARY_COLUMNS`:

* ``ssm_interactions``: interactions;
* ``ttc_under_1_5``, ``ttc_under_3``: interactions whose minimum TTC (SUMO's SSM device, any
  conflict of a pair car during the control) is below 1.5 s and 3 s, their shares
  ``ttc_1_5_share``, ``ttc_3_share`` with exact (Clopper-Pearson) 95% intervals ``*_low`` ..
  ``*_high``;
* ``ttc_median``: the median of the interactions' minimum TTC [s] (``inf`` counts: no
  closing encounter under the device's threshold), with the distribution-free
  order-statistic 95% interval ``ttc_median_low`` .. ``ttc_median_high``;
* ``merge_pet_n``, ``merge_pet_median`` [s] and its order-statistic interval: the PET at the
  merge point of the interactions whose merger crossed into the target lane
  (:func:`bridge.sim.engine.merge_pet`);
* ``device_pet_n``: interactions with a PET of the device (junction conflict areas only).

An interval is NaN where too few values give one (fewer than 6 for a median).
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from typing import Any

__all__ = ["SSM_SUMMARY_COLUMNS", "median_interval", "share_interval", "ssm_summary"]

CONFIDENCE = 0.95
SSM_SUMMARY_COLUMNS: tuple[str, ...] = (
    "ssm_interactions", "ttc_under_1_5", "ttc_1_5_share", "ttc_1_5_low", "ttc_1_5_high",
    "ttc_under_3", "ttc_3_share", "ttc_3_low", "ttc_3_high", "ttc_median", "ttc_median_low",
    "ttc_median_high", "merge_pet_n", "merge_pet_median", "merge_pet_low", "merge_pet_high",
    "device_pet_n",
)  # fmt: skip


def share_interval(k: int, n: int, confidence: float = CONFIDENCE) -> tuple[float, float, float]:
    """``(k / n, low, high)``: a share with its exact (Clopper-Pearson) interval (NaN if n = 0)."""
    from scipy import stats  # imported on use: it is 1 s of a command's start-up
    if n == 0:
        return math.nan, math.nan, math.nan
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=confidence, method="exact")
    return k / n, float(ci.low), float(ci.high)


def median_interval(
    values: Sequence[float], confidence: float = CONFIDENCE
) -> tuple[float, float, float]:
    """``(median, low, high)`` with the distribution-free order-statistic interval.

    The interval is ``[x_(l), x_(n + 1 - l)]`` of the sorted values with the largest rank
    ``l`` such that ``P(Binomial(n, 1/2) < l) <= (1 - confidence) / 2``: it covers the median
    with at least ``confidence`` for any continuous distribution. Infinite values count as
    the largest. NaN where there are no values (median) or too few (interval).
    """
    from scipy import stats  # imported on use: it is 1 s of a command's start-up
    x = sorted(float(v) for v in values)
    n = len(x)
    if n == 0:
        return math.nan, math.nan, math.nan
    mid = x[n // 2] if n % 2 else (x[n // 2 - 1] + x[n // 2]) / 2
    alpha = (1.0 - confidence) / 2
    rank = int(stats.binom.ppf(alpha, n, 0.5))  # the smallest k with P(B <= k) >= alpha
    if rank < 1:
        return mid, math.nan, math.nan
    return mid, x[rank - 1], x[n - rank]


def _float(row: Mapping[str, Any], key: str) -> float | None:
    text = row.get(key)
    if text is None or text == "":
        return None
    return float(text)


def ssm_summary(rows: Iterable[Mapping[str, Any]]) -> dict[str, Any]:
    """The :data:`SSM_SUMMARY_COLUMNS` of one driver's ``ssm_pairs.csv`` rows (module doc).

    Raises:
        ValueError: a row without a ``ttc_min`` (the row's interaction is named).
    """
    ttc: list[float] = []
    pet: list[float] = []
    device_pet = 0
    for row in rows:
        t = _float(row, "ttc_min")
        if t is None:
            raise ValueError(f"interaction {row.get('interaction_id')!r}: no ttc_min")
        ttc.append(t)
        p = _float(row, "merge_pet")
        if p is not None:
            pet.append(p)
        device_pet += _float(row, "pet_min") is not None
    n = len(ttc)
    k15, k3 = sum(t < 1.5 for t in ttc), sum(t < 3.0 for t in ttc)
    s15, s3 = share_interval(k15, n), share_interval(k3, n)
    med, pm = median_interval(ttc), median_interval(pet)
    values = (n, k15, *s15, k3, *s3, *med, len(pet), *pm, device_pet)
    return dict(zip(SSM_SUMMARY_COLUMNS, values, strict=True))
