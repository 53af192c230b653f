"""Merge detection and the merge frame on networks of every class (``merge_nets``).

Ground truth is the networks' own geometry: SUMO's lane shapes (lat 0 on the ending lane's
centre, the lane spacing on the target lane's, s = 0 at the end of the ending lane, s growing
by the arc length travelled along either lane).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridge.cli.main import main as cli_main
from sumo_scenarios import KINDS, list_merges, merge_zone
from tests.sumo_scenarios import merge_shapes
from tests.sumo_scenarios.merge_nets import LANE, ClassNet, build
from tests.sumo_scenarios.merge_nets import NAMES as CLASS_NAMES

NAMES = CLASS_NAMES + merge_shapes.NAMES

LAT_TOL = 0.35  # [m] smoothing of the reference line (3 m Gaussian) at lane joints and ramps


@pytest.fixture(scope="module")
def nets(tmp_path_factory: pytest.TempPathFactory) -> dict[str, ClassNet]:
    root = tmp_path_factory.mktemp("merge_nets")
    return {n: (build if n in CLASS_NAMES else merge_shapes.build)(n, root / n) for n in NAMES}


def _dense(shape: np.ndarray, step: float = 1.0) -> np.ndarray:
    out = [shape[:1]]
    for a, b in zip(shape[:-1], shape[1:]):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / step)))
        out.append(a + np.arange(1, k + 1)[:, None] / k * (b - a))
    return np.concatenate(out)


@pytest.mark.parametrize("name", NAMES)
def test_every_class_is_detected(name: str, nets: dict[str, ClassNet],
                                 capsys: pytest.CaptureFixture[str]) -> None:
    c = nets[name]
    merges = list_merges(c.net)
    assert [(m.id, m.kind, m.target_lane) for m in merges] == [(c.merge_id, c.kind,
                                                                 c.target_lane)]
    m = merges[0]
    assert m.ending_lanes[-1] == c.merge_id and c.target_lane in m.target_lanes
    assert cli_main(["net", "merges", "--net", str(c.net), "--json"]) == 0
    (obj,) = json.loads(capsys.readouterr().out)
    assert {"id", "kind", "ending_lane", "target_lane", "length_m"} <= set(obj)
    assert obj["kind"] in KINDS and obj["id"] == c.merge_id and obj["length_m"] > 0
    assert cli_main(["net", "merges", "--net", str(c.net)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(c.merge_id) and c.kind in line and "length" in line


@pytest.mark.parametrize("name", NAMES)
def test_frame_matches_the_lanes(name: str, nets: dict[str, ClassNet]) -> None:
    import sumolib

    c = nets[name]
    z = merge_zone(c.net, merge_id=c.merge_id)
    assert (z.merge_id, z.kind) == (c.merge_id, c.kind)
    assert z.lane_offset == pytest.approx(LANE, abs=0.05)
    net = sumolib.net.readNet(str(c.net), withInternal=True)
    joined = [lane for lane in z.ending_lanes if lane.startswith(":")]
    end = np.asarray(net.getLane(z.ending_lanes[-1]).getShape()[-1])
    assert np.allclose(end, z.lane_end)
    s_end, lat_end = z.project(end[None])[0]
    assert abs(s_end) < 0.05
    if joined:  # connected into the target lane: it ends where they have become one lane
        assert c.kind in ("lane_drop", "on_ramp", "zipper") and z.ending_lanes[-2] == c.merge_id
        assert abs(lat_end - z.lane_offset) < LAT_TOL
        lat_via = z.project(np.concatenate([_dense(np.asarray(net.getLane(v).getShape()))
                                            for v in joined]))[:, 1]
        assert lat_via[0] < LAT_TOL and np.all(np.diff(lat_via) > -0.05)  # 0 -> W, onwards
    elif c.kind == "lane_end":  # a taper: the lane's centre line bends towards the target lane
        assert 0.25 * LANE < lat_end < 0.75 * LANE
    else:  # where the remaining lane shifts sideways in the junction (netconvert centres a
        # one-lane edge), the smoothed reference line follows it within 3 sigma = 9 m
        assert abs(lat_end) < 0.2 * LANE
    for lanes, lat_true in ((z.ending_lanes, 0.0), (z.target_lanes, z.lane_offset)):
        for lid in lanes:
            if lid.startswith(":"):
                continue
            pts = _dense(np.asarray(net.getLane(lid).getShape(), dtype=float))
            sl = z.project(pts)
            full = sl[:, 0] < (-45.0 if c.kind == "lane_end" else -c.closing_m)
            assert np.all(np.abs(sl[full, 1] - lat_true) < LAT_TOL), (lid, sl[:, 1].min(),
                                                                      sl[:, 1].max())
            # s grows by the arc length travelled along the lane
            arc = np.hypot(*np.diff(pts, axis=0).T)
            ds = np.diff(sl[:, 0])
            keep = (arc > 0.5) & full[1:]
            assert np.all(np.abs(ds[keep] / arc[keep] - 1.0) < 0.03), lid
            back = np.array([z.from_merge_frame(s, la)[:2] for s, la in sl])
            assert np.max(np.hypot(*(back - pts).T)) < 1e-6
    # round trip over the merge grid's span, between and beside the lanes upstream of the
    # junction; downstream of it, where a one-lane edge is centred sideways of the target
    # lane (lane_drop_left, netgenerate), the normals of the smoothed reference line cross
    # about a lane's width off it, where the ending lane was: there to within 0.1 m
    s = np.linspace(-60.0, 13.5, 40)
    lat = np.linspace(-0.5 * LANE, 1.5 * LANE, 9)
    grid = np.array([(a, b) for a in s for b in lat if a < -9.0 or 0.0 <= b <= LANE])
    xy = np.array([z.from_merge_frame(a, b)[:2] for a, b in grid])
    up = grid[:, 0] < 0.0
    np.testing.assert_allclose(z.project(xy[up]), grid[up], atol=1e-6)
    np.testing.assert_allclose(z.project(xy[~up]), grid[~up], atol=0.1)
    # the heading follows the target lane downstream of the lane end
    down = np.asarray(net.getLane(z.target_lanes[-1]).getShape(), dtype=float)
    d = down[-1] - down[0]
    _, _, heading = z.from_merge_frame(z.s_range[1] - 5.0, z.lane_offset)
    assert abs(np.angle(np.exp(1j * (heading - np.arctan2(d[1], d[0]))))) < 0.05


def test_unknown_merge_id_names_the_merges(nets: dict[str, ClassNet], tmp_path: Path) -> None:
    c = nets["zipper"]
    with pytest.raises(ValueError, match=r"'down_0' is not a merge of .*merges: right_0"):
        merge_zone(c.net, merge_id="down_0")
    with pytest.raises(ValueError, match="give one"):
        merge_zone(c.net, merge_id="right_0", ending_lane="left_0")
    assert cli_main(["net", "merges", "--net", str(tmp_path / "none.net.xml")]) == 1


def test_shipped_road_has_two_lane_end_merges() -> None:
    import sumo_scenarios

    merges = list_merges(sumo_scenarios.get().net)
    assert [(m.id, m.kind) for m in merges] == [("e30028_30023_30029_0", "lane_end"),
                                                ("e30036_30031_30015_30012_0", "lane_end")]
    assert sumo_scenarios.get().merge_zone().merge_id == "e30028_30023_30029_0"
    ramp = list_merges(sumo_scenarios.get("plain_onramp").net)
    assert [(m.id, m.kind, m.target_lane) for m in ramp] == [("accel_0", "on_ramp", "accel_1")]
