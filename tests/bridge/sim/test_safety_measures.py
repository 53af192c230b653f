"""The surrogate safety measures' summary statistics (bridge.sim.scoring)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from scipy import stats

from bridge.sim.scoring import (
    SSM_SUMMARY_COLUMNS,
    median_interval,
    share_interval,
    ssm_summary,
)


def test_share_interval_is_clopper_pearson() -> None:
    share, low, high = share_interval(3, 40)
    assert share == pytest.approx(3 / 40)
    assert low == pytest.approx(stats.beta.ppf(0.025, 3, 38))
    assert high == pytest.approx(stats.beta.ppf(0.975, 4, 37))
    assert all(math.isnan(v) for v in share_interval(0, 0))


def test_median_interval_takes_the_binomial_order_statistics() -> None:
    # n = 20: ranks 6 and 15 (P(B <= 5) = 0.0207 <= 0.025 < P(B <= 6))
    assert median_interval(list(range(20, 0, -1))) == (10.5, 6.0, 15.0)
    assert median_interval([3.0, math.inf, math.inf])[0] == math.inf  # inf is the largest
    med, low, high = median_interval([1.0, 2.0, 3.0, 4.0, 5.0])
    assert med == 3.0 and math.isnan(low) and math.isnan(high)  # n = 5: no 95% interval


def test_median_interval_covers_the_median_at_least_95_percent() -> None:
    rng = np.random.default_rng(0)
    hits = 0
    for _ in range(400):
        _, low, high = median_interval(list(rng.exponential(size=30)))
        hits += low <= math.log(2) <= high
    assert hits / 400 >= 0.93  # nominal >= 0.95 (0.957 for n = 30)


def test_ssm_summary_counts_shares_and_medians() -> None:
    rows = [{"interaction_id": str(j), "ttc_min": t, "merge_pet": p, "pet_min": ""}
            for j, (t, p) in enumerate([("0.9", "0.2"), ("1.4", ""), ("2.5", "1.0"),
                                        ("inf", "3.0"), ("4.0", "inf")])]  # fmt: skip
    s = ssm_summary(rows)
    assert list(s) == list(SSM_SUMMARY_COLUMNS)
    assert (s["ssm_interactions"], s["ttc_under_1_5"], s["ttc_under_3"]) == (5, 2, 3)
    assert s["ttc_1_5_share"] == pytest.approx(0.4) and s["ttc_3_share"] == pytest.approx(0.6)
    assert s["ttc_median"] == 2.5 and s["merge_pet_n"] == 4
    assert s["merge_pet_median"] == pytest.approx(2.0) and s["device_pet_n"] == 0
    with pytest.raises(ValueError, match="interaction '7': no ttc_min"):
        ssm_summary([{"interaction_id": "7", "ttc_min": ""}])


def test_replay_ssm_table_per_algorithm(tmp_path: Path) -> None:
    from bridge.pipeline.analysis import ssm_table

    path = tmp_path / "ssm_pairs.csv"
    path.write_text("model,interaction_id,ttc_min,merge_pet,pet_min\n"
                    "qlk,0,1.0,0.5,\nqlk,1,inf,,\nlf,0,2.0,1.5,\n")
    table = ssm_table(path)
    assert table is not None and list(table["algorithm"]) == ["qlk", "lf"]
    assert list(table["ssm_interactions"]) == [2, 1] and list(table["ttc_under_1_5"]) == [1, 0]
    assert ssm_table(tmp_path / "missing.csv") is None
