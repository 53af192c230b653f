"""The ``plain_onramp`` scenario: an on-ramp with an acceleration lane, from plain XML.

A second shipped road of another merge class than DR_CHN_Merging_ZS (``on_ramp`` instead of
``lane_end``), made only with SUMO's own ``netconvert`` from plain XML written here, so it
also shows a user how to bring a road of their own. Geometry (SUMO x/y = the numbers below,
``--offset.disable-normalization``):

- ``main``: two lanes from (-500, 0) to the junction ``B`` at (0, 0);
- ``ramp``: one lane from (-300, -45) to ``B`` (about 8.5 deg to the main road), priority 1
  (the main road 3);
- ``accel``: three lanes from ``B`` to ``C`` at (60, 0); the ramp continues as its lane 0
  (the acceleration lane), the main road as lanes 1 and 2;
- ``down``: two lanes from ``C`` to (400, 0); ``accel_0`` has no connection, so it ends at
  ``C`` beside ``accel_1`` (the merge ``accel_0``, kind ``on_ramp``).

Lanes are 3.5 m wide; speed limits 80 km/h on the main road, 60 km/h on the ramp. Demand:
:func:`sumo_scenarios.demand.onramp_streams`.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from qlk.atomic import write_atomic

__all__ = [
    "CONNECTIONS",
    "EDGES",
    "NETCONVERT_OPTIONS",
    "NODES",
    "build_plain_onramp",
    "write_plain_onramp_scenario",
]

NODES = """<?xml version="1.0" encoding="UTF-8"?>
<nodes>
    <node id="A" x="-500.0" y="0.0"/>
    <node id="R" x="-300.0" y="-45.0"/>
    <node id="B" x="0.0" y="0.0" type="priority"/>
    <node id="C" x="60.0" y="0.0" type="priority"/>
    <node id="D" x="400.0" y="0.0"/>
</nodes>
"""
EDGES = """<?xml version="1.0" encoding="UTF-8"?>
<edges>
    <edge id="main" from="A" to="B" numLanes="2" speed="22.22" priority="3" width="3.5"/>
    <edge id="ramp" from="R" to="B" numLanes="1" speed="16.67" priority="1" width="3.5"/>
    <edge id="accel" from="B" to="C" numLanes="3" speed="22.22" priority="3" width="3.5"/>
    <edge id="down" from="C" to="D" numLanes="2" speed="22.22" priority="3" width="3.5"/>
</edges>
"""
CONNECTIONS = """<?xml version="1.0" encoding="UTF-8"?>
<connections>
    <connection from="main" to="accel" fromLane="0" toLane="1"/>
    <connection from="main" to="accel" fromLane="1" toLane="2"/>
    <connection from="ramp" to="accel" fromLane="0" toLane="0"/>
    <connection from="accel" to="down" fromLane="1" toLane="0"/>
    <connection from="accel" to="down" fromLane="2" toLane="1"/>
</connections>
"""
NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization", "true",
    "--no-turnarounds", "true",
)  # fmt: skip
"""netconvert options besides the input and output files."""


def build_plain_onramp(directory: str | Path, *, name: str = "plain_onramp") -> Path:
    """Write the plain XML into ``directory`` and run netconvert; return the ``.net.xml``.

    Raises:
        ValueError: netconvert failed (its message).
    """
    from sumo_scenarios.lanelet2sumo import netconvert_binary

    d = Path(directory)
    d.mkdir(parents=True, exist_ok=True)
    paths = [d / f"{name}.{ext}.xml" for ext in ("nod", "edg", "con")]
    for path, text in zip(paths, (NODES, EDGES, CONNECTIONS)):
        write_atomic(path, text)
    net = d / f"{name}.net.xml"
    tmp = d / f".{name}.net.xml.tmp"
    proc = subprocess.run(
        [netconvert_binary(), "--node-files", str(paths[0]), "--edge-files", str(paths[1]),
         "--connection-files", str(paths[2]), "--output-file", str(tmp), *NETCONVERT_OPTIONS],
        capture_output=True, text=True,
    )  # fmt: skip
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"netconvert failed for {name}: {proc.stderr.strip()[-2000:]}")
    tmp.replace(net)
    return net


def write_plain_onramp_scenario(*, seed: int = 0, end_s: float = 1800.0) -> int:
    """(Re)build the shipped ``plain_onramp`` files: network, routes, vTypes, ``.sumocfg``.

    Args:
        seed: Seed of the route file's departures.
        end_s: Last departure [s].

    Returns:
        Number of vehicles in the route file.
    """
    from sumo_scenarios.demand import scenario_streams, write_demand, write_sumocfg, write_vtypes
    from sumo_scenarios.registry import get

    sc = get("plain_onramp")
    build_plain_onramp(sc.directory, name=sc.name)
    routes, streams = scenario_streams(sc.name)
    n = write_demand(sc.routes, routes, streams, end_s=end_s, seed=seed)
    write_vtypes(sc.vtypes)
    write_sumocfg(sc.sumocfg, net=sc.net, routes=sc.routes, vtypes=sc.vtypes)
    return n
