"""Fixtures: synthetic Lanelet2 maps written by the tests, and the location of the shared data."""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
SHARED = Path(os.environ.get("QLK_SUMO_SHARED", str(REPO.parent / "shared")))
REAL_MAP = SHARED / "data" / "dr_chn_merging_zs" / "DR_CHN_Merging_ZS2.osm"
SHIPPED = REPO / "sumo_scenarios" / "dr_chn_merging_zs"

needs_shared = pytest.mark.skipif(not REAL_MAP.is_file(), reason=f"{REAL_MAP} absent")


@dataclass(frozen=True)
class Way:
    id: int
    points: Sequence[tuple[float, float]]
    subtype: str = "dashed"  # dashed / solid, or "guard_rail" for a guard rail
    # node ids are derived from the way: id * 100 + i, unless shared_nodes overrides them
    shared_nodes: Sequence[int | None] = ()


@dataclass(frozen=True)
class Lanelet:
    id: int
    left: int
    right: int


def write_lanelet_map(path: Path, ways: Sequence[Way], lanelets: Sequence[Lanelet]) -> Path:
    """Write a Lanelet2 OSM file whose nodes project (UTM, origin 0/0) to the given x/y."""
    import lanelet2.core as lc
    from lanelet2.io import Origin
    from lanelet2.projection import UtmProjector

    proj = UtmProjector(Origin(0.0, 0.0))
    nodes: dict[int, tuple[float, float]] = {}
    way_refs: dict[int, list[int]] = {}
    for w in ways:
        refs = []
        for i, (x, y) in enumerate(w.points):
            nid = w.shared_nodes[i] if i < len(w.shared_nodes) and w.shared_nodes[i] else None
            nid = nid or w.id * 100 + i
            nodes.setdefault(nid, (x, y))
            refs.append(nid)
        way_refs[w.id] = refs
    lines = ['<?xml version="1.0"?>', '<osm version="0.6" generator="qlk-sumo-tests">']
    for nid, (x, y) in sorted(nodes.items()):
        gps = proj.reverse(lc.BasicPoint3d(x, y, 0.0))
        lines.append(f'  <node id="{nid}" visible="true" version="1" lat="{gps.lat:.12f}" '
                     f'lon="{gps.lon:.12f}"/>')
    for w in ways:
        lines.append(f'  <way id="{w.id}" visible="true" version="1">')
        lines += [f'    <nd ref="{r}"/>' for r in way_refs[w.id]]
        if w.subtype == "guard_rail":
            lines.append('    <tag k="type" v="guard_rail"/>')
        else:
            lines.append('    <tag k="type" v="line_thin"/>')
            lines.append(f'    <tag k="subtype" v="{w.subtype}"/>')
        lines.append("  </way>")
    for ll in lanelets:
        lines.append(f'  <relation id="{ll.id}" visible="true" version="1">')
        lines.append(f'    <member type="way" ref="{ll.left}" role="left"/>')
        lines.append(f'    <member type="way" ref="{ll.right}" role="right"/>')
        for k, v in (("type", "lanelet"), ("subtype", "highway"), ("one_way", "yes"),
                     ("location", "urban")):
            lines.append(f'    <tag k="{k}" v="{v}"/>')
        lines.append("  </relation>")
    lines.append("</osm>")
    path.write_text("\n".join(lines) + "\n")
    return path


# Geometry of the synthetic lane drop (x along the road, +y to the left), in a UTM-like frame
# near the dataset's coordinates. Right lane 100 (3.6 m wide) ends at X1; left lane 101
# (3.2 m) continues as lanelet 102 to X2.
X0, X1, X2 = 1000.0, 1100.0, 1160.0
Y0 = 950.0
W_RIGHT, W_LEFT = 3.6, 3.2


def _xs(a: float, b: float, n: int) -> list[float]:
    return [a + (b - a) * i / (n - 1) for i in range(n)]


def lane_drop_ways() -> tuple[list[Way], list[Lanelet]]:
    """2-lane road whose right lane ends: lanelets 100 (right, ends), 101 (left) -> 102."""
    bend = 0.002  # gentle curve: y += bend * (x - X0)^2 / 100
    def y(x: float, off: float) -> float:
        return Y0 + off + bend * (x - X0) ** 2 / 100.0

    xs1 = _xs(X0, X1, 11)
    xs2 = _xs(X1, X2, 7)
    ways = [
        Way(1, [(x, y(x, -W_RIGHT)) for x in xs1], "guard_rail"),            # right edge
        Way(2, [(x, y(x, 0.0)) for x in xs1], "dashed"),                       # lane line
        Way(3, [(x, y(x, W_LEFT)) for x in xs1], "solid"),                    # left edge
        Way(4, [(x, y(x, 0.0)) for x in xs2], "solid", shared_nodes=[210]),    # right, cont.
        Way(5, [(x, y(x, W_LEFT)) for x in xs2], "solid", shared_nodes=[310]),  # left, cont.
    ]
    lanelets = [Lanelet(100, left=2, right=1), Lanelet(101, left=3, right=2),
                Lanelet(102, left=5, right=4)]
    return ways, lanelets


@pytest.fixture
def lane_drop_map(tmp_path: Path) -> Path:
    ways, lanelets = lane_drop_ways()
    return write_lanelet_map(tmp_path / "lane_drop.osm", ways, lanelets)
