from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import sumo_scenarios
from sumo_scenarios import MergeZone, merge_zone
from sumo_scenarios.lanelet2sumo import JUNCTION_GAP, build_network
from tests.sumo_scenarios.conftest import W_LEFT, W_RIGHT, X0, X1, Y0


@pytest.fixture(scope="module")
def zone() -> MergeZone:
    return sumo_scenarios.get("dr_chn_merging_zs").merge_zone()


def test_get_paths() -> None:
    sc = sumo_scenarios.get("dr_chn_merging_zs")
    assert sc.net.is_file() and sc.net.name == "dr_chn_merging_zs.net.xml"
    assert sc.directory == sc.net.parent
    with pytest.raises(ValueError, match="unknown scenario"):
        sumo_scenarios.get("nope")


def test_shipped_merge_zone_is_the_eastbound_lane_drop(zone: MergeZone) -> None:
    import sumolib

    net = sumolib.net.readNet(str(sumo_scenarios.get().net))
    end = net.getLane(zone.ending_lanes[-1])
    assert end.getOutgoing() == [] and end.getIndex() == 0
    assert all(net.getLane(lane).getOutgoing() for lane in zone.ending_lanes[:-1])
    assert zone.lane_end == pytest.approx((1110.4, 942.51), abs=0.05)  # README: (1110.40, 942.51)
    assert -120 < zone.ending_start_s < -112  # about 118 m inside the map
    assert 3.8 < zone.lane_offset < 4.3  # (4.6 + 3.47) / 2 = 4.03
    # eastbound: every ending lane drives towards +x
    for lane in zone.ending_lanes + zone.target_lanes:
        sh = np.array(net.getLane(lane).getShape())
        assert sh[-1, 0] > sh[0, 0]
    # target lanes: left neighbours of the ending lanes, then 2 downstream lanes (rightmost)
    assert len(zone.target_lanes) == len(zone.ending_lanes) + 2
    assert [net.getLane(t).getIndex() for t in zone.target_lanes[-2:]] == [0, 0]
    assert zone.s_range[0] < zone.ending_start_s and zone.s_range[1] > 30


def test_frame_on_lane_centres(zone: MergeZone) -> None:
    import sumolib

    net = sumolib.net.readNet(str(sumo_scenarios.get().net))
    for lane in zone.ending_lanes[:-1]:  # the full-width part of the ending lane: lat ~ 0
        for x, y in net.getLane(lane).getShape()[1:-1]:
            s, lat, lid = zone.to_merge_frame(x, y)
            assert abs(lat) < 0.25 and s < -20 and lid == lane
    s_prev = -math.inf
    for lane in zone.target_lanes:
        for x, y in net.getLane(lane).getShape()[1:-1]:
            s, lat, lid = zone.to_merge_frame(x, y)
            assert lat == pytest.approx(zone.lane_offset, abs=0.1) and lid == lane
            assert s > s_prev - 0.05  # s grows downstream
            s_prev = s
    s, lat, _ = zone.to_merge_frame(*zone.lane_end)
    assert s == pytest.approx(0.0, abs=1e-9) and 0 < lat < zone.lane_offset


def test_round_trip(zone: MergeZone) -> None:
    worst = 0.0
    for s in np.arange(-115.0, 37.0, 1.3):
        for lat in (-2.0, 0.0, 1.5, zone.lane_offset, 7.0):
            x, y, heading = zone.from_merge_frame(float(s), lat)
            s2, lat2, _ = zone.to_merge_frame(x, y)
            worst = max(worst, abs(s2 - s), abs(lat2 - lat))
            assert -0.4 < heading < 0.3  # -15 deg .. +10 deg per the README, plus margin
    assert worst < 0.02
    sl = zone.project(np.array([zone.from_merge_frame(-50.0, 1.0)[:2]]))
    np.testing.assert_allclose(sl, [[-50.0, 1.0]], atol=0.02)
    with pytest.raises(ValueError, match="xy"):
        zone.project(np.zeros(3))


def test_off_road_point_has_no_lane(zone: MergeZone) -> None:
    x, y, _ = zone.from_merge_frame(-60.0, -10.0)
    assert zone.to_merge_frame(x, y)[2] == ""


def test_synthetic_lane_drop(lane_drop_map: Path, tmp_path: Path) -> None:
    res = build_network(lane_drop_map, tmp_path / "out", name="drop")
    z = merge_zone(res.net)
    assert z.ending_lanes == ("e100_101_0",)
    assert z.target_lanes == ("e100_101_1", "e102_0")
    assert z.lane_offset == pytest.approx((W_RIGHT + W_LEFT) / 2, abs=0.05)
    assert z.ending_start_s == pytest.approx(-(X1 - X0), abs=1.0)
    # a point in the middle of the right lane at x = X0 + 50 (gentle curve: y shifted)
    y = Y0 - W_RIGHT / 2 + 0.002 * 50.0**2 / 100.0
    s, lat, lid = z.to_merge_frame(X0 + 50.0, y)
    # the ending lane ends JUNCTION_GAP before the map's lanelet does (lanelet2sumo.pull_back)
    assert s == pytest.approx(-50.0 + JUNCTION_GAP, abs=0.1) and lat == pytest.approx(0.0, abs=0.1)
    assert lid == "e100_101_0"
    with pytest.raises(ValueError, match="not a merge of"):
        merge_zone(res.net, ending_lane="e102_0")
    with pytest.raises(ValueError, match="no such file"):
        merge_zone(tmp_path / "missing.net.xml")


def test_westbound_ramp_lane_drop() -> None:
    z = merge_zone(sumo_scenarios.get().net, ending_lane="e30036_30031_30015_30012_0")
    assert z.ending_lanes[0] == "e30041_30043_0" and len(z.ending_lanes) == 4
    assert -87 < z.ending_start_s < -80  # README: about 83 m long
    assert 2.5 < z.lane_offset < 3.2  # ramp lanes 2.7-2.9 m wide
    _, _, heading = z.from_merge_frame(0.0, z.lane_offset)
    assert abs(abs(heading) - math.pi) < 0.3  # drives towards -x


def test_exit_edge_is_the_first_target_edge_past_the_merge() -> None:
    """Vehicles that leave it drove through the merge (a live run's ``throughput``)."""
    import sumo_scenarios

    z = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    ending = {lane.rsplit("_", 1)[0] for lane in z.ending_lanes}
    assert z.exit_edge == "e30037_30042" and z.exit_edge not in ending
    # the on-ramp: the main road upstream of the ramp has no ending lane beside it either,
    # but it is upstream of the merge
    assert sumo_scenarios.get("plain_onramp").merge_zone().exit_edge == "down"
