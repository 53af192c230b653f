from __future__ import annotations

import gzip
from pathlib import Path

import numpy as np
import pytest

from bridge.data.tracks import (
    CASE_COLUMNS,
    RAW_COLUMNS,
    TRACK_FRAME_COLUMNS,
    TrackReport,
    find_track_files,
    read_track_file,
    read_tracks,
)

HEADER = ",".join(RAW_COLUMNS)


def _rows(
    track: int = 1, n: int = 5, x0: float = 1000.0, v: float = 10.0, t0: int = 1
) -> list[str]:
    """A car driving east at v m/s, 10 Hz."""
    out = []
    for k in range(n):
        f = t0 + k
        out.append(f"{track},{f},{100 * f},car,{x0 + v * 0.1 * k:.3f},940.000,{v},0.0,0.0,4.5,1.8")
    return out


def _write(path: Path, header: str, rows: list[str]) -> Path:
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


@pytest.fixture
def good(tmp_path: Path) -> Path:
    return _write(tmp_path / "vehicle_tracks_000.csv", HEADER, _rows(1) + _rows(2, x0=1020.0))


def test_reads_raw_layout(good: Path) -> None:
    df = read_track_file(good)
    assert list(df.columns) == list(TRACK_FRAME_COLUMNS)
    assert len(df) == 10
    assert set(df["track_id"]) == {"1", "2"}
    assert (df["case_id"] == -1).all()
    assert df["is_vehicle"].all()
    assert df["line"].tolist()[:5] == [2, 3, 4, 5, 6]
    np.testing.assert_allclose(df["x"].to_numpy()[:5], 1000.0 + np.arange(5))


def test_reads_case_layout_with_float_case_ids_and_persons(tmp_path: Path) -> None:
    rows = [f"1.0,{r}" for r in _rows(1)] + [f"2.0,{r}" for r in _rows(1, x0=1050.0)]
    rows.append("2.0,P1,1,100,pedestrian/bicycle,1010.0,945.0,1.0,0.0,,,")
    rows.append("2.0,P1,2,200,pedestrian/bicycle,1010.1,945.0,1.0,0.0,,,")
    f = _write(tmp_path / "train.csv", ",".join(CASE_COLUMNS), rows)
    df = read_track_file(f)
    assert sorted(set(df["case_id"])) == [1, 2]
    persons = df[~df["is_vehicle"]]
    assert len(persons) == 2 and set(persons["track_id"]) == {"P1"}
    assert persons["length"].isna().all()
    # the same track id in two cases is two agents
    _, report = read_tracks(f)
    assert report.agents == 3
    assert report.vulnerable_rows == 2 and report.vehicle_rows == 10


def test_reads_person_file_layout(tmp_path: Path) -> None:
    header = "track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy"
    f = _write(
        tmp_path / "pedestrian_tracks_000.csv", header, ["P3,1,100,pedestrian/bicycle,1,2,0,0"]
    )
    df = read_track_file(f)
    assert df["track_id"].tolist() == ["P3"] and not df["is_vehicle"].any()
    g = _write(tmp_path / "bad_person.csv", header, ["3,1,100,car,1,2,0,0"])
    with pytest.raises(ValueError, match=r"bad_person.csv: line 2: vehicle row in a person"):
        read_track_file(g)


def test_gzip(tmp_path: Path, good: Path) -> None:
    gz = tmp_path / "t.csv.gz"
    gz.write_bytes(gzip.compress(good.read_bytes()))
    assert len(read_track_file(gz)) == 10


@pytest.mark.parametrize(
    ("header", "match"),
    [
        (HEADER.replace(",width", ""), r"line 1: missing column\(s\) width"),
        (HEADER + ",speed", r"line 1: extra column\(s\) speed"),
        (HEADER.replace("vx", "v_x"), r"missing column\(s\) vx; extra column\(s\) v_x"),
    ],
)
def test_bad_columns(tmp_path: Path, header: str, match: str) -> None:
    n = len(header.split(","))
    row = ",".join(["1"] * n)
    f = _write(tmp_path / "cols.csv", header, [row])
    with pytest.raises(ValueError, match=match):
        read_track_file(f)


def _bad(tmp_path: Path, edit: int, new: str) -> Path:
    rows = _rows(1, n=6)
    rows[edit] = new
    return _write(tmp_path / "bad.csv", HEADER, rows)


@pytest.mark.parametrize(
    ("edit", "row", "match"),
    [
        (
            2,
            "1,3,300,car,abc,940,10,0,0,4.5,1.8",
            r"bad.csv: line 4: non-numeric value in column x",
        ),
        (3, "1,4,400,car,1003,940,,0,0,4.5,1.8", r"line 5: missing value \(NaN\) in column vx"),
        (3, "1,4,400,car,1003,NaN,10,0,0,4.5,1.8", r"line 5: missing value \(NaN\) in column y"),
        (1, "1,2,200,car,1001,940,inf,0,0,4.5,1.8", r"line 3: non-finite value in column vx"),
        (
            1,
            "1,2.5,200,car,1001,940,10,0,0,4.5,1.8",
            r"line 3: non-integer value in column frame_id",
        ),
        (1, "x1,2,200,car,1001,940,10,0,0,4.5,1.8", r"line 3: non-numeric .* track_id"),
        (2, "1,3,350,car,1002,940,10,0,0,4.5,1.8", r"line 4: timestamp_ms not on the 100 ms grid"),
        (2, "1,3,400,car,1002,940,10,0,0,4.5,1.8", r"line 4: timestamp_ms step 200 ms"),
        (2, "1,2,200,car,1001,940,10,0,0,4.5,1.8", r"line 4: duplicate \(track_id 1, frame_id 2\)"),
        (4, "1,5,500,car,1004,940,95,0,0,4.5,1.8", r"line 6: physically impossible speed"),
        (
            4,
            "1,5,500,car,1054,940,10,0,0,4.5,1.8",
            r"line 6: physically impossible jump of 51.00 m",
        ),
        (0, "1,1,100,spaceship,1000,940,10,0,0,4.5,1.8", r"line 2: unknown agent_type 'spaceship'"),
        (0, "1,1,100,car,1000,940,10,0,0,-1,1.8", r"line 2: implausible vehicle length"),
        (0, "1,1,100,car,1000,940,10,0,0,4.5,", r"line 2: missing value \(NaN\) in column width"),
        (2, "", r"line 4: missing value"),
    ],
)
def test_bad_rows(tmp_path: Path, edit: int, row: str, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        read_track_file(_bad(tmp_path, edit, row))


def test_malformed_and_empty(tmp_path: Path) -> None:
    f = _bad(tmp_path, 2, "1,3,300,car,1002,940,10,0,0,4.5,1.8,7,8")
    with pytest.raises(ValueError, match=r"bad.csv: malformed CSV"):
        read_track_file(f)
    e = tmp_path / "empty.csv"
    e.write_text("")
    with pytest.raises(ValueError, match=r"empty.csv: line 1: empty file"):
        read_track_file(e)


def test_many_problems_are_capped(tmp_path: Path) -> None:
    rows = [r.replace(",car,", ",boat,") for r in _rows(1, n=30)]
    f = _write(tmp_path / "boats.csv", HEADER, rows)
    with pytest.raises(ValueError, match=r"30 problem\(s\) found[\s\S]*and 20 more"):
        read_track_file(f)


def test_batch_skips_bad_files_and_reports(tmp_path: Path) -> None:
    d = tmp_path / "tracks"
    d.mkdir()
    _write(d / "a.csv", HEADER, _rows(1) + _rows(2, x0=1020.0))
    _write(d / "b.csv", HEADER, _rows(7, n=3))
    _write(d / "c.csv", HEADER, ["1,1,100,car,abc,940,10,0,0,4.5,1.8"])
    (d / "notes.txt").write_text("not a track file")
    tracks, report = read_tracks(d)
    assert isinstance(report, TrackReport)
    assert [Path(p).name for p in report.files_used] == ["a.csv", "b.csv"]
    assert len(report.files_skipped) == 1
    assert report.files_skipped[0].path.endswith("c.csv")
    assert "line 2: non-numeric value in column x" in report.files_skipped[0].error
    assert report.rows_used == 13 == len(tracks)
    assert report.agents == 3
    text = report.summary()
    assert "used 13 rows" in text and "from 2 file(s); skipped 1 file(s)" in text
    # glob and list forms
    _, r2 = read_tracks(str(d / "[ab].csv"))
    assert r2.rows_used == 13 and not r2.files_skipped
    _, r3 = read_tracks([d / "a.csv", d / "b.csv"])
    assert r3.rows_used == 13


def test_batch_of_only_bad_files(tmp_path: Path) -> None:
    _write(tmp_path / "c.csv", HEADER, ["1,1,100,car,abc,940,10,0,0,4.5,1.8"])
    tracks, report = read_tracks(tmp_path)
    assert len(tracks) == 0 and report.rows_used == 0 and len(report.files_skipped) == 1


def test_nothing_found(tmp_path: Path) -> None:
    with pytest.raises(FileNotFoundError, match="no \\*.csv"):
        find_track_files(tmp_path)
    with pytest.raises(FileNotFoundError, match="no file matches"):
        read_tracks(tmp_path / "nope*.csv")


def test_report_validation() -> None:
    with pytest.raises(ValueError, match="rows_used"):
        TrackReport((), (), rows_used=3, vehicle_rows=1, vulnerable_rows=1, agents=1)
