from __future__ import annotations

import csv
import math
from pathlib import Path

import numpy as np
import pytest

import sumo_scenarios
from sumo_scenarios.lanelet2sumo import build_network
from sumo_scenarios.lanelet_map import load_lanelets
from sumo_scenarios.runcheck import run_scenario
from tests.sumo_scenarios.conftest import REAL_MAP, needs_shared

TRACK_COLUMNS = ["track_id", "frame_id", "timestamp_ms", "agent_type", "x", "y", "vx", "vy",
                 "psi_rad", "length", "width"]


@pytest.mark.slow
def test_600s_headless_run_of_shipped_scenario() -> None:
    import libsumo

    st = run_scenario(libsumo, sumo_scenarios.get(), seed=1, end_s=600.0)
    print(st.summary())
    assert st.teleports == 0
    assert st.collisions == 0
    # both carriageways: vehicles leave eastbound (both entry streams) and westbound (both)
    for stream in ("east_end", "east_main", "west_main", "west_ramp"):
        assert st.arrived.get(stream, 0) > 50, stream
    assert st.inserted > 700  # ~5000 veh/h over 600 s
    assert st.merges >= 45  # merges from the ending lane into the target lane
    assert 5.0 < st.mean_speed < 25.0


def _write_tracks(path: Path, centerlines: dict[int, np.ndarray]) -> Path:
    """Dataset-format track rows (one track per lanelet) along the given centre lines."""
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(TRACK_COLUMNS)
        for tid, (_, line) in enumerate(sorted(centerlines.items()), start=1):
            seg = np.hypot(*np.diff(line, axis=0).T)
            cum = np.concatenate([[0.0], np.cumsum(seg)])
            for k, frac in enumerate(np.linspace(0.15, 0.85, 5)):
                t = frac * cum[-1]
                x, y = np.interp(t, cum, line[:, 0]), np.interp(t, cum, line[:, 1])
                j = min(int(np.searchsorted(cum, t, side="right")) - 1, len(seg) - 1)
                d = line[j + 1] - line[j]
                psi = math.atan2(d[1], d[0])
                w.writerow([tid, k + 1, (k + 1) * 100, "car", f"{x:.3f}", f"{y:.3f}",
                            f"{5 * math.cos(psi):.3f}", f"{5 * math.sin(psi):.3f}",
                            f"{psi:.4f}", "4.6", "1.8"])
    return path


def _check_tracks_on_lanes(net_path: Path, map_path: Path, tmp_path: Path) -> int:
    import sumolib

    lanelets = {g.id: g for g in load_lanelets(map_path)}
    tracks = _write_tracks(tmp_path / "vehicle_tracks_000.csv",
                           {lid: g.centerline_l2 for lid, g in lanelets.items()})
    net = sumolib.net.readNet(str(net_path))
    expected = {int(lane.getParam("lanelet")): lane.getID()
                for e in net.getEdges() for lane in e.getLanes()}
    ids = sorted(lanelets)
    n = 0
    with open(tracks) as fh:
        for row in csv.DictReader(fh):
            x, y = float(row["x"]), float(row["y"])
            lanes = net.getNeighboringLanes(x, y, 3.0, includeJunctions=False)
            assert lanes, row
            lane, dist = min(lanes, key=lambda ld: ld[1])
            want = expected[ids[int(row["track_id"]) - 1]]
            assert lane.getID() == want, (row, lane.getID(), want)
            assert dist <= lane.getWidth() / 2
            # heading of the row matches the lane direction (same driving direction)
            (ax, ay), (bx, by) = lane.getShape()[0], lane.getShape()[-1]
            assert (bx - ax) * float(row["vx"]) + (by - ay) * float(row["vy"]) > 0
            n += 1
    return n


def test_synthetic_tracks_map_to_expected_lanes(lane_drop_map: Path, tmp_path: Path) -> None:
    res = build_network(lane_drop_map, tmp_path, name="drop")
    assert _check_tracks_on_lanes(res.net, lane_drop_map, tmp_path) == 3 * 5


@needs_shared
def test_dataset_frame_tracks_map_to_expected_lanes(tmp_path: Path) -> None:
    assert _check_tracks_on_lanes(sumo_scenarios.get().net, REAL_MAP, tmp_path) == 49 * 5
