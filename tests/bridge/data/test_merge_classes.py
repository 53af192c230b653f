"""Extraction of recorded merges on networks of every merge class (``merge_nets``).

SUMO traffic is recorded with the ``record`` machinery (:func:`record_samples`, written and
read back as INTERACTION track files) and extracted in each network's merge frame. Ground
truth is SUMO's own lane of every car at every step, logged beside the recording: the merger
starts on an ending lane, its partner on a target lane (or, having joined it at a junction,
still on a junction lane), the merger ends on the target lane (or a junction lane into it),
and the decision label says which car SUMO has in front when both are on the same lane at
the end.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.data.extract import extract_interactions
from bridge.data.record import record_samples, samples_to_tracks, track_ids, write_tracks
from bridge.data.tracks import read_tracks
from bridge.sim.engine import open_sumo
from qlk.games.merge import MergeConfig, make_merge_game
from sumo_scenarios import merge_zone
from tests.sumo_scenarios.merge_nets import LANE, ClassNet, build

CLASSES = ("lane_drop", "on_ramp", "on_ramp_accel", "zipper", "netgenerate", "ll_taper",
           "ll_zipper")
WARMUP, DURATION = 40.0, 200.0  # [s]


class _LaneLog:
    """A connection that also logs every car's SUMO lane and distance to its end every step."""

    def __init__(self, conn: Any) -> None:
        self._conn = conn
        self.lanes: dict[tuple[int, str], tuple[str, float]] = {}  # (time [ms], id) -> (lane,
        # distance [m] from the front bumper to the end of the lane)
        self.next_lane: dict[str, str] = {}  # junction lane -> the lane it leads into
        self._log()

    def __getattr__(self, name: str) -> Any:
        return getattr(self._conn, name)

    def step(self) -> None:
        self._conn.step()
        self._log()

    def _log(self) -> None:
        v = self._conn.vehicle
        t = int(round(self._conn.time() * 1000))
        for vid in v.getIDList():
            lane = v.getLaneID(vid)
            self.lanes[(t, vid)] = (lane, self._conn.lane.getLength(lane) - v.getLanePosition(vid))
            if lane.startswith(":") and lane not in self.next_lane:
                self.next_lane[lane] = self._conn.lane.getLinks(lane)[0][0]


def _record(c: ClassNet, out: Path) -> tuple[Path, _LaneLog, dict[int, str]]:
    with open_sumo(c.sumo_args(seed=4)) as conn:
        log = _LaneLog(conn)
        samples = record_samples(log, duration=DURATION, warmup=WARMUP)
    path = write_tracks(samples_to_tracks(samples), out / "vehicle_tracks_000.csv")
    ids = {tid: vid for vid, tid in track_ids(samples).items()}
    return path, log, ids


def _sumo_ahead(log: _LaneLog, a: tuple[str, float], b: tuple[str, float]) -> bool | None:
    """Whether the car at ``a = (lane, distance left)`` is in front of the one at ``b`` in
    SUMO, when their lanes tell (one lane; two junction lanes into one; a junction lane into
    the other's lane); ``None`` otherwise."""
    nxt = log.next_lane
    if a[0] == b[0] or (a[0] in nxt and nxt[a[0]] == nxt.get(b[0])):
        return a[1] < b[1]
    if nxt.get(a[0]) == b[0]:
        return False
    if nxt.get(b[0]) == a[0]:
        return True
    return None


@pytest.mark.parametrize("name", CLASSES)
def test_recorded_merges_are_extracted(name: str, tmp_path: Path) -> None:
    c = build(name, tmp_path / "net")
    path, log, ids = _record(c, tmp_path)
    lanes = log.lanes
    zone = merge_zone(c.net, merge_id=c.merge_id)
    tracks, _ = read_tracks(path)
    mg = make_merge_game(MergeConfig(lane_width=LANE))
    inters, report = extract_interactions(tracks, zone, merge_game=mg, n_train=1, n_test=1,
                                          rng=np.random.default_rng(0))
    assert report.mergers >= 5 and len(inters) >= 3, report.summary()
    assert report.exact_share > 0.9, report.summary()
    t0 = int(WARMUP * 1000)
    ending, target = set(zone.ending_lanes), set(zone.target_lanes)
    joined = {lane for lane, _ in lanes.values() if lane.startswith(":")}
    ordered = 0
    for it in inters:
        p = it.pair
        merger, partner = ids[int(p.merger)], ids[int(p.target)]
        assert lanes[(t0 + p.start_ms, merger)][0] in ending
        # a partner ahead may have joined already: in the junction it is still on an internal
        # lane (of either road) when its centre is in the target lane
        assert lanes[(t0 + p.start_ms, partner)][0] in target | joined
        m_end, t_end = lanes[(t0 + p.end_ms, merger)], lanes[(t0 + p.end_ms, partner)]
        assert m_end[0] in target or m_end[0].startswith(":"), (m_end, zone.target_lanes)
        ahead = _sumo_ahead(log, m_end, t_end)
        if ahead is not None:
            ordered += 1
            assert p.merger_ahead == ahead
            assert p.merger_decision == ("merge-ahead" if ahead else "merge-behind")
        # the first grid state: car 1 in the ending lane's cell, behind or at the lane end
        first = it.trajectory.iloc[0]
        assert first["s1"] <= 0.0 + 1e-9 and first["lat1"] < LANE / 2
    assert ordered >= 1
