"""The live experiment's per-driver summary (bridge.pipeline.live_summary)."""

from __future__ import annotations

import csv
import io
import math
import subprocess
import sys
from pathlib import Path

import pytest
from scipy import stats

from bridge.pipeline.live_summary import SUMMARY_COLUMNS, format_summary, summarise_live

REPO = Path(__file__).resolve().parents[3]


def _row(alg: str, inter: int, pair: int, bg: int, braking: int = 0) -> dict[str, str]:
    return {"algorithm": alg, "seed": "0", "interactions": str(inter),
            "pair_collisions": str(pair), "background_collisions": str(bg),
            "background_emergency_braking": str(braking)}  # fmt: skip


def test_sums_rates_and_the_test_against_sumo_s_own_drivers() -> None:
    rows = [_row("qlk", 10, 1, 2, 5), _row("sumo", 20, 0, 0, 1), _row("qlk", 10, 0, 0, 3)]
    q, s = summarise_live(rows)
    assert (q["algorithm"], s["algorithm"]) == ("qlk", "sumo")  # first appearance
    assert (q["runs"], q["interactions"], q["pair_collisions"]) == (2, 20, 1)
    assert q["background_collisions"] == 2 and q["runs_with_background_collision"] == 1
    assert (q["background_emergency_braking"], s["background_emergency_braking"]) == (8, 1)
    assert q["pair_collision_rate"] == pytest.approx(0.05)
    # Clopper-Pearson from the beta quantiles, k = 1 of n = 20
    assert q["pair_rate_low"] == pytest.approx(stats.beta.ppf(0.025, 1, 20))
    assert q["pair_rate_high"] == pytest.approx(stats.beta.ppf(0.975, 2, 19))
    # one collision in 40 interactions, 20 of them qlk's: P(it is qlk's) = 1/2
    assert q["pair_excess_p"] == pytest.approx(0.5)
    assert s["pair_excess_p"] == "" and s["pair_rate_low"] == 0.0


def test_without_a_sumo_baseline_there_is_no_test() -> None:
    (q,) = summarise_live([_row("lf", 5, 5, 0)])
    assert q["pair_excess_p"] == "" and q["pair_rate_high"] == 1.0


def test_a_driver_that_collides_far_more_often_than_sumo_s_is_told_apart() -> None:
    q, _ = summarise_live([_row("lf", 1000, 30, 0), _row("sumo", 1000, 0, 0)])
    assert q["pair_excess_p"] < 1e-6


@pytest.mark.parametrize(("row", "match"), [
    ({"interactions": "3", "pair_collisions": "x", "background_collisions": "0"},
     "f.csv: line 2: pair_collisions: expected a count"),
    ({"interactions": "3", "pair_collisions": "4", "background_collisions": "0",
      "background_emergency_braking": "0"},
     "line 2: pair_collisions 4 > interactions 3"),
    ({"interactions": "3", "pair_collisions": "1"}, "line 2: no column 'background_collisions'"),
    ({"interactions": "-3", "pair_collisions": "0", "background_collisions": "0"},
     "line 2: interactions: expected a count >= 0"),
    ({"algorithm": "", "interactions": "3"}, "line 2: no algorithm"),
])
def test_bad_rows_are_named(row: dict[str, str], match: str) -> None:
    row = {"algorithm": "qlk", **row}
    with pytest.raises(ValueError, match=match):
        summarise_live([row], source="f.csv")


def test_the_csv_has_the_documented_columns_and_is_deterministic() -> None:
    rows = [_row("pr2", 7, 0, 1), _row("sumo", 9, 0, 0)]
    text = format_summary(summarise_live(rows))
    assert text == format_summary(summarise_live(rows))
    parsed = list(csv.DictReader(io.StringIO(text)))
    assert list(parsed[0]) == list(SUMMARY_COLUMNS)
    assert parsed[0]["pair_excess_p"] == "1" and parsed[1]["pair_excess_p"] == ""


def test_the_example_names_a_bad_file_and_line(tmp_path: Path) -> None:
    good = tmp_path / "a.csv"
    head = "algorithm,interactions,pair_collisions,background_collisions,"
    head += "background_emergency_braking\n"
    good.write_text(head + "sumo,4,0,0,0\nqlk,4,1,0,2\n")
    bad = tmp_path / "b.csv"
    bad.write_text(head + "qlk,4,0,0,0\nqlk,2,3,0,0\n")
    script = str(REPO / "examples" / "summarise_live.py")
    ok = subprocess.run([sys.executable, script, str(good)], capture_output=True, text=True)
    assert ok.returncode == 0 and ok.stdout.splitlines()[1].startswith("sumo,1,4,0,")
    fail = subprocess.run([sys.executable, script, str(good), str(bad)], capture_output=True,
                          text=True)  # fmt: skip
    assert fail.returncode == 2 and fail.stdout == ""
    assert fail.stderr.strip() == f"{bad}: line 3: pair_collisions 3 > interactions 2"


def _ssm(alg: str, ttc: list[float]) -> list[dict[str, str]]:
    return [{"model": alg, "interaction_id": str(j), "ttc_min": repr(t), "merge_pet": "1.0",
             "pet_min": ""} for j, t in enumerate(ttc)]  # fmt: skip


def test_surrogate_safety_measures_beside_sumo_s_own_drivers() -> None:
    rows = [_row("qlk", 4, 0, 0), _row("sumo", 4, 0, 0)]
    ssm = _ssm("qlk", [0.5, 1.0, 2.0, 5.0]) + _ssm("sumo", [4.0, 5.0, math.inf, math.inf])
    q, s = summarise_live(rows, ssm=ssm)
    assert (q["ttc_under_1_5"], q["ttc_under_3"], s["ttc_under_3"]) == (2, 3, 0)
    assert q["ttc_3_share"] == pytest.approx(0.75) and s["ttc_median"] == math.inf
    # 3 of the 3 interactions under 3 s are qlk's, 4 of the 8 are: P = C(4,3) C(4,0) / C(8,3)
    assert q["ttc_3_excess_p"] == pytest.approx(4 / 56)
    assert s["ttc_3_excess_p"] == ""
    (bare,) = summarise_live([_row("lf", 1, 0, 0)])
    assert bare["ttc_3_share"] == "" and bare["ttc_3_excess_p"] == ""
