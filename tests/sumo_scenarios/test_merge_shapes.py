"""Every merge shape builds, checks and lists its merge through the command line.

The networks are those of :mod:`.merge_shapes` (left and right merges, angled zippers,
on-ramps with and without acceleration lane, a varying-width ending lane) and of
:mod:`.merge_nets` (lane drops, a two-lane drop to one, netgenerate). Lanelet2 maps go
through ``net build`` and ``net check``; every network through ``net merges``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from bridge.cli.main import main as cli_main
from sumo_scenarios import merge_zone
from sumo_scenarios.netcheck import reversed_internal_lanes
from tests.sumo_scenarios import merge_nets, merge_shapes
from tests.sumo_scenarios.conftest import Way, lane_drop_ways, write_lanelet_map
from tests.sumo_scenarios.merge_nets import LANE, _netconvert


@pytest.mark.parametrize("name", list(merge_shapes.LANELET_SHAPES))
def test_lanelet_shape_builds_checks_and_lists_its_merge(
    name: str, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    make, kind, merge_id, target, _, _ = merge_shapes.LANELET_SHAPES[name]
    ways, lls = make()
    mp = write_lanelet_map(tmp_path / f"{name}.osm", ways, lls)
    out = tmp_path / "net"
    assert cli_main(["net", "build", "--map", str(mp), "--out", str(out)]) == 0
    assert f"merges: {merge_id} ({kind})" in capsys.readouterr().out
    net = out / f"{name}.net.xml"
    assert cli_main(["net", "check", "--net", str(net), "--map", str(mp)]) == 0
    assert capsys.readouterr().out.strip().endswith("OK")
    assert cli_main(["net", "merges", "--net", str(net), "--json"]) == 0
    (obj,) = json.loads(capsys.readouterr().out)
    assert (obj["id"], obj["kind"], obj["target_lane"]) == (merge_id, kind, target)
    assert obj["lane_spacing_m"] == pytest.approx(LANE, abs=0.06)


@pytest.mark.parametrize("name", merge_shapes.PLAIN_NAMES)
def test_plain_shape_lists_its_merge(name: str, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str]) -> None:
    c = merge_shapes.build(name, tmp_path)
    assert cli_main(["net", "merges", "--net", str(c.net)]) == 0
    line = capsys.readouterr().out.strip()
    assert line.startswith(f"{c.merge_id}  {c.kind}") and f"target {c.target_lane}" in line
    assert "lane spacing 3.50 m" in line


def test_left_merges_get_the_mirrored_frame(tmp_path: Path) -> None:
    """lat is 0 on the ending lane and the spacing on the target lane, on either side."""
    for name in ("ll_accel_left", "ll_accel_right", "on_ramp_accel_left"):
        c = merge_shapes.build(name, tmp_path / name)
        z = merge_zone(c.net, merge_id=c.merge_id)
        assert z.side == (1 if name == "ll_accel_right" else -1)
        for s in (-40.0, -20.0, -5.0):  # on the acceleration lane, the road along +x
            _, y_end, _ = z.from_merge_frame(s, 0.0)
            _, y_target, _ = z.from_merge_frame(s, LANE)
            assert y_target - y_end == pytest.approx(z.side * LANE, abs=0.05), (name, s)


def test_short_last_segment_makes_no_backward_internal_lane(tmp_path: Path) -> None:
    """Bounds whose last points are 2 cm apart gave a centre line ending in a 2 cm segment,
    which the junction gap could not pull back: netconvert made an internal lane pointing
    backwards (SUMO mirrors a car's lateral offset on it)."""
    ways, lls = lane_drop_ways()
    out = []
    for w in ways:
        pts = list(w.points)
        if w.id in (2, 3):  # the left lane's bounds get a point 2 cm before their end
            (xa, ya), (xb, yb) = pts[-2], pts[-1]
            t = 1.0 - 0.02 / (xb - xa)
            pts = [*pts[:-1], (xa + t * (xb - xa), ya + t * (yb - ya)), pts[-1]]
        shared = {4: [211], 5: [311]}.get(w.id, list(w.shared_nodes))
        out.append(Way(w.id, pts, w.subtype, shared))
    mp = write_lanelet_map(tmp_path / "short.osm", out, lls)
    assert cli_main(["net", "build", "--map", str(mp), "--out", str(tmp_path / "n")]) == 0
    net = tmp_path / "n" / "short.net.xml"
    assert reversed_internal_lanes(net) == ()
    assert cli_main(["net", "check", "--net", str(net), "--map", str(mp)]) == 0


def _two_lanes(tmp_path: Path, y0: float, y1: float) -> Path:
    """A two-lane road into one lane whose lane 0 ends; lane shapes at y0 (0) and y1 (1)."""
    nodes = '  <node id="A" x="-300" y="0"/>\n  <node id="B" x="0" y="0"/>\n' \
            '  <node id="C" x="200" y="0"/>\n'
    up = (f'  <edge id="up" from="A" to="B" numLanes="2" speed="12">\n'
          f'    <lane index="0" shape="-300,{y0} 0,{y0}" width="{LANE}"/>\n'
          f'    <lane index="1" shape="-300,{y1} 0,{y1}" width="{LANE}"/>\n  </edge>\n')
    down = f'  <edge id="down" from="B" to="C" numLanes="1" speed="12" width="{LANE}"/>\n'
    cons = '  <connection from="up" to="down" fromLane="1" toLane="0"/>\n'
    return _netconvert(tmp_path, "two", nodes, up + down, cons)


def test_lane_indices_against_the_geometry_get_the_mirrored_frame(tmp_path: Path) -> None:
    """Lane 0 drawn left of lane 1: the target lies on the right, whatever the indices say
    (the frame used to stop with a negative lane offset)."""
    net = _two_lanes(tmp_path, 1.75, -1.75)
    z = merge_zone(net, merge_id="up_0")
    assert z.side == -1 and z.lane_offset == pytest.approx(LANE, abs=0.01)
    s, lat, _ = z.to_merge_frame(-100.0, 1.75)
    assert lat == pytest.approx(0.0, abs=0.01) and s < -50
    assert z.to_merge_frame(-100.0, -1.75)[1] == pytest.approx(LANE, abs=0.01)
    np.testing.assert_allclose(z.project(np.array([z.from_merge_frame(-80.0, 1.0)[:2]])),
                               [[-80.0, 1.0]], atol=1e-6)


def test_unsupported_shape_is_one_line(tmp_path: Path,
                                       capsys: pytest.CaptureFixture[str]) -> None:
    net = _two_lanes(tmp_path, 0.1, -0.1)  # the two lanes drawn on one line
    with pytest.raises(ValueError) as err:
        merge_zone(net, merge_id="up_0")
    msg = str(err.value)
    assert "\n" not in msg and msg.startswith("merge up_0 (lane_drop, ending lanes up_0; "
                                              "target lanes up_1, down_0; target on the left)")
    assert "shape not supported" in msg and "MergeZone" not in msg
    assert cli_main(["net", "merges", "--net", str(net)]) == 1
    err_lines = capsys.readouterr().err.strip().splitlines()
    assert len(err_lines) == 1 and "merge up_0" in err_lines[0]


@pytest.mark.parametrize("name", [*merge_shapes.NAMES, *merge_nets.NAMES])
def test_every_networks_own_traffic_runs_in_sumo(name: str, tmp_path: Path) -> None:
    """Each test network's route file loads and departs in SUMO (a bad departLane fails it)."""
    import subprocess

    import sumolib

    build = merge_shapes.build if name in merge_shapes.NAMES else merge_nets.build
    c = build(name, tmp_path)
    res = subprocess.run([sumolib.checkBinary("sumo"), *c.sumo_args(), "--end", "40"],
                         capture_output=True, text=True)  # fmt: skip
    assert res.returncode == 0, res.stderr[-500:]
