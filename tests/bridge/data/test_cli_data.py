"""``qlk-sumo record`` and ``qlk-sumo extract`` end to end (SUMO from the venv)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bridge.cli.main import main
from bridge.data import SHIPPED_RECORDING, load_demonstrations, load_merge_config
from bridge.data.tracks import read_tracks
from qlk.games.merge import make_merge_game
from sumo_scenarios.registry import get

pytest.importorskip("libsumo")


def _record(out: Path, seed: int = 3) -> int:
    return main(
        ["record", "--scenario", "dr_chn_merging_zs", "--duration", "20", "--warmup", "10",
         "--seed", str(seed), "--out", str(out), "--region", "merge"]
    )  # fmt: skip


def test_record_is_readable_and_seeded(tmp_path: Path) -> None:
    assert _record(tmp_path / "a") == 0
    assert _record(tmp_path / "b") == 0
    a = (tmp_path / "a" / "vehicle_tracks_000.csv").read_bytes()
    assert a == (tmp_path / "b" / "vehicle_tracks_000.csv").read_bytes()
    tracks, report = read_tracks(tmp_path / "a")
    assert report.rows_used > 100 and not report.files_skipped
    assert (tracks["timestamp_ms"] % 100 == 0).all()
    assert tracks["frame_id"].max() == 200  # 20 s at 10 Hz
    meta = json.loads((tmp_path / "a" / "recording.json").read_text())
    assert meta["seed"] == 3 and meta["interpolated"] is True and meta["sumo_collisions"] == 0
    assert sorted(p.name for p in (tmp_path / "a").iterdir()) == [
        "recording.json",
        "vehicle_tracks_000.csv",
    ]


def test_record_bad_options(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["record", "--duration", "5", "--seed", "0", "--out", str(tmp_path),
                 "--step-length", "0.25"]) == 1  # fmt: skip
    assert "--step-length" in capsys.readouterr().err
    assert main(["record", "--duration", "5", "--seed", "0", "--out", str(tmp_path),
                 "--region", "1,2,3"]) == 1  # fmt: skip
    assert "region" in capsys.readouterr().err


def test_extract_cli_on_the_shipped_recording(tmp_path: Path) -> None:
    out = tmp_path / "demos"
    net = get("dr_chn_merging_zs").net
    assert main(["extract", "--tracks", str(SHIPPED_RECORDING), "--net", str(net),
                 "--out", str(out), "--seed", "0"]) == 0  # fmt: skip
    mg = make_merge_game(load_merge_config(out))
    train = load_demonstrations(out, split="train", game=mg.game)
    test = load_demonstrations(out, split="test", game=mg.game)
    assert len(train) == 30 and len(test) == 15
    meta = json.loads((out / "extract.json").read_text())
    assert meta["report"]["exact_share"] >= 0.9
    assert meta["provenance"]["command"].startswith("qlk-sumo extract --tracks")


def test_extract_cli_errors(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    net = get("dr_chn_merging_zs").net
    bad = tmp_path / "bad.csv"
    bad.write_text("track_id,frame_id\n1,2\n")
    assert main(["extract", "--tracks", str(bad), "--net", str(net), "--out",
                 str(tmp_path / "o")]) == 1  # fmt: skip
    err = capsys.readouterr()
    assert "skipped 1 file(s)" in err.out and "no usable track rows" in err.err
    assert main(["extract", "--tracks", str(tmp_path / "none*.csv"), "--net", str(net),
                 "--out", str(tmp_path / "o")]) == 1  # fmt: skip
    assert "no file matches" in capsys.readouterr().err
