"""A live run that takes over pairs at several merges of one network at once."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from bridge.cli.main import main

MODEL = "results/paper/stages/learn/models/qlk.json"
EAST, WEST = "e30028_30023_30029_0", "e30036_30031_30015_30012_0"  # the shipped road's merges


def _rows(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def test_live_run_controls_pairs_at_both_merges_of_the_shipped_road(tmp_path: Path) -> None:
    out = tmp_path / "run"
    argv = ["simulate", "--model", MODEL, "--mode", "live", "--merge", f"{EAST},{WEST}",
            "--duration", "600", "--seed", "1", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    inter = _rows(out / "interactions.csv")
    by_merge = {k: [r for r in inter if r["interaction_id"].startswith(f"m{k}-")] for k in (0, 1)}
    assert by_merge[0] and by_merge[1]  # pairs taken over at both merges in the one run
    assert len(by_merge[0]) + len(by_merge[1]) == len(inter)
    cars = [r[c] for r in inter for c in ("merger_id", "target_id")]
    assert len(cars) == len(set(cars))  # no car is taken over twice (or at both merges)
    # the westbound pairs are the westbound road's cars, the eastbound ones the eastbound's
    assert all(not r["merger_id"].startswith("east") for r in by_merge[1])
    assert all(r["merger_id"].startswith("east") for r in by_merge[0])


def test_several_merges_need_live_mode(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["simulate", "--model", MODEL, "--interactions", "results/paper/stages/extract",
            "--merge", f"{EAST},{WEST}", "--out", str(tmp_path / "r")]  # fmt: skip
    assert main(argv) != 0
    err = capsys.readouterr().err
    assert "--merge" in err and "live" in err and "Traceback" not in err
