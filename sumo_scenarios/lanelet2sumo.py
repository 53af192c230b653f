"""Lanelet2 -> SUMO converter (plain XML, then ``netconvert``).

Algorithm (generic, for any one-way Lanelet2 map such as the INTERACTION dataset's):

1. Lanelets that share a bound (same linestring, same direction) are lanes of one road
   cross-section; each maximal set of side-by-side lanelets becomes one SUMO edge, lanes ordered
   right to left (SUMO index 0 = rightmost). Edge id: ``e<right id>_<...>_<left id>``.
2. Lane shape = the lanelet's centre line as computed by lanelet2 (points inserted about 1 m
   apart); lane width = the mean distance between the left and right bound resampled at equal
   arc-length fractions. A SUMO lane has one width, so a lanelet that narrows or widens along
   its length gets its mean width. Where the bounds are curved and unevenly sampled, equal
   fractions pair points that do not face each other and that mean is too large; when it
   differs from the arc-length mean of the true width (distance to the left bound plus
   distance to the right bound along lanelet2's centre line,
   :func:`~sumo_scenarios.lanelet_map.mean_width`, the width ``net check`` compares) by more
   than :data:`WIDTH_AGREE`, the lane gets the latter (the build note lists these lanelets).
3. Successors (both bounds continue) become connections; the end of an edge and the starts of
   the edges its lanes continue into form one SUMO node. A lane with no successor inside the map
   ends: it gets no outgoing connection (a lane drop when its neighbours continue). Where
   lanelets of different edges continue into the same lanelet (two roads converge into one
   lane), the node is a SUMO ``zipper`` junction (cars of both roads take turns); every other
   node is ``priority``.
4. Line types: a dashed shared bound allows lane changes, any other type forbids them (SUMO's
   ``changeLeft`` / ``changeRight``, only class ``emergency`` allowed).
5. Each lane carries ``<param key="lanelet" value="<id>"/>``, so checks can map lanes back.
6. ``netconvert --offset.disable-normalization``: SUMO x/y equal map x/y.
"""

from __future__ import annotations

import subprocess
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qlk.atomic import write_atomic
from sumo_scenarios.lanelet_map import (
    SAMPLE_SPACING,
    LaneletGeom,
    is_left_neighbour,
    is_successor,
    load_lanelets,
    mean_width,
    resample_bounds,
)
from sumo_scenarios.plainxml import (
    PlainConnection,
    PlainEdge,
    PlainLane,
    PlainNetwork,
    PlainNode,
    write_plain_xml,
)

__all__ = [
    "NETCONVERT_OPTIONS",
    "WIDTH_AGREE",
    "BuildResult",
    "build_network",
    "build_plain_network",
    "densify",
    "netconvert_binary",
    "pull_back",
    "sumo_version",
    "trim_end",
]

NETCONVERT_OPTIONS: tuple[str, ...] = (
    "--offset.disable-normalization",
    "true",
    "--no-turnarounds",
    "true",
    "--default.junctions.radius",
    "0",
    "--junctions.corner-detail",
    "0",
)
"""Options passed to netconvert besides the input and output files.

A junction radius of 0 and no corner smoothing keep netconvert from cutting the (short)
lanelet lanes back at every junction: with the defaults (radius 4 m) lanes lose up to 3 m
at each end and the centre lines of tapering lanes move up to 0.3 m.
"""


WIDTH_AGREE = 0.08  # [m] equal-fraction mean trusted within this of the true mean (check: 0.1)
JUNCTION_GAP = 0.2  # [m] a lane that continues ends this far before its successor starts


def pull_back(line: np.ndarray, gap: float) -> np.ndarray:
    """``line`` ``[n, 2]`` with its last point moved ``gap`` [m] back along its last segment.

    Lanelets that continue share their boundary, so a lane's centre line ends exactly where
    its successor's starts. From such lanes (and the junction radius 0 of
    :data:`NETCONVERT_OPTIONS`) netconvert made internal junction lanes of its minimal length
    0.1 m that point backwards, from the incoming lane's end back to the outgoing lane's
    cut start (13 of the shipped network's 42): SUMO placed a car ending a step on one at its
    lateral offset mirrored, up to 5.7 m sideways in one step (DEVELOPERS.md). Ending every
    lane of an edge that continues ``gap`` before the junction (a lane that drops there too:
    the junction's shape reaches to its end) gives every internal lane a forward direction
    (checked by :func:`sumo_scenarios.netcheck.reversed_internal_lanes`). The segment keeps
    at least 5 cm.
    """
    out = np.array(line, dtype=np.float64, copy=True)
    seg = out[-1] - out[-2]
    length = float(np.hypot(*seg))
    out[-1] = out[-2] + seg * (max(length - gap, 0.05) / length)
    return out


def trim_end(line: np.ndarray, gap: float) -> np.ndarray:
    """``line`` ``[n, 2]`` without the points closer than ``2 * gap`` [m] before its end.

    Lanelet2 centre lines often end in a segment of a few centimetres (bounds with nearly
    coincident last points); :func:`pull_back` can move such an end back by only a few
    millimetres, and netconvert then makes an internal lane pointing backwards. Dropping
    those points first makes the last segment long enough for the full ``gap``; the first
    point is always kept.
    """
    arc_to_end = np.hypot(*(line - line[-1]).T)
    keep = np.concatenate([[True], arc_to_end[1:-1] >= 2.0 * gap, [True]])
    return np.asarray(line[keep], dtype=np.float64)


def lane_width(ll: LaneletGeom) -> tuple[float, bool]:
    """SUMO width [m] of a lanelet's lane (module docstring) and whether it is the true mean."""
    _, width = resample_bounds(ll.left, ll.right)
    paired, true = float(np.mean(width)), mean_width(ll)
    if abs(paired - true) > WIDTH_AGREE:
        return true, True
    return paired, False


def netconvert_binary() -> str:
    """Path of the ``netconvert`` binary of the installed ``eclipse-sumo`` package."""
    import os

    import sumo  # lazy: never look SUMO up at import time

    path = os.path.join(sumo.SUMO_HOME, "bin", "netconvert")
    if not os.path.exists(path):
        raise FileNotFoundError(f"netconvert not found at {path} (eclipse-sumo installed?)")
    return path


def sumo_version() -> str:
    """Version line of the installed netconvert, e.g. ``Eclipse SUMO netconvert Version 1.28.0``."""
    out = subprocess.run(
        [netconvert_binary(), "--version"], capture_output=True, text=True, check=True
    ).stdout
    return out.splitlines()[0].strip() if out else "unknown"


def densify(line: np.ndarray, *, spacing: float = SAMPLE_SPACING) -> np.ndarray:
    """Insert points on a polyline ``line[i] = (x, y)`` so that they are at most ``spacing`` apart.

    The geometry is unchanged (new points lie on the segments); shape (m, 2) [m].
    """
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:]):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / spacing)))
        t = np.arange(1, k + 1)[:, None] / k
        out.append(a + t * (b - a))
    return np.concatenate(out)


def _cross_sections(lanelets: Sequence[LaneletGeom]) -> list[list[LaneletGeom]]:
    """Group side-by-side lanelets into cross-sections ordered right to left."""
    left_of: dict[int, LaneletGeom] = {}
    right_of: dict[int, LaneletGeom] = {}
    for a in lanelets:
        lefts = [b for b in lanelets if b.id != a.id and is_left_neighbour(a, b)]
        if len(lefts) > 1:
            ids = ", ".join(str(b.id) for b in lefts)
            raise ValueError(
                f"lanelets {a.id}, {ids}: cannot be made into edges: "
                f"lanelet {a.id} has several left neighbours"
            )
        if lefts:
            b = lefts[0]
            if b.id in right_of:
                raise ValueError(
                    f"lanelets {right_of[b.id].id}, {a.id}, {b.id}: cannot be made into edges: "
                    f"lanelet {b.id} has several right neighbours"
                )
            left_of[a.id], right_of[b.id] = b, a
    groups: list[list[LaneletGeom]] = []
    seen: set[int] = set()
    for a in lanelets:
        if a.id in right_of:
            continue
        group = [a]
        while group[-1].id in left_of:
            group.append(left_of[group[-1].id])
        seen.update(g.id for g in group)
        groups.append(group)
    rest = sorted(g.id for g in lanelets if g.id not in seen)
    if rest:
        raise ValueError(
            f"lanelets {', '.join(map(str, rest))}: cannot be made into edges: "
            "their neighbour relation is circular"
        )
    return groups


class _UnionFind:
    def __init__(self) -> None:
        self.parent: dict[tuple[str, int], tuple[str, int]] = {}

    def find(self, k: tuple[str, int]) -> tuple[str, int]:
        self.parent.setdefault(k, k)
        while self.parent[k] != k:
            self.parent[k] = self.parent[self.parent[k]]
            k = self.parent[k]
        return k

    def union(self, a: tuple[str, int], b: tuple[str, int]) -> None:
        ra, rb = self.find(a), self.find(b)
        if ra != rb:
            self.parent[max(ra, rb)] = min(ra, rb)


def build_plain_network(
    lanelets: Sequence[LaneletGeom], *, meta: dict[str, str] | None = None
) -> PlainNetwork:
    """Turn lanelets into a SUMO plain-XML network (see the module docstring).

    Args:
        lanelets: The map's lanelets (from :func:`~sumo_scenarios.lanelet_map.load_lanelets`).
        meta: Notes written as a comment into the plain-XML files.

    Returns:
        The network.

    Raises:
        ValueError: No lanelets, or lanelets that cannot be made into edges (ids named).
    """
    if not lanelets:
        raise ValueError("lanelets: the map has no lanelets")
    groups = _cross_sections(lanelets)
    where: dict[int, tuple[int, int]] = {}  # lanelet id -> (group index, lane index)
    for gi, group in enumerate(groups):
        for li, ll in enumerate(group):
            where[ll.id] = (gi, li)
    succ = {a.id: [b for b in lanelets if b.id != a.id and is_successor(a, b)] for a in lanelets}

    uf = _junctions(lanelets, groups, where, succ)
    nodes, node_id = _plain_nodes(lanelets, groups, where, succ, uf)
    edge_ids = ["e" + "_".join(str(ll.id) for ll in group) for group in groups]
    edges = [
        _plain_edge(group, edge_ids[gi], node_id[uf.find(("start", gi))],
                    node_id[uf.find(("end", gi))], succ)
        for gi, group in enumerate(groups)
    ]  # fmt: skip
    connections = tuple(
        PlainConnection(edge_ids[where[a.id][0]], where[a.id][1], edge_ids[where[b.id][0]],
                        where[b.id][1])
        for a in lanelets
        for b in succ[a.id]
    )
    return PlainNetwork(nodes=nodes, edges=tuple(edges), connections=connections,
                        meta=dict(meta or {}))



_Succ = dict[int, list[LaneletGeom]]
"""Lanelet id -> the lanelets that continue it."""


def _junctions(
    lanelets: Sequence[LaneletGeom],
    groups: list[list[LaneletGeom]],
    where: dict[int, tuple[int, int]],
    succ: _Succ,
) -> _UnionFind:
    """The junctions: ends of cross-sections joined where a lanelet continues into another.

    Raises:
        ValueError: a cross-section whose chain starts and ends at the same junction.
    """
    uf = _UnionFind()
    for gi in range(len(groups)):
        uf.find(("start", gi))
        uf.find(("end", gi))
    for a in lanelets:
        for b in succ[a.id]:
            uf.union(("end", where[a.id][0]), ("start", where[b.id][0]))
    for gi, group in enumerate(groups):
        if uf.find(("start", gi)) == uf.find(("end", gi)):
            ids = ", ".join(str(g.id) for g in group)
            raise ValueError(
                f"lanelets {ids}: cannot be made into edges: the chain starts and ends at the "
                "same junction (a loop of successors)"
            )
    return uf


def _plain_nodes(
    lanelets: Sequence[LaneletGeom],
    groups: list[list[LaneletGeom]],
    where: dict[int, tuple[int, int]],
    succ: _Succ,
    uf: _UnionFind,
) -> tuple[tuple[PlainNode, ...], dict[tuple[str, int], str]]:
    """The nodes (at the mean of the lane end points that meet there) and junction -> id.

    A junction where lanelets of different cross-sections continue into the same lanelet is
    a zipper node.
    """
    node_pts: dict[tuple[str, int], list[np.ndarray]] = {}
    for gi, group in enumerate(groups):
        for ll in group:
            c = ll.centerline_l2
            node_pts.setdefault(uf.find(("start", gi)), []).append(c[0])
            node_pts.setdefault(uf.find(("end", gi)), []).append(c[-1])
    roots = sorted(node_pts, key=lambda k: (k[1], k[0]))
    node_id = {r: f"n{i}" for i, r in enumerate(roots)}
    centres = {r: np.mean(node_pts[r], axis=0) for r in roots}
    into: dict[int, set[int]] = {}
    for a in lanelets:
        for b in succ[a.id]:
            into.setdefault(b.id, set()).add(where[a.id][0])
    zipper = {uf.find(("start", where[b][0])) for b, groups in into.items() if len(groups) > 1}
    nodes = tuple(
        PlainNode(node_id[r], float(centres[r][0]), float(centres[r][1]),
                  "zipper" if r in zipper else "priority")
        for r in roots
    )
    return nodes, node_id


def _plain_edge(
    group: list[LaneletGeom], edge_id: str, from_node: str, to_node: str, succ: _Succ
) -> PlainEdge:
    """The edge of one cross-section (lanes right to left), pulled back before a junction."""
    lanes = []
    continues = any(succ[ll.id] for ll in group)  # its lanes end at a junction
    for li, ll in enumerate(group):
        width, _ = lane_width(ll)
        center = densify(ll.centerline_l2)
        if continues:
            center = pull_back(trim_end(center, JUNCTION_GAP), JUNCTION_GAP)
        lanes.append(
            PlainLane(
                index=li,
                shape=tuple((float(x), float(y)) for x, y in center),
                width=width,
                speed=ll.speed,
                change_left=li == len(group) - 1 or ll.left_dashed,
                change_right=li == 0 or ll.right_dashed,
                params=(("lanelet", str(ll.id)),),
            )
        )
    outer, _ = resample_bounds(group[-1].left, group[0].right)
    if continues:
        outer = pull_back(trim_end(outer, JUNCTION_GAP), JUNCTION_GAP)
    return PlainEdge(
        id=edge_id,
        from_node=from_node,
        to_node=to_node,
        shape=tuple((float(x), float(y)) for x, y in outer),
        lanes=tuple(lanes),
    )

@dataclass(frozen=True)
class BuildResult:
    """What :func:`build_network` wrote."""

    net: Path
    """The SUMO network ``<out>/<name>.net.xml``."""
    plain: tuple[Path, Path, Path]
    """The plain-XML node, edge and connection files."""
    note: Path
    """``<out>/<name>.build.md``: how the network was made."""
    n_edges: int
    """Number of (normal) edges."""
    n_lanes: int
    """Number of lanes."""
    ending_lanes: tuple[str, ...]
    """Lanes without an outgoing connection whose edge has a lane that continues (lane drops)."""


def build_network(
    map_path: str | Path,
    out_dir: str | Path,
    *,
    name: str | None = None,
    command: str | None = None,
    netconvert_options: Sequence[str] = NETCONVERT_OPTIONS,
) -> BuildResult:
    """Convert a Lanelet2 map into ``<out_dir>/<name>.net.xml`` (plus plain XML and a note).

    Args:
        map_path: The Lanelet2 ``.osm`` map.
        out_dir: Output directory (created if needed).
        name: Base name of the outputs; default the map's file stem.
        command: The command line to record in the note (default: the Python call).
        netconvert_options: Options for netconvert besides input and output files.

    Returns:
        The written paths and counts.

    Raises:
        ValueError: Bad map (see :func:`~sumo_scenarios.lanelet_map.load_lanelets` and
            :func:`build_plain_network`) or netconvert failure.
    """
    map_path, out_dir = Path(map_path), Path(out_dir)
    name = name or map_path.stem
    lanelets = load_lanelets(map_path)
    version = sumo_version()
    meta = {"generator": "qlk-sumo sumo_scenarios.lanelet2sumo", "map": map_path.name,
            "sumo": version}
    plain = build_plain_network(lanelets, meta=meta)
    out_dir.mkdir(parents=True, exist_ok=True)
    nod, edg, con = write_plain_xml(plain, out_dir / name)
    net = out_dir / f"{name}.net.xml"
    stderr = _netconvert(map_path, (nod, edg, con), net, netconvert_options)
    ending = _ending_lanes(plain)
    true_width = [str(ll.id) for ll in lanelets if lane_width(ll)[1]]
    note = out_dir / f"{name}.build.md"
    call = command or f"sumo_scenarios.build_network({map_path.name!r}, out, name={name!r})"
    warnings = [ln for ln in stderr.splitlines() if ln.strip()]
    write_atomic(
        note,
        "\n".join(
            [
                f"# {name}: how this network was made",
                "",
                f"- source map: `{map_path.name}` (Lanelet2, loaded with lanelet2's "
                "UtmProjector, origin lat/lon 0/0: the INTERACTION dataset frame)",
                f"- command: `{call}`",
                f"- converter: `sumo_scenarios.lanelet2sumo` -> `{nod.name}`, `{edg.name}`, "
                f"`{con.name}`",
                f"- netconvert: {version}",
                f"- netconvert options: `{' '.join(netconvert_options)}`",
                f"- {len(plain.edges)} edges, {sum(len(e.lanes) for e in plain.edges)} lanes, "
                f"{len(plain.nodes)} nodes, {len(plain.connections)} connections",
                f"- ending lanes (lane drops): {', '.join(ending) or 'none'}",
                "- lanelets whose lane width is the true mean width (equal-fraction pairing "
                f"off by more than {WIDTH_AGREE} m): {', '.join(true_width) or 'none'}",
                f"- netconvert warnings: {len(warnings)}",
                *[f"  - `{w}`" for w in warnings[:20]],
                "",
            ]
        ),
    )
    return BuildResult(
        net=net,
        plain=(nod, edg, con),
        note=note,
        n_edges=len(plain.edges),
        n_lanes=sum(len(e.lanes) for e in plain.edges),
        ending_lanes=ending,
    )


def _netconvert(
    map_path: Path, plain: tuple[Path, Path, Path], net: Path, options: Sequence[str]
) -> str:
    """Run netconvert on the plain-XML files into ``net`` (renamed into place when done).

    Returns:
        netconvert's standard error (its warnings).

    Raises:
        ValueError: netconvert failed (its message).
    """
    nod, edg, con = plain
    tmp = net.parent / f".{net.name}.tmp"
    args = [
        netconvert_binary(),
        "--node-files", str(nod),
        "--edge-files", str(edg),
        "--connection-files", str(con),
        "--output-file", str(tmp),
        *options,
    ]
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode != 0:
        tmp.unlink(missing_ok=True)
        raise ValueError(f"netconvert failed for map {map_path}: {proc.stderr.strip()[-2000:]}")
    tmp.replace(net)
    return proc.stderr


def _ending_lanes(plain: PlainNetwork) -> tuple[str, ...]:
    """Lanes without an outgoing connection whose edge has a lane that continues."""
    has_out = {(c.from_edge, c.from_lane) for c in plain.connections}
    return tuple(
        f"{e.id}_{lane.index}"
        for e in plain.edges
        for lane in e.lanes
        if (e.id, lane.index) not in has_out and any((e.id, k) in has_out
                                                      for k in range(len(e.lanes)))
    )
