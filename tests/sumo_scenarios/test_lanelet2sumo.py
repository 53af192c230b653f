from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from sumo_scenarios.lanelet2sumo import JUNCTION_GAP, build_network, build_plain_network, densify
from sumo_scenarios.lanelet_map import load_lanelets, resample_bounds
from tests.sumo_scenarios.conftest import (
    W_LEFT,
    W_RIGHT,
    X0,
    X1,
    X2,
    Lanelet,
    Way,
    lane_drop_ways,
    write_lanelet_map,
)


def test_synthetic_map_projects_to_intended_xy(lane_drop_map: Path) -> None:
    lls = {g.id: g for g in load_lanelets(lane_drop_map)}
    assert sorted(lls) == [100, 101, 102]
    ways, _ = lane_drop_ways()
    np.testing.assert_allclose(lls[100].right, np.array(ways[0].points), atol=1e-3)
    np.testing.assert_allclose(lls[102].left, np.array(ways[4].points), atol=1e-3)
    assert lls[100].left_dashed and not lls[100].right_dashed and not lls[101].left_dashed


def test_plain_network_topology(lane_drop_map: Path) -> None:
    net = build_plain_network(load_lanelets(lane_drop_map))
    edges = {e.id: e for e in net.edges}
    assert sorted(edges) == ["e100_101", "e102"]
    drop = edges["e100_101"]
    assert [ln.params for ln in drop.lanes] == [(("lanelet", "100"),), (("lanelet", "101"),)]
    assert drop.lanes[0].width == pytest.approx(W_RIGHT, abs=0.01)
    assert drop.lanes[1].width == pytest.approx(W_LEFT, abs=0.01)
    # the only connection continues the left lane; the right lane (index 0) ends
    assert [(c.from_edge, c.from_lane, c.to_edge, c.to_lane) for c in net.connections] == [
        ("e100_101", 1, "e102", 0)
    ]
    assert drop.to_node == edges["e102"].from_node
    # dashed line between the lanes: change allowed; solid/guard rail outer edges irrelevant
    assert drop.lanes[0].change_left and drop.lanes[1].change_right


def test_solid_shared_line_forbids_lane_change(tmp_path: Path) -> None:
    ways, lanelets = lane_drop_ways()
    ways[1] = Way(2, ways[1].points, "solid")
    net = build_plain_network(load_lanelets(write_lanelet_map(tmp_path / "m.osm", ways, lanelets)))
    drop = next(e for e in net.edges if e.id == "e100_101")
    assert not drop.lanes[0].change_left and not drop.lanes[1].change_right


def test_build_network_keeps_dataset_frame(lane_drop_map: Path, tmp_path: Path) -> None:
    import sumolib

    res = build_network(lane_drop_map, tmp_path / "out", name="drop")
    assert res.net.is_file() and all(p.is_file() for p in res.plain) and res.note.is_file()
    assert (res.n_edges, res.n_lanes) == (2, 3)
    assert res.ending_lanes == ("e100_101_0",)
    net = sumolib.net.readNet(str(res.net))
    assert tuple(net.getLocationOffset()) == (0.0, 0.0)
    right = net.getLane("e100_101_0")
    assert right.getOutgoing() == []
    assert [c.getToLane().getID() for c in net.getLane("e100_101_1").getOutgoing()] == ["e102_0"]
    shape = np.array(right.getShape())
    # offset normalisation disabled: SUMO x/y are the map's x/y
    assert shape[0, 0] == pytest.approx(X0, abs=0.1)
    # it ends short of the junction by JUNCTION_GAP, as every lane of an edge that continues
    assert shape[-1, 0] == pytest.approx(X1 - JUNCTION_GAP, abs=0.05)
    assert np.array(net.getLane("e102_0").getShape())[-1, 0] == pytest.approx(X2, abs=0.1)
    assert right.getWidth() == pytest.approx(W_RIGHT, abs=0.01)
    assert "netconvert" in res.note.read_text()


def test_resample_and_densify() -> None:
    left = np.array([[0.0, 2.0], [10.0, 2.0]])
    right = np.array([[0.0, -2.0], [5.0, -2.0], [10.0, -2.0]])
    c, w = resample_bounds(left, right, spacing=1.0)
    assert len(c) == 11
    np.testing.assert_allclose(c[:, 1], 0.0)
    np.testing.assert_allclose(w, 4.0)
    d = densify(np.array([[0.0, 0.0], [3.0, 0.0], [3.0, 2.5]]), spacing=1.0)
    assert len(d) == 1 + 3 + 3 and np.all(np.hypot(*np.diff(d, axis=0).T) <= 1.0 + 1e-12)


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        load_lanelets(tmp_path / "nope.osm")


def test_not_a_lanelet2_file(tmp_path: Path) -> None:
    p = tmp_path / "x.osm"
    p.write_text("hello, this is not xml\n")
    with pytest.raises(ValueError, match="not a Lanelet2"):
        load_lanelets(p)


def test_map_without_lanelets(tmp_path: Path) -> None:
    ways, _ = lane_drop_ways()
    p = write_lanelet_map(tmp_path / "empty.osm", ways, [])
    with pytest.raises(ValueError, match="no lanelets"):
        load_lanelets(p)
    with pytest.raises(ValueError, match="no lanelets"):
        build_plain_network([])


def test_chain_that_cannot_be_made_into_edges(tmp_path: Path) -> None:
    # two lanelets on the same right bound (a duplicated lane): lanelet 100 has two left
    # neighbours, which no SUMO cross-section can represent
    ways, lanelets = lane_drop_ways()
    ways.append(Way(6, [(x, y + W_LEFT + 0.4) for x, y in ways[1].points], "solid"))
    lanelets.append(Lanelet(103, left=6, right=2))
    p = write_lanelet_map(tmp_path / "dup.osm", ways, lanelets)
    with pytest.raises(ValueError, match=r"lanelets 100, 101, 103: cannot be made into edges"):
        build_plain_network(load_lanelets(p))
