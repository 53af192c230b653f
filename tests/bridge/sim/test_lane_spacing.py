"""A model learned at one merge drives at a merge with another lane spacing, on its grid."""

from __future__ import annotations

import csv
from pathlib import Path

import sumo_scenarios
from bridge.cli.main import main

MODEL = "results/known_levels/stages/learn/models/qlk.json"  # learned at the 4.0 m merge
WEST = "e30036_30031_30015_30012_0"  # the shipped road's westbound merge: lanes 2.8 m apart


def test_a_model_of_the_eastbound_merge_drives_the_westbound_one_on_the_grid(
    tmp_path: Path,
) -> None:
    spacing = sumo_scenarios.get().merge_zone(merge_id=WEST).lane_offset
    assert 2.5 < spacing < 3.2  # not the game's 4 m
    out = tmp_path / "run"
    argv = ["simulate", "--model", MODEL, "--mode", "live", "--merge", WEST, "--duration",
            "600", "--seed", "2", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    with (out / "steps.csv").open() as fh:
        steps = [r for r in csv.DictReader(fh) if r["controlled"] == "1"]
    judged = [r for r in steps if r["on_grid"] != ""]
    assert len(judged) >= 30  # pairs were taken over and stepped
    assert all(r["on_grid"] == "1" for r in judged), [r["off_grid"] for r in judged]
    mergers = [float(r["lat"]) for r in steps if r["role"] == "merger"]
    assert max(mergers) < spacing + 0.5  # to the target lane's centre, not the game's 4 m
