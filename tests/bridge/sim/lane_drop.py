"""Test fixture: a tiny straight 2-lane road whose right lane ends (built with netconvert).

Geometry (no offset normalisation, so network x/y are the numbers below):
edge ``up`` runs from x = -300 to the junction at x = 0 with two 3.5 m lanes; lane
``up_0`` (right, y = -5.25) ends at x = -4 (netconvert cuts 4 m for the junction);
``up_1`` (y = -1.75) continues as ``down_0`` to x = 200. The merge frame of this road:
``s = x - X_END`` (0 at the end of the ending lane), ``lat = y - Y_ENDING`` (toward the
target lane positive).
"""

from __future__ import annotations

import subprocess
from dataclasses import dataclass
from pathlib import Path

X_END = -4.0  # [m] end of the ending lane up_0
Y_ENDING = -5.25  # [m] centre of the ending lane
Y_TARGET = -1.75  # [m] centre of the target lane
LANE_WIDTH = 3.5  # [m]
CAR_LENGTH = 4.5  # [m] length of every vType of the fixture's routes

NODES = """<nodes>
  <node id="A" x="-300" y="0"/>
  <node id="B" x="0" y="0"/>
  <node id="C" x="200" y="0"/>
</nodes>
"""
EDGES = """<edges>
  <edge id="up" from="A" to="B" numLanes="2" speed="15" width="3.5"/>
  <edge id="down" from="B" to="C" numLanes="1" speed="15" width="3.5"/>
</edges>
"""
CONNECTIONS = """<connections>
  <connection from="up" to="down" fromLane="1" toLane="0"/>
</connections>
"""
ROUTES = """<routes>
  <vType id="car" length="{length}" width="1.8" maxSpeed="15" lcAccelLat="2" maxSpeedLat="1"/>
  <vType id="late" length="{length}" width="1.8" maxSpeed="15" lcAccelLat="2" maxSpeedLat="1"
         lcStrategic="0.02" lcSpeedGain="0" lcCooperative="0.5"/>
  <vType id="qlk" length="{length}" width="1.8" maxSpeed="15" lcAccelLat="50" maxSpeedLat="5"/>
  <route id="main" edges="up down"/>
  {flows}
</routes>
"""
FLOW = ('<flow id="bg" type="car" route="main" begin="0" end="{end}" '
        'probability="{p}" departLane="1" departSpeed="max"/>')
FLOW_ENDING = ('<flow id="bge" type="late" route="main" begin="0" end="{end}" '
               'probability="{p}" departLane="0" departSpeed="8"/>')


@dataclass(frozen=True)
class StraightFrame:
    """Merge frame of the fixture road (mimics ``sumo_scenarios.merge_zone``)."""

    def to_merge_frame(self, x: float, y: float) -> tuple[float, float, str]:
        s = x - X_END
        lat = y - Y_ENDING
        lane = "up_0" if lat < LANE_WIDTH / 2 and s < 0 else ("up_1" if s < 0 else "down_0")
        return s, lat, lane

    def from_merge_frame(self, s: float, lat: float) -> tuple[float, float, float]:
        return s + X_END, lat + Y_ENDING, 0.0


@dataclass(frozen=True)
class LaneDrop:
    """Files of the built fixture and its SUMO command line."""

    net: Path
    routes: Path
    routes_empty: Path
    routes_both: Path
    """Traffic on both lanes (cars in the ending lane must merge: live pairs)."""

    def args(self, *, seed: int = 1, traffic: bool = True, both: bool = False) -> list[str]:
        routes = self.routes_both if both else (self.routes if traffic else self.routes_empty)
        return [
            "-n", str(self.net),
            "-r", str(routes),
            "--step-length", "0.5",
            "--lateral-resolution", "0.8",
            "--seed", str(seed),
            "--collision.action", "warn",
            "--no-step-log", "true",
            "--no-warnings", "true",
            "--duration-log.disable", "true",
        ]

    @property
    def frame(self) -> StraightFrame:
        return StraightFrame()


def build_lane_drop(directory: Path) -> LaneDrop:
    """Write the plain XML and run netconvert into ``directory``."""
    import sumolib

    directory.mkdir(parents=True, exist_ok=True)
    (directory / "n.nod.xml").write_text(NODES)
    (directory / "n.edg.xml").write_text(EDGES)
    (directory / "n.con.xml").write_text(CONNECTIONS)
    net = directory / "n.net.xml"
    subprocess.run(
        [sumolib.checkBinary("netconvert"), "--node-files", str(directory / "n.nod.xml"),
         "--edge-files", str(directory / "n.edg.xml"),
         "--connection-files", str(directory / "n.con.xml"),
         "--offset.disable-normalization", "true", "--no-turnarounds", "true",
         "-o", str(net)],
        check=True, capture_output=True,
    )
    routes = directory / "traffic.rou.xml"
    routes.write_text(ROUTES.format(length=CAR_LENGTH, flows=FLOW.format(end=3600, p=0.15)))
    empty = directory / "empty.rou.xml"
    empty.write_text(ROUTES.format(length=CAR_LENGTH, flows=""))
    both = directory / "both.rou.xml"
    both.write_text(ROUTES.format(
        length=CAR_LENGTH,
        flows=FLOW.format(end=3600, p=0.2) + "\n  " + FLOW_ENDING.format(end=3600, p=0.1)))
    return LaneDrop(net, routes, empty, both)
