from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest

from bridge.cli.main import main
from bridge.data.record import VehicleSampler, samples_to_tracks
from bridge.sim.drivers import controlled_pairs_table
from bridge.sim.drivers._driven_recording import CONTROLLED_PAIR_COLUMNS, RecordingConnection
from tests.bridge.data.test_record import FakeConn


def test_recording_connection_samples_after_each_step() -> None:
    conn = FakeConn(0.5)
    sampler = VehicleSampler(conn, start=1.0)
    proxy = RecordingConnection(conn, sampler, record_from=1.0)
    assert proxy.step_length() == 0.5  # delegated
    while proxy.time() < 3.0:
        proxy.step()
    s = sampler.frame()
    assert sorted(set(s["time"])) == [0.0, 0.5, 1.0, 1.5, 2.0]  # from t = 1 s on, shifted
    assert set(s[s["time"] == 0.0]["vehicle"]) == {"a", "b"}
    assert s.attrs["collisions"] == 0


def test_controlled_pairs_get_the_recordings_track_ids() -> None:
    conn = FakeConn(0.5)
    sampler = VehicleSampler(conn, start=0.0)
    proxy = RecordingConnection(conn, sampler, record_from=0.0)
    sampler.sample()
    for _ in range(6):
        proxy.step()
    samples = sampler.frame()
    tracks = samples_to_tracks(samples)
    pairs = [
        {
            "interaction_id": "live00000", "merger_id": "a", "target_id": "b",
            "level_merger": 2, "level_target": 1, "start_time": 61.5, "n_steps": 7,
            "end_reason": "merged", "merger_decision": "merge_behind",
            "target_decision": "not_yield", "collision": 0,
        },
        {
            "interaction_id": "live00001", "merger_id": "gone", "target_id": "b",
            "level_merger": 2, "level_target": 1, "start_time": 10.0, "n_steps": 3,
            "end_reason": "merged", "merger_decision": "none", "target_decision": "none",
            "collision": 0,
        },
    ]  # fmt: skip
    table = controlled_pairs_table(samples, pairs, warmup=60.0)
    assert list(table.columns) == list(CONTROLLED_PAIR_COLUMNS)
    # 'b' is seen first (track 1), 'a' from t = 1 s (track 2) -- as in samples_to_tracks
    assert table.loc[0, "merger_track_id"] == 2 and table.loc[0, "target_track_id"] == 1
    assert set(tracks[tracks["agent_type"] == "truck"]["track_id"]) == {2}
    assert table.loc[0, "start_time"] == 1.5
    assert table.loc[1, "merger_track_id"] == -1
    assert isinstance(table, pd.DataFrame)


def test_record_driver_options_are_checked(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    argv = ["record", "--duration", "5", "--seed", "0", "--out", str(tmp_path)]
    assert main([*argv, "--drivers", str(tmp_path / "none.json"), "--driver-levels", "1"]) == 1
    assert "--driver-levels" in capsys.readouterr().err
