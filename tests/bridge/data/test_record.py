from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.data.record import (
    SAMPLE_COLUMNS,
    Region,
    agent_type_of,
    record_samples,
    samples_to_tracks,
    write_tracks,
)
from bridge.data.tracks import RAW_COLUMNS, read_track_file


class _Vehicles:
    """Two cars: 'b' drives east from x=1000 at 10 m/s; 'a' appears at t=1 s heading north-east."""

    def __init__(self, clock: _Clock) -> None:
        self.clock = clock

    def getIDList(self) -> tuple[str, ...]:  # noqa: N802
        return ("b", "a") if self.clock.t >= 1.0 - 1e-9 else ("b",)

    def getPosition(self, vid: str) -> tuple[float, float]:  # noqa: N802
        t = self.clock.t
        if vid == "b":
            return (1000.0 + 10.0 * t, 940.0)
        d = 5.0 * (t - 1.0) / np.sqrt(2)
        return (1010.0 + d, 950.0 + d)

    def getAngle(self, vid: str) -> float:  # noqa: N802
        return 90.0 if vid == "b" else 45.0

    def getSpeed(self, vid: str) -> float:  # noqa: N802
        return 10.0 if vid == "b" else 5.0

    def getLength(self, vid: str) -> float:  # noqa: N802
        return 5.0 if vid == "b" else 12.0

    def getWidth(self, vid: str) -> float:  # noqa: N802
        return 1.8 if vid == "b" else 2.5

    def getVehicleClass(self, vid: str) -> str:  # noqa: N802
        return "passenger" if vid == "b" else "truck"


class _Clock:
    def __init__(self) -> None:
        self.t = 0.0


class FakeConn:
    def __init__(self, dt: float) -> None:
        self.dt = dt
        self.clock = _Clock()
        self.vehicle = _Vehicles(self.clock)

    def step_length(self) -> float:
        return self.dt

    def time(self) -> float:
        return self.clock.t

    def step(self) -> float:
        self.clock.t = round(self.clock.t + self.dt, 9)
        return self.clock.t


def test_record_samples_warmup_and_duration() -> None:
    s = record_samples(FakeConn(0.5), duration=2.0, warmup=0.5)
    assert list(s.columns) == list(SAMPLE_COLUMNS)
    # states at t = 0, 0.5, ..., 2.0 after a 0.5 s warm-up (absolute 0.5 .. 2.5)
    assert sorted(set(s["time"])) == [0.0, 0.5, 1.0, 1.5, 2.0]
    b = s[s["vehicle"] == "b"]
    np.testing.assert_allclose(b["x_front"], 1005.0 + 10.0 * b["time"])
    assert set(s[s["vehicle"] == "a"]["time"]) == {0.5, 1.0, 1.5, 2.0}


def test_record_rejects_bad_duration() -> None:
    with pytest.raises(ValueError, match="duration"):
        record_samples(FakeConn(0.5), duration=0.0)
    with pytest.raises(ValueError, match="warmup"):
        record_samples(FakeConn(0.5), duration=1.0, warmup=-1.0)


@pytest.mark.parametrize("dt", [0.1, 0.5])
def test_tracks_are_centre_positions_at_10hz(dt: float) -> None:
    tracks = samples_to_tracks(record_samples(FakeConn(dt), duration=3.0))
    assert list(tracks.columns) == list(RAW_COLUMNS)
    b = tracks[tracks["track_id"] == 1]  # 'b' appears first
    assert b["frame_id"].tolist() == list(range(31))
    assert (b["timestamp_ms"] == 100 * b["frame_id"]).all()
    t = b["frame_id"].to_numpy() * 0.1
    # centre = front - length/2 along the heading (east)
    np.testing.assert_allclose(b["x"], 1000.0 + 10.0 * t - 2.5, atol=1e-9)
    np.testing.assert_allclose(b["psi_rad"], 0.0, atol=1e-12)
    np.testing.assert_allclose(b["vx"], 10.0)
    a = tracks[tracks["track_id"] == 2]
    assert a["agent_type"].iloc[0] == "truck" and a["frame_id"].iloc[0] == 10
    np.testing.assert_allclose(a["psi_rad"], np.pi / 4)
    ta = a["frame_id"].to_numpy() * 0.1
    d = 5.0 * (ta - 1.0) / np.sqrt(2) - 6.0 / np.sqrt(2)
    np.testing.assert_allclose(a["x"], 1010.0 + d, atol=1e-9)
    np.testing.assert_allclose(a["y"], 950.0 + d, atol=1e-9)
    np.testing.assert_allclose(np.hypot(a["vx"], a["vy"]), 5.0)


def test_region_filter_and_parse() -> None:
    tracks = samples_to_tracks(
        record_samples(FakeConn(0.5), duration=3.0), region=Region.parse("990,930,1020,945")
    )
    assert set(tracks["track_id"]) == {1}
    assert tracks["x"].max() <= 1020.0
    with pytest.raises(ValueError, match="region"):
        Region.parse("1,2,3")
    with pytest.raises(ValueError, match="x_min < x_max"):
        Region(5, 0, 1, 1)


def test_samples_off_grid_rejected() -> None:
    s = record_samples(FakeConn(0.5), duration=1.0)
    s.loc[0, "time"] = 0.05
    with pytest.raises(ValueError, match="100 ms grid"):
        samples_to_tracks(s)
    with pytest.raises(ValueError, match="missing column"):
        samples_to_tracks(s.drop(columns=["speed"]))


def test_write_is_readable_and_deterministic(tmp_path: Path) -> None:
    tracks = samples_to_tracks(record_samples(FakeConn(0.5), duration=3.0))
    p1 = write_tracks(tracks, tmp_path / "a" / "vehicle_tracks_000.csv.gz")
    p2 = write_tracks(tracks, tmp_path / "b" / "vehicle_tracks_000.csv.gz")
    assert p1.read_bytes() == p2.read_bytes()
    assert gzip.decompress(p1.read_bytes()).decode().splitlines()[0] == ",".join(RAW_COLUMNS)
    back = read_track_file(p1)
    assert len(back) == len(tracks)
    np.testing.assert_allclose(
        back["x"], tracks.sort_values(["track_id", "frame_id"])["x"], atol=5e-4
    )
    assert not list((tmp_path / "a").glob("*.tmp"))


def test_agent_types() -> None:
    assert agent_type_of("passenger") == "car"
    assert agent_type_of("bus") == "bus"
    assert agent_type_of("trailer") == "truck"
    assert agent_type_of("bicycle") == "pedestrian/bicycle"


def test_empty_samples() -> None:
    empty = pd.DataFrame({c: [] for c in SAMPLE_COLUMNS})
    assert samples_to_tracks(empty).empty
