"""The shipped SUMO recording (in the repository, no /work/shared needed)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from bridge.data import SHIPPED_RECORDING
from bridge.data.extract import extract_interactions
from bridge.data.tracks import read_tracks
from qlk.demonstration import validate_demonstration
from qlk.games.merge import make_merge_game
from sumo_scenarios.registry import get

TRACKS = SHIPPED_RECORDING / "vehicle_tracks_000.csv.gz"


@pytest.fixture(scope="module")
def extraction():  # type: ignore[no-untyped-def]
    tracks, report = read_tracks(SHIPPED_RECORDING)
    mg = make_merge_game()
    inters, rep = extract_interactions(
        tracks,
        get("dr_chn_merging_zs").merge_zone(),
        merge_game=mg,
        rng=np.random.default_rng(0),
    )
    return report, inters, rep, mg


def test_shipped_files_are_small_and_valid(extraction) -> None:  # type: ignore[no-untyped-def]
    report = extraction[0]
    assert TRACKS.stat().st_size < 400_000
    assert report.files_used == (str(TRACKS),) and not report.files_skipped
    meta = json.loads((SHIPPED_RECORDING / "recording.json").read_text())
    assert meta["rows"] == report.rows_used and meta["step_length_s"] == 0.5
    assert meta["command"].startswith("qlk-sumo record --scenario dr_chn_merging_zs")


def test_shipped_recording_yields_45_pairs(extraction) -> None:  # type: ignore[no-untyped-def]
    _, inters, rep, mg = extraction
    assert rep.interactions >= 45
    assert rep.splits["train"] == 30 and rep.splits["test"] == 15
    assert set(rep.decisions) == {"merge-ahead", "merge-behind"}
    for split in ("train", "test"):  # both classes in both splits (split seed 0)
        labels = {i.pair.merger_decision for i in inters if i.split == split}
        assert labels == {"merge-ahead", "merge-behind"}
    assert rep.exact_share >= 0.90
    assert rep.snap_error_mean < 0.5
    assert max(rep.snap_error_cells) < 0.5
    for it in inters:
        validate_demonstration(mg.game, it.demonstration)
        assert it.pair.merger != it.pair.target
