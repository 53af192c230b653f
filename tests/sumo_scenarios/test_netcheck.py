from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import sumo_scenarios
from bridge.cli.main import main as cli_main
from sumo_scenarios.lanelet2sumo import build_network
from sumo_scenarios.netcheck import check_net, lateral_distance, polyline_distance
from tests.sumo_scenarios.conftest import REAL_MAP, SHIPPED, needs_shared


def test_distances() -> None:
    line = np.array([[0.0, 0.0], [10.0, 0.0]])
    assert polyline_distance(np.array([5.0, 2.0]), line) == pytest.approx(2.0)
    assert polyline_distance(np.array([12.0, 1.0]), line) == pytest.approx(np.hypot(2, 1))
    assert lateral_distance(np.array([12.0, 1.0]), line) == pytest.approx(1.0)
    assert lateral_distance(np.array([-3.0, -0.5]), line) == pytest.approx(0.5)


def test_synthetic_net_passes(lane_drop_map: Path, tmp_path: Path) -> None:
    res = build_network(lane_drop_map, tmp_path, name="drop")
    chk = check_net(res.net, lane_drop_map)
    assert chk.ok, chk.summary()
    assert (chk.n_edges, chk.n_lanes) == (2, 3)
    assert chk.ending_lanes == ("e100_101_0",)
    by_id = {c.lanelet: c for c in chk.lanelets}
    assert by_id[100].ends_in_map and not by_id[100].has_outgoing
    assert not by_id[101].ends_in_map and by_id[101].has_outgoing
    assert max(c.max_lateral for c in chk.lanelets) < 0.05
    assert "OK" in chk.summary()


def _edit_net(net: Path, out: Path, pattern: str, repl: str) -> Path:
    text, n = re.subn(pattern, repl, net.read_text(), count=1)
    assert n == 1
    out.write_text(text)
    return out


def test_check_detects_wrong_width_shape_and_connection(lane_drop_map: Path,
                                                        tmp_path: Path) -> None:
    net = build_network(lane_drop_map, tmp_path, name="drop").net
    wide = _edit_net(net, tmp_path / "wide.net.xml",
                     r'(<lane id="e100_101_0" [^>]*width=")[0-9.]+', r"\g<1>4.00")
    fails = check_net(wide, lane_drop_map).failures
    assert len(fails) == 1 and re.search(r"lanelet 100 .*width 4.00 m in SUMO", fails[0])

    shifted_text = net.read_text()
    m = re.search(r'<lane id="e100_101_1" [^>]*shape="([^"]+)"', shifted_text)
    assert m
    moved = " ".join(f"{float(p.split(',')[0]):.2f},{float(p.split(',')[1]) + 0.5:.2f}"
                     for p in m.group(1).split())
    shifted = tmp_path / "shifted.net.xml"
    shifted.write_text(shifted_text.replace(m.group(1), moved, 1))
    fails = check_net(shifted, lane_drop_map).failures
    assert any(re.search(r"lanelet 101 .*0\.50\d m off", f) for f in fails), fails

    # a connection from the ending lane: the lane no longer ends
    cut = _edit_net(net, tmp_path / "conn.net.xml", r'(<connection from="e100_101" to="e102" '
                    r'fromLane=")1(" toLane="0")', r"\g<1>0\g<2>")
    fails = check_net(cut, lane_drop_map).failures
    assert any("lanelet 100" in f and "ends in the map but has" in f for f in fails), fails
    assert any("lanelet 101" in f and "continues but has no" in f for f in fails), fails


def test_check_errors(tmp_path: Path, lane_drop_map: Path) -> None:
    with pytest.raises(ValueError, match="no such file"):
        check_net(tmp_path / "none.net.xml", lane_drop_map)


def test_cli_build_and_check(lane_drop_map: Path, tmp_path: Path,
                             capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "cli"
    assert cli_main(["net", "build", "--map", str(lane_drop_map), "--out", str(out),
                     "--name", "drop"]) == 0
    assert "ending lanes: e100_101_0" in capsys.readouterr().out
    net = out / "drop.net.xml"
    assert cli_main(["net", "check", "--net", str(net), "--map", str(lane_drop_map)]) == 0
    assert capsys.readouterr().out.strip().endswith("OK")
    assert cli_main(["net", "check", "--net", str(net), "--map", str(lane_drop_map),
                     "--max-width-error", "0.0", "--max-lateral", "0.0"]) == 1
    assert cli_main(["net", "check", "--net", str(tmp_path / "x.net.xml"), "--map",
                     str(lane_drop_map)]) == 1


@needs_shared
def test_shipped_net_matches_real_map() -> None:
    chk = check_net(sumo_scenarios.get().net, REAL_MAP)
    assert chk.ok, chk.summary()
    assert (chk.n_edges, chk.n_lanes, len(chk.lanelets)) == (19, 49, 49)
    assert chk.ending_lanes == ("e30028_30023_30029_0", "e30036_30031_30015_30012_0")
    assert max(c.max_lateral for c in chk.lanelets) < 0.05


@needs_shared
def test_rebuild_reproduces_shipped_plain_xml(tmp_path: Path) -> None:
    res = build_network(REAL_MAP, tmp_path, name="dr_chn_merging_zs")
    for p in res.plain:
        assert p.read_bytes() == (SHIPPED / p.name).read_bytes(), p.name
    assert res.ending_lanes == ("e30028_30023_30029_0", "e30036_30031_30015_30012_0")


def _narrowing_map(path: Path) -> Path:
    """Two lanelets side by side on a curved road, both narrowing by 0.5 m (3.75 -> 3.25 m)
    over their 120 m; the bounds are sampled unevenly (13, 5 and 3 points), as in maps drawn
    by hand."""
    from tests.sumo_scenarios.conftest import Lanelet, Way, write_lanelet_map

    x0, length, bend = 1000.0, 120.0, 0.15

    def y(x: float, off: float) -> float:
        return 950.0 + off + bend * (x - x0) ** 2 / 100.0

    def xs(n: int) -> list[float]:
        return [x0 + length * i / (n - 1) for i in range(n)]

    ways = [Way(1, [(x, y(x, 0.0)) for x in xs(13)], "solid"),
            Way(2, [(x, y(x, 3.75 - 0.5 * (x - x0) / length)) for x in xs(5)], "dashed"),
            Way(3, [(x, y(x, 7.5 - 1.0 * (x - x0) / length)) for x in xs(3)], "solid")]
    return write_lanelet_map(path, ways, [Lanelet(10, left=2, right=1),
                                          Lanelet(11, left=3, right=2)])


def test_narrowing_lanelets_pass(tmp_path: Path) -> None:
    from sumo_scenarios.lanelet2sumo import WIDTH_AGREE, lane_width
    from sumo_scenarios.lanelet_map import load_lanelets, resample_bounds, width_profile

    mp = _narrowing_map(tmp_path / "narrow.osm")
    lls = load_lanelets(mp)
    off = []
    for g in lls:
        _, w = width_profile(g)
        assert w[0] - w[-1] > 0.3  # they do narrow along their length
        paired = float(np.mean(resample_bounds(g.left, g.right)[1]))
        width, true = lane_width(g)
        # equal-fraction pairing of the unevenly sampled bounds overestimates the width: the
        # converter takes the true mean instead
        assert true and paired - width > WIDTH_AGREE
        off.append(paired - width)
    assert max(off) > 0.1  # beyond the check's tolerance: the old conversion failed the check
    res = build_network(mp, tmp_path / "out", name="narrow")
    chk = check_net(res.net, mp)
    assert chk.ok, chk.summary()
    assert max(abs(c.map_width - c.sumo_width) for c in chk.lanelets) < 0.02
    assert max(c.max_lateral for c in chk.lanelets) < 0.05
    assert "10, 11" in res.note.read_text()  # the build note names them


def test_failures_name_the_place(tmp_path: Path) -> None:
    mp = _narrowing_map(tmp_path / "narrow.osm")
    net = build_network(mp, tmp_path / "out", name="narrow").net
    wide = _edit_net(net, tmp_path / "wide.net.xml",
                     r'(<lane id="e10_11_1" [^>]*width=")[0-9.]+', r"\g<1>4.50")
    (fail,) = check_net(wide, mp).failures
    assert re.fullmatch(r"lanelet 11 \(e10_11_1\): width 4\.50 m in SUMO, 3\.\d\d m in the map "
                        r"\(mean over its 1\d\d\.\d m from \(1000\.00, 95\d\.\d\d\) to "
                        r"\(1120\.00, 9\d\d\.\d\d\); \d\.\d\d to \d\.\d\d m along it; "
                        r"tolerance 0\.1 m\)", fail), fail
    fails = check_net(net, mp, max_lateral=0.0).failures
    assert fails and all(re.search(r"off the SUMO lane .* at \(\d+\.\d\d, \d+\.\d\d\), "
                                   r"\d+\.\d m along the lanelet", f) for f in fails), fails


def test_no_internal_lane_points_backwards(lane_drop_map: Path, tmp_path: Path) -> None:
    """Lanes that met end to start gave netconvert internal lanes pointing backwards, on which
    SUMO mirrored a car's lateral offset; the converter ends continuing lanes short of the
    junction. The fixture is the shipped network as the converter made it before (gzip)."""
    from sumo_scenarios.netcheck import reversed_internal_lanes

    before = Path(__file__).parent / "data" / "junction_lanes_backwards.net.xml.gz"
    found = reversed_internal_lanes(before)
    assert len(found) == 13 and ":n0_0_1" in found  # the merge zone's upstream junction
    for scenario in ("dr_chn_merging_zs", "plain_onramp"):
        assert reversed_internal_lanes(sumo_scenarios.get(scenario).net) == ()
    assert reversed_internal_lanes(build_network(lane_drop_map, tmp_path).net) == ()


def test_pull_back_shortens_the_last_segment_only() -> None:
    from sumo_scenarios.lanelet2sumo import pull_back

    line = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    out = pull_back(line, 0.2)
    assert out[-1] == pytest.approx([1.8, 0.0]) and (out[:-1] == line[:-1]).all()
    assert pull_back(line, 5.0)[-1] == pytest.approx([1.05, 0.0])  # keeps 5 cm
    assert (line[-1] == [2.0, 0.0]).all()  # not changed in place
