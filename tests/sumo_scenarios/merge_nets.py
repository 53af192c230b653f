"""Networks of every merge class, made by the tests with SUMO's own tools and our converter.

Each :class:`ClassNet` is a small road with one forced merge and a route file whose traffic
makes cars merge there (a ``late`` vType with a small ``lcStrategic`` in the ending lane, so
that merges fall inside the merge grid). All lanes are 3.5 m wide, speeds 12 m/s.

- ``lane_drop``: netconvert, 2 lanes -> 1 lane, netconvert's own connections (the right lane
  has none);
- ``lane_drop_left``: the same with an explicit connection of the right lane, so the left
  lane ends (target on the right);
- ``squeeze``: 2 lanes -> 1 lane, both connected into it (converging connections of one edge);
- ``on_ramp``: a one-lane ramp (priority 1) joins a one-lane main road (priority 3) at a node
  (netconvert's own connections);
- ``on_ramp_accel``: the ramp continues as an 80 m acceleration lane beside the main road;
- ``zipper``: two one-lane roads of equal priority into one at a ``zipper`` node;
- ``netgenerate``: a straight two-lane ``netgenerate --grid`` road whose last edge is cut to
  one lane by ``netconvert`` (a lane drop; netconvert drops the left lane);
- ``ll_taper``: a Lanelet2 map whose right lane tapers into the left one (``lane_end``);
- ``ll_zipper``: a Lanelet2 map whose two one-lane roads converge into one (``zipper``).

``python -m tests.sumo_scenarios.merge_nets DIR`` writes them all into ``DIR/<name>/``.
"""

from __future__ import annotations

import math
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

LANE = 3.5  # [m] lane width of every network
SPEED = 12.0  # [m/s]

VTYPES = f"""  <vType id="car" length="4.5" width="1.8" maxSpeed="{SPEED}" lcAccelLat="2"
         maxSpeedLat="2" laneChangeModel="SL2015"/>
  <vType id="late" length="4.5" width="1.8" maxSpeed="{SPEED}" lcAccelLat="2" maxSpeedLat="1"
         laneChangeModel="SL2015" lcStrategic="0.02" lcSpeedGain="0" lcCooperative="0.5"/>
  <vType id="controlled" length="4.5" width="1.8" maxSpeed="{SPEED}" lcAccelLat="50"
         maxSpeedLat="5" laneChangeModel="SL2015"/>
"""


@dataclass(frozen=True)
class ClassNet:
    """A built network of one merge class."""

    name: str
    """Network name (module docstring)."""
    kind: str
    """Expected merge kind."""
    net: Path
    """The ``.net.xml``."""
    routes: Path
    """Traffic that merges."""
    merge_id: str
    """Expected merge id (the ending lane)."""
    target_lane: str
    """Expected target lane at the lane end."""
    lanelet_map: Path | None = None
    """The Lanelet2 map, for maps."""
    closing_m: float = 9.0
    """How far upstream of the lane end [m] the lanes stop running at their full spacing
    (a lane that comes in at an angle is closer than that spacing over its last metres)."""

    def sumo_args(self, *, seed: int = 1) -> list[str]:
        """SUMO command line without the binary."""
        return [
            "-n", str(self.net), "-r", str(self.routes), "--step-length", "0.5",
            "--lateral-resolution", "0.8", "--seed", str(seed), "--collision.action", "warn",
            "--no-step-log", "true", "--no-warnings", "true", "--duration-log.disable", "true",
        ]  # fmt: skip


def _netconvert(d: Path, name: str, nodes: str, edges: str, cons: str = "",
                extra: tuple[str, ...] = ()) -> Path:
    import sumolib

    (d / f"{name}.nod.xml").write_text(f"<nodes>\n{nodes}</nodes>\n")
    (d / f"{name}.edg.xml").write_text(f"<edges>\n{edges}</edges>\n")
    args = [sumolib.checkBinary("netconvert"), "-n", str(d / f"{name}.nod.xml"),
            "-e", str(d / f"{name}.edg.xml"), "-o", str(d / f"{name}.net.xml"),
            "--offset.disable-normalization", "true", "--no-turnarounds", "true",
            "--default.lanewidth", str(LANE), *extra]  # fmt: skip
    if cons:
        (d / f"{name}.con.xml").write_text(f"<connections>\n{cons}</connections>\n")
        args += ["-x", str(d / f"{name}.con.xml")]
    subprocess.run(args, check=True, capture_output=True)
    return d / f"{name}.net.xml"


def _routes(d: Path, routes: dict[str, str], flows: list[tuple[str, str, str, float]],
            end: float = 3600.0) -> Path:
    """``flows`` = (route, vType, departLane, probability per second)."""
    lines = ["<routes>", VTYPES]
    lines += [f'  <route id="{r}" edges="{e}"/>' for r, e in routes.items()]
    for k, (route, vtype, lane, p) in enumerate(flows):
        speed = "8" if vtype == "late" else "max"
        lines.append(f'  <flow id="f{k}_{route}" type="{vtype}" route="{route}" begin="0" '
                     f'end="{end}" probability="{p}" departLane="{lane}" departSpeed="{speed}"/>')
    lines.append("</routes>")
    path = d / "traffic.rou.xml"
    path.write_text("\n".join(lines) + "\n")
    return path


def _edge(eid: str, a: str, b: str, lanes: int, prio: int = 2) -> str:
    return (f'  <edge id="{eid}" from="{a}" to="{b}" numLanes="{lanes}" speed="{SPEED}" '
            f'priority="{prio}" width="{LANE}"/>\n')


def _node(nid: str, x: float, y: float, kind: str = "") -> str:
    t = f' type="{kind}"' if kind else ""
    return f'  <node id="{nid}" x="{x}" y="{y}"{t}/>\n'


STRAIGHT_NODES = _node("A", -300, 0) + _node("B", 0, 0) + _node("C", 200, 0)
RAMP_NODES = _node("A", -300, 0) + _node("R", -250, -45) + _node("B", 0, 0)


def on_ramp(d: Path, name: str, nodes: str) -> ClassNet:
    """A one-lane ramp ``R -> B`` joining the one-lane main road ``A -> B -> C`` at ``B``."""
    edges = (_edge("main", "A", "B", 1, 3) + _edge("ramp", "R", "B", 1, 1) +
             _edge("down", "B", "C", 1, 3))
    net = _netconvert(d, name, nodes, edges)
    r = _routes(d, {"main": "main down", "ramp": "ramp down"},
                [("main", "car", "0", 0.2), ("ramp", "late", "0", 0.2)])
    return ClassNet(name, "on_ramp", net, r, "ramp_0", "main_0")


def accel_ramp(d: Path, name: str, nodes: str, acc: str, *, ramp_lane: int) -> ClassNet:
    """The ramp continues as lane ``ramp_lane`` of the two-lane edge ``acc`` (``B -> C``).

    The main road ``A -> B`` goes on as the other lane and, after ``C``, as ``down``; the
    acceleration lane ends at ``C``.
    """
    main_lane = 1 - ramp_lane
    cons = (f'  <connection from="main" to="acc" fromLane="0" toLane="{main_lane}"/>\n'
            f'  <connection from="ramp" to="acc" fromLane="0" toLane="{ramp_lane}"/>\n'
            f'  <connection from="acc" to="down" fromLane="{main_lane}" toLane="0"/>\n')
    edges = (_edge("main", "A", "B", 1, 3) + _edge("ramp", "R", "B", 1, 1) + acc +
             _edge("down", "C", "D", 1, 3))
    net = _netconvert(d, name, nodes, edges, cons)
    r = _routes(d, {"main": "main acc down", "ramp": "ramp acc down"},
                [("main", "car", "0", 0.3), ("ramp", "late", "0", 0.2)])  # one-lane ramp
    return ClassNet(name, "on_ramp", net, r, f"acc_{ramp_lane}", f"acc_{main_lane}")


def zipper(d: Path, name: str, nodes: str, target: tuple[str, str], ending: tuple[str, str]
           ) -> ClassNet:
    """Two one-lane roads ``(edge, from node)`` into one at the ``zipper`` node ``B``.

    ``ending`` is the road that ends there, ``target`` the one the merged road continues;
    the road ``down`` goes on to ``C``.
    """
    (t_edge, t_node), (e_edge, e_node) = target, ending
    edges = (_edge(t_edge, t_node, "B", 1) + _edge(e_edge, e_node, "B", 1) +
             _edge("down", "B", "C", 1))
    net = _netconvert(d, name, nodes, edges)
    r = _routes(d, {t_edge[0]: f"{t_edge} down", e_edge[0]: f"{e_edge} down"},
                [(t_edge[0], "car", "0", 0.25), (e_edge[0], "late", "0", 0.25)])
    return ClassNet(name, "zipper", net, r, f"{e_edge}_0", f"{t_edge}_0")


def build(name: str, directory: Path) -> ClassNet:
    """Build network ``name`` (module docstring) into ``directory``."""
    d = directory
    d.mkdir(parents=True, exist_ok=True)
    straight = {"main": "up down"}
    if name == "lane_drop":
        net = _netconvert(d, name, STRAIGHT_NODES, _edge("up", "A", "B", 2) +
                          _edge("down", "B", "C", 1))
        r = _routes(d, straight, [("main", "car", "1", 0.3), ("main", "late", "0", 0.2)])
        return ClassNet(name, "lane_drop", net, r, "up_0", "up_1")
    if name == "lane_drop_left":
        net = _netconvert(d, name, STRAIGHT_NODES, _edge("up", "A", "B", 2) +
                          _edge("down", "B", "C", 1),
                          '  <connection from="up" to="down" fromLane="0" toLane="0"/>\n')
        r = _routes(d, straight, [("main", "car", "0", 0.3), ("main", "late", "1", 0.2)])
        return ClassNet(name, "lane_drop", net, r, "up_1", "up_0")
    if name == "squeeze":
        net = _netconvert(d, name, STRAIGHT_NODES, _edge("up", "A", "B", 2) +
                          _edge("down", "B", "C", 1),
                          '  <connection from="up" to="down" fromLane="0" toLane="0"/>\n'
                          '  <connection from="up" to="down" fromLane="1" toLane="0"/>\n')
        r = _routes(d, straight, [("main", "car", "1", 0.3), ("main", "late", "0", 0.2)])
        return ClassNet(name, "lane_drop", net, r, "up_0", "up_1")
    if name == "on_ramp":
        return on_ramp(d, name, RAMP_NODES + _node("C", 300, 0))
    if name == "on_ramp_accel":
        return accel_ramp(d, name, RAMP_NODES + _node("C", 80, 0) + _node("D", 300, 0),
                          _edge("acc", "B", "C", 2, 3), ramp_lane=0)
    if name == "zipper":
        nodes = (_node("L", -300, 40) + _node("R", -300, -40) + _node("B", 0, 0, "zipper") +
                 _node("C", 300, 0))
        return zipper(d, name, nodes, ("left", "L"), ("right", "R"))
    if name == "netgenerate":
        return _netgenerate(d)
    if name in ("ll_taper", "ll_zipper"):
        return _lanelet(name, d)
    raise ValueError(f"unknown network {name!r}")


def _netgenerate(d: Path) -> ClassNet:
    import sumolib

    grid = d / "grid.net.xml"
    subprocess.run([sumolib.checkBinary("netgenerate"), "--grid", "--grid.x-number", "3",
                    "--grid.y-number", "1", "--grid.x-length", "250", "--default.lanenumber",
                    "2", "--default.lanewidth", str(LANE), "--default.speed", str(SPEED),
                    "--no-turnarounds", "true", "-o", str(grid)],
                   check=True, capture_output=True)  # fmt: skip
    patch = d / "cut.edg.xml"
    patch.write_text('<edges>\n  <edge id="B0C0" numLanes="1"/>\n</edges>\n')
    net = d / "netgenerate.net.xml"
    subprocess.run([sumolib.checkBinary("netconvert"), "-s", str(grid), "-e", str(patch),
                    "--no-turnarounds", "true", "-o", str(net)],
                   check=True, capture_output=True)  # fmt: skip
    r = _routes(d, {"east": "A0B0 B0C0"}, [("east", "car", "0", 0.3),
                                             ("east", "late", "1", 0.2)])
    return ClassNet("netgenerate", "lane_drop", net, r, "A0B0_1", "A0B0_0")


def _lanelet(name: str, d: Path) -> ClassNet:
    from sumo_scenarios.lanelet2sumo import build_network
    from tests.sumo_scenarios.conftest import Lanelet, Way, write_lanelet_map

    x0, x1, x2 = 1000.0, 1300.0, 1500.0
    y0 = 950.0

    def xs(a: float, b: float, n: int) -> list[float]:
        return [a + (b - a) * i / (n - 1) for i in range(n)]

    if name == "ll_taper":
        taper = 40.0  # [m] the right lane narrows to nothing over its last 40 m

        def right(x: float) -> float:
            return y0 - LANE * min(1.0, max(0.0, (x1 - x) / taper))

        pts = xs(x0, x1 - taper, 27) + xs(x1 - taper, x1, 9)[1:]
        ways = [Way(1, [(x, right(x)) for x in pts], "solid"),
                Way(2, [(x, y0) for x in pts], "dashed"),
                Way(3, [(x, y0 + LANE) for x in pts], "solid"),
                Way(4, [(x, y0) for x in xs(x1, x2, 11)], "solid",
                    shared_nodes=[2 * 100 + len(pts) - 1]),
                Way(5, [(x, y0 + LANE) for x in xs(x1, x2, 11)], "solid",
                    shared_nodes=[3 * 100 + len(pts) - 1])]
        lanelets = [Lanelet(10, left=2, right=1), Lanelet(11, left=3, right=2),
                    Lanelet(12, left=5, right=4)]
        mp = write_lanelet_map(d / "ll_taper.osm", ways, lanelets)
        res = build_network(mp, d, name=name)
        r = _routes(d, {"main": "e10_11 e12"},
                    [("main", "car", "1", 0.3), ("main", "late", "0", 0.2)])
        return ClassNet(name, "lane_end", res.net, r, "e10_11_0", "e10_11_1", mp)
    # zipper: two one-lane roads 6 deg either side of the axis converge onto one lane's width
    ang = math.radians(6.0)
    join = 60.0  # [m] over which the two lanes close in

    def off(x: float) -> float:  # lateral offset of each branch's centre from the axis
        if x < x1 - join:
            return LANE / 2 + (x1 - join - x) * math.tan(ang)
        return LANE / 2 * (x1 - x) / join

    pts = xs(x0, x1 - join, 21) + xs(x1 - join, x1, 13)[1:]
    hw = LANE / 2
    end_r, end_l = 1 * 100 + len(pts) - 1, 4 * 100 + len(pts) - 1
    ways = [Way(1, [(x, y0 - off(x) - hw) for x in pts], "solid"),  # right branch, right
            Way(2, [(x, y0 - off(x) + hw) for x in pts], "solid", shared_nodes=[None] * (
                len(pts) - 1) + [end_l]),  # right branch, left bound: ends at the left end
            Way(3, [(x, y0 + off(x) - hw) for x in pts], "solid", shared_nodes=[None] * (
                len(pts) - 1) + [end_r]),  # left branch, right bound: ends at the right end
            Way(4, [(x, y0 + off(x) + hw) for x in pts], "solid"),  # left branch, left
            Way(5, [(x, y0 - hw) for x in xs(x1, x2, 11)], "solid", shared_nodes=[end_r]),
            Way(6, [(x, y0 + hw) for x in xs(x1, x2, 11)], "solid", shared_nodes=[end_l])]
    lanelets = [Lanelet(20, left=2, right=1), Lanelet(21, left=4, right=3),
                Lanelet(22, left=6, right=5)]
    mp = write_lanelet_map(d / "ll_zipper.osm", ways, lanelets)
    res = build_network(mp, d, name=name)
    r = _routes(d, {"l": "e21 e22", "r": "e20 e22"},
                [("l", "car", "0", 0.25), ("r", "late", "0", 0.25)])
    return ClassNet(name, "zipper", res.net, r, "e20_0", "e21_0", mp)


NAMES: tuple[str, ...] = ("lane_drop", "lane_drop_left", "squeeze", "on_ramp", "on_ramp_accel",
                          "zipper", "netgenerate", "ll_taper", "ll_zipper")


if __name__ == "__main__":
    out = Path(sys.argv[1])
    for n in NAMES:
        c = build(n, out / n)
        print(f"{n}: {c.net} {c.routes} merge {c.merge_id}")
