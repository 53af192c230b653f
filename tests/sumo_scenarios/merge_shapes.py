"""Merges from either side and at an angle: the test networks beside :mod:`.merge_nets`.

Plain XML (netconvert):

- ``on_ramp_left``: a one-lane ramp joins a one-lane main road from the left at a node;
- ``on_ramp_accel_left``: the ramp from the left continues as an 80 m acceleration lane on
  the main road's left;
- ``zipper_angled``: a straight road and one joining it from the left at about 31 deg, of
  equal priority, into one lane at a ``zipper`` node (the joining road ends).

Lanelet2 maps written here, converted with :mod:`sumo_scenarios.lanelet2sumo`:

- ``ll_accel_left`` / ``ll_accel_right``: a ramp at 12 deg from the left / right continues
  as a 70 m acceleration lane beside the through lane;
- ``ll_zipper_left``: a road joining a straight one from the left at 15 deg, both lanelets
  continuing into one (``zipper``; the joining road ends);
- ``ll_taper_left``: the left lane of two tapers into the right one (``lane_end``, target on
  the right);
- ``ll_varying``: the right lane of two ends in a taper after widening from 3.1 to 3.9 m
  (a varying-width ending lane).

Every lane is :data:`~.merge_nets.LANE` wide (the varying lane on average), so the lane
spacing is ``LANE`` everywhere; the through lanes are centred on ``y = Y0``.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

from tests.sumo_scenarios.merge_nets import (
    LANE,
    ClassNet,
    _edge,
    _node,
    _routes,
    accel_ramp,
    on_ramp,
    zipper,
)

X0, XJ, X3 = 1000.0, 1250.0, 1450.0  # start, junction, end of the through road [m]
Y0 = 950.0
Fn = Callable[[float], float]


def _xs(a: float, b: float, n: int) -> list[float]:
    return [a + (b - a) * i / (n - 1) for i in range(n)]


def build_plain(name: str, d: Path) -> ClassNet:
    """One of the plain-XML networks (module docstring)."""
    if name == "on_ramp_left":
        return on_ramp(d, name, _node("A", -300, 0) + _node("R", -250, 45) + _node("B", 0, 0) +
                       _node("C", 300, 0))
    if name == "on_ramp_accel_left":
        nodes = (_node("A", -300, 0) + _node("R", -250, 45) + _node("B", 0, 0) +
                 _node("C", 80, 0) + _node("D", 300, 0))
        acc = _edge("acc", "B", "C", 2, 3).replace("/>", ' spreadType="center"/>')
        return accel_ramp(d, name, nodes, acc, ramp_lane=1)  # acc centred: main goes straight
    if name == "zipper_angled":
        nodes = (_node("S", -300, 0) + _node("L", -150, 90) + _node("B", 0, 0, "zipper") +
                 _node("C", 300, 0))
        return zipper(d, name, nodes, ("straight", "S"), ("left", "L"))
    raise ValueError(f"unknown network {name!r}")


def _accel_map(side: int) -> tuple[list, list]:  # type: ignore[type-arg]
    """Through lane 10 -> 12 -> 14; a ramp 11 on ``side`` -> acceleration lane 13 beside 12."""
    from tests.sumo_scenarios.conftest import Lanelet, Way

    xe, ang = XJ + 70.0, math.radians(12.0)
    inner, outer = Y0 + side * LANE / 2, Y0 + side * 1.5 * LANE
    up, acc, down = _xs(X0, XJ, 26), _xs(XJ, xe, 15), _xs(xe, X3, 14)
    ramp = _xs(XJ - 150.0, XJ, 16)

    def r(off: float) -> Fn:
        return lambda x: off + side * (XJ - x) * math.tan(ang)

    far = Y0 - side * LANE / 2  # the through lane's bound away from the ramp
    ways = [Way(1, [(x, far) for x in up], "solid"), Way(2, [(x, inner) for x in up], "solid"),
            Way(3, [(x, r(inner)(x)) for x in ramp], "solid"),
            Way(4, [(x, r(outer)(x)) for x in ramp], "solid"),
            Way(5, [(x, far) for x in acc], "solid"), Way(6, [(x, inner) for x in acc]),
            Way(7, [(x, outer) for x in acc], "solid"),
            Way(8, [(x, far) for x in down], "solid"), Way(9, [(x, inner) for x in down],
                                                            "solid")]
    if side > 0:  # ramp on the left: its right bound is the inner line
        lls = [Lanelet(10, left=2, right=1), Lanelet(11, left=4, right=3),
               Lanelet(12, left=6, right=5), Lanelet(13, left=7, right=6),
               Lanelet(14, left=9, right=8)]
    else:  # ramp on the right: the through lane's right bound is the inner line
        lls = [Lanelet(10, left=1, right=2), Lanelet(11, left=3, right=4),
               Lanelet(12, left=5, right=6), Lanelet(13, left=6, right=7),
               Lanelet(14, left=8, right=9)]
    return ways, lls


def _zipper_left_map() -> tuple[list, list]:  # type: ignore[type-arg]
    """Through lanelet 10 and lanelet 11 from the left at 15 deg, both into lanelet 12."""
    from tests.sumo_scenarios.conftest import Lanelet, Way

    ang, hw = math.radians(15.0), LANE / 2
    up, down, ramp = _xs(X0, XJ, 26), _xs(XJ, X3, 21), _xs(XJ - 120.0, XJ, 25)

    def m(off: float) -> Fn:
        return lambda x: Y0 + off + (XJ - x) * math.tan(ang)

    ways = [Way(1, [(x, Y0 - hw) for x in up], "solid"), Way(2, [(x, Y0 + hw) for x in up],
                                                            "solid"),
            Way(3, [(x, m(-hw)(x)) for x in ramp], "solid"),
            Way(4, [(x, m(hw)(x)) for x in ramp], "solid"),
            Way(5, [(x, Y0 - hw) for x in down], "solid"), Way(6, [(x, Y0 + hw) for x in down],
                                                              "solid")]
    return ways, [Lanelet(10, left=2, right=1), Lanelet(11, left=4, right=3),
                  Lanelet(12, left=6, right=5)]


def _drop_map(ending_width: Fn, side: int) -> tuple[list, list]:  # type: ignore[type-arg]
    """Two lanes; the one on ``-side`` of the target (10) ends at XJ, the target (11) -> 12."""
    from tests.sumo_scenarios.conftest import Lanelet, Way

    pts = _xs(X0, XJ - 40.0, 43) + _xs(XJ - 40.0, XJ, 11)[1:]
    line = Y0 - side * LANE / 2  # between the lanes
    far = Y0 + side * LANE / 2  # the target lane's other bound
    down = _xs(XJ, X3, 21)
    ways = [Way(1, [(x, line - side * ending_width(x)) for x in pts], "solid"),
            Way(2, [(x, line) for x in pts]), Way(3, [(x, far) for x in pts], "solid"),
            Way(4, [(x, line) for x in down], "solid"), Way(5, [(x, far) for x in down],
                                                           "solid")]
    if side > 0:  # target on the left of the ending lane
        lls = [Lanelet(10, left=2, right=1), Lanelet(11, left=3, right=2),
               Lanelet(12, left=5, right=4)]
    else:
        lls = [Lanelet(10, left=1, right=2), Lanelet(11, left=2, right=3),
               Lanelet(12, left=4, right=5)]
    return ways, lls


def _taper(x: float) -> float:
    return LANE * min(1.0, max(0.0, (XJ - x) / 40.0))


def _widening(x: float) -> float:
    """3.1 m at X0 widening to 3.9 m at the taper's start, then tapering to 0 at XJ."""
    w = 3.1 + 0.8 * min(1.0, (x - X0) / (XJ - 40.0 - X0))
    return w * min(1.0, max(0.0, (XJ - x) / 40.0))


LANELET_SHAPES = {
    "ll_accel_left": (lambda: _accel_map(1), "on_ramp", "e12_13_1", "e12_13_0",
                      {"main": "e10 e12_13 e14", "ramp": "e11 e12_13 e14"}, "1"),
    "ll_accel_right": (lambda: _accel_map(-1), "on_ramp", "e13_12_0", "e13_12_1",
                       {"main": "e10 e13_12 e14", "ramp": "e11 e13_12 e14"}, "0"),
    "ll_zipper_left": (_zipper_left_map, "zipper", "e11_0", "e10_0",
                       {"main": "e10 e12", "ramp": "e11 e12"}, "0"),
    "ll_taper_left": (lambda: _drop_map(_taper, -1), "lane_end", "e11_10_1", "e11_10_0",
                      {"main": "e11_10 e12", "ramp": "e11_10 e12"}, "1"),
    "ll_varying": (lambda: _drop_map(_widening, 1), "lane_end", "e10_11_0", "e10_11_1",
                   {"main": "e10_11 e12", "ramp": "e10_11 e12"}, "0"),
}
"""Name -> (ways and lanelets, kind, merge id, target lane, routes, the ramp's depart lane)."""


def build_lanelet(name: str, d: Path) -> ClassNet:
    """One of the Lanelet2 maps (module docstring), converted."""
    from sumo_scenarios.lanelet2sumo import build_network
    from tests.sumo_scenarios.conftest import write_lanelet_map

    make, kind, merge_id, target, routes, ramp_lane = LANELET_SHAPES[name]
    ways, lls = make()
    mp = write_lanelet_map(d / f"{name}.osm", ways, lls)
    res = build_network(mp, d, name=name)
    one_edge = routes["main"] == routes["ramp"]  # both start on the two-lane edge
    main_lane = "1" if ramp_lane == "0" and one_edge else "0"
    ramp_depart = ramp_lane if one_edge else "0"  # a ramp of its own has one lane
    r = _routes(d, routes, [("main", "car", main_lane, 0.25), ("ramp", "late", ramp_depart, 0.2)])
    # the road joining at 15 deg is closer than a lane spacing over its last 13.1 m
    closing = LANE / math.tan(math.radians(15.0)) + 2.0 if name == "ll_zipper_left" else 9.0
    return ClassNet(name, kind, res.net, r, merge_id, target, mp, closing_m=closing)


PLAIN_NAMES: tuple[str, ...] = ("on_ramp_left", "on_ramp_accel_left", "zipper_angled")
NAMES: tuple[str, ...] = PLAIN_NAMES + tuple(LANELET_SHAPES)


def build(name: str, d: Path) -> ClassNet:
    """Build network ``name`` (module docstring) into ``d``."""
    d.mkdir(parents=True, exist_ok=True)
    return build_plain(name, d) if name in PLAIN_NAMES else build_lanelet(name, d)
