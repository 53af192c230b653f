"""SUMO plain-XML network description (nodes, edges with lane shapes, connections) and its writer.

The dataclasses mirror the subset of SUMO's plain-XML format (``*.nod.xml``, ``*.edg.xml``,
``*.con.xml``) that the Lanelet2 converter needs. Coordinates are metres in the network's own
frame (for INTERACTION maps: the dataset frame). Files are written atomically
(:func:`qlk.atomic.write_atomic`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from xml.sax.saxutils import quoteattr

from qlk.atomic import write_atomic

__all__ = [
    "PlainConnection",
    "PlainEdge",
    "PlainLane",
    "PlainNetwork",
    "PlainNode",
    "format_shape",
    "write_plain_xml",
]


def format_shape(points: tuple[tuple[float, float], ...]) -> str:
    """Format a polyline as SUMO's ``"x1,y1 x2,y2 ..."`` with centimetre precision."""
    return " ".join(f"{x:.2f},{y:.2f}" for x, y in points)


def _check_shape(name: str, points: tuple[tuple[float, float], ...]) -> None:
    if len(points) < 2:
        raise ValueError(f"{name}: a shape needs at least 2 points, got {len(points)}")


@dataclass(frozen=True)
class PlainNode:
    """A SUMO node (junction)."""

    id: str
    """Node id."""
    x: float
    """x position [m]."""
    y: float
    """y position [m]."""
    type: str = "priority"
    """SUMO node type."""

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("PlainNode.id: must not be empty")


@dataclass(frozen=True)
class PlainLane:
    """One lane of an edge; index 0 is the rightmost lane (SUMO convention)."""

    index: int
    """Lane index within its edge, 0 = rightmost."""
    shape: tuple[tuple[float, float], ...]
    """Centre line, points (x, y) [m] in driving direction."""
    width: float
    """Lane width [m]."""
    speed: float
    """Speed limit [m/s]."""
    change_left: bool = True
    """Whether lane changes to the left neighbour are allowed."""
    change_right: bool = True
    """Whether lane changes to the right neighbour are allowed."""
    params: tuple[tuple[str, str], ...] = ()
    """Generic ``<param key value>`` pairs kept in the .net.xml."""

    def __post_init__(self) -> None:
        if self.index < 0:
            raise ValueError(f"PlainLane.index: must be >= 0, got {self.index}")
        _check_shape("PlainLane.shape", self.shape)
        if not self.width > 0:
            raise ValueError(f"PlainLane.width: must be > 0 [m], got {self.width}")
        if not self.speed > 0:
            raise ValueError(f"PlainLane.speed: must be > 0 [m/s], got {self.speed}")


@dataclass(frozen=True)
class PlainEdge:
    """A SUMO edge: a cross-section of parallel lanes between two nodes."""

    id: str
    """Edge id."""
    from_node: str
    """Id of the start node."""
    to_node: str
    """Id of the end node."""
    shape: tuple[tuple[float, float], ...]
    """Centre line of the whole edge (``spreadType="center"``), points (x, y) [m]."""
    lanes: tuple[PlainLane, ...]
    """Lanes ordered by index (0 = rightmost)."""
    priority: int = 1
    """Edge priority."""

    def __post_init__(self) -> None:
        if not self.id:
            raise ValueError("PlainEdge.id: must not be empty")
        if self.from_node == self.to_node:
            raise ValueError(f"PlainEdge {self.id}: from_node equals to_node ({self.from_node})")
        _check_shape(f"PlainEdge {self.id}.shape", self.shape)
        if not self.lanes:
            raise ValueError(f"PlainEdge {self.id}.lanes: at least one lane is needed")
        if [lane.index for lane in self.lanes] != list(range(len(self.lanes))):
            raise ValueError(f"PlainEdge {self.id}.lanes: indices must be 0..n-1 in order")


@dataclass(frozen=True)
class PlainConnection:
    """A lane-to-lane connection across a node."""

    from_edge: str
    """Incoming edge id."""
    from_lane: int
    """Incoming lane index."""
    to_edge: str
    """Outgoing edge id."""
    to_lane: int
    """Outgoing lane index."""


@dataclass(frozen=True)
class PlainNetwork:
    """A complete plain-XML network."""

    nodes: tuple[PlainNode, ...]
    """All nodes."""
    edges: tuple[PlainEdge, ...]
    """All edges."""
    connections: tuple[PlainConnection, ...]
    """All lane-to-lane connections; lanes without one end there."""
    meta: dict[str, str] = field(default_factory=dict, compare=False)
    """Free-form notes written as an XML comment."""

    def __post_init__(self) -> None:
        node_ids = {n.id for n in self.nodes}
        if len(node_ids) != len(self.nodes):
            raise ValueError("PlainNetwork.nodes: duplicate node ids")
        edges = {e.id: e for e in self.edges}
        if len(edges) != len(self.edges):
            raise ValueError("PlainNetwork.edges: duplicate edge ids")
        for e in self.edges:
            for nid in (e.from_node, e.to_node):
                if nid not in node_ids:
                    raise ValueError(
                        f"PlainNetwork.edges: edge {e.id} refers to unknown node {nid}"
                    )
        for c in self.connections:
            for eid, lane in ((c.from_edge, c.from_lane), (c.to_edge, c.to_lane)):
                if eid not in edges:
                    raise ValueError(f"PlainNetwork.connections: unknown edge {eid}")
                if not 0 <= lane < len(edges[eid].lanes):
                    raise ValueError(f"PlainNetwork.connections: edge {eid} has no lane {lane}")
            if edges[c.from_edge].to_node != edges[c.to_edge].from_node:
                raise ValueError(
                    f"PlainNetwork.connections: {c.from_edge} -> {c.to_edge} do not share a node"
                )


def _header(root: str, meta: dict[str, str]) -> list[str]:
    lines = ['<?xml version="1.0" encoding="UTF-8"?>']
    if meta:
        body = "\n".join(f"  {k}: {v}".replace("--", "- -") for k, v in sorted(meta.items()))
        lines.append(f"<!--\n{body}\n-->")
    lines.append(f'<{root} version="1.20">')
    return lines


def _lane_xml(lane: PlainLane) -> list[str]:
    attrs = (
        f'index="{lane.index}" speed="{lane.speed:.2f}" width="{lane.width:.2f}" '
        f'shape="{format_shape(lane.shape)}"'
    )
    if not lane.change_left:
        attrs += ' changeLeft="emergency"'
    if not lane.change_right:
        attrs += ' changeRight="emergency"'
    if not lane.params:
        return [f"        <lane {attrs}/>"]
    out = [f"        <lane {attrs}>"]
    out += [f"            <param key={quoteattr(k)} value={quoteattr(v)}/>" for k, v in lane.params]
    out.append("        </lane>")
    return out


def write_plain_xml(net: PlainNetwork, prefix: Path) -> tuple[Path, Path, Path]:
    """Write ``<prefix>.nod.xml``, ``<prefix>.edg.xml`` and ``<prefix>.con.xml``.

    Args:
        net: The network.
        prefix: Path prefix, e.g. ``out/dr_chn_merging_zs``.

    Returns:
        The paths of the node, edge and connection files.
    """
    prefix = Path(prefix)
    nod = prefix.with_name(prefix.name + ".nod.xml")
    edg = prefix.with_name(prefix.name + ".edg.xml")
    con = prefix.with_name(prefix.name + ".con.xml")

    lines = _header("nodes", net.meta)
    for n in net.nodes:
        lines.append(
            f'    <node id={quoteattr(n.id)} x="{n.x:.2f}" y="{n.y:.2f}" type="{n.type}"/>'
        )
    lines.append("</nodes>")
    write_atomic(nod, "\n".join(lines) + "\n")

    lines = _header("edges", net.meta)
    for e in net.edges:
        lines.append(
            f"    <edge id={quoteattr(e.id)} from={quoteattr(e.from_node)} "
            f'to={quoteattr(e.to_node)} priority="{e.priority}" numLanes="{len(e.lanes)}" '
            f'spreadType="center" shape="{format_shape(e.shape)}">'
        )
        for lane in e.lanes:
            lines += _lane_xml(lane)
        lines.append("    </edge>")
    lines.append("</edges>")
    write_atomic(edg, "\n".join(lines) + "\n")

    lines = _header("connections", net.meta)
    for c in net.connections:
        lines.append(
            f"    <connection from={quoteattr(c.from_edge)} to={quoteattr(c.to_edge)} "
            f'fromLane="{c.from_lane}" toLane="{c.to_lane}"/>'
        )
    lines.append("</connections>")
    write_atomic(con, "\n".join(lines) + "\n")
    return nod, edg, con
