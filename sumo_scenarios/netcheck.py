"""Validate a SUMO network against the Lanelet2 map it was built from.

Checks (each lanelet is found through the ``lanelet`` param of its SUMO lane):

- every point of the lanelet's centre line as computed by lanelet2 lies within
  ``max_lateral`` [m] (lateral distance) of its SUMO lane's shape; points beyond the ends of the
  SUMO lane (which netconvert cuts back at junctions) are measured from the extended end segment;
- the SUMO lane width equals the lanelet's mean width within ``max_width_error`` [m]; the mean
  width is the arc-length average, along lanelet2's centre line, of the distance to the left bound
  plus the distance to the right bound;
- every lanelet without a successor in the map has a SUMO lane without outgoing connection,
  and every lanelet with one has a connection;
- counts of (normal) edges and lanes, and the lane drops (ending lanes beside continuing ones);
- no internal junction lane points against the lane it leads into
  (:func:`reversed_internal_lanes`; SUMO mirrors a car's lateral offset on such a lane).

Every failure names the lanelet, its SUMO lane and the place: the worst centre-line point
(x, y and its distance along the lanelet), the lanelet's extent and its width range for a
width failure, the lanelet's end for a connection failure.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sumo_scenarios.lanelet_map import (
    is_successor,
    load_lanelets,
    mean_width,
    width_profile,
)

__all__ = [
    "LaneletCheck",
    "NetCheck",
    "check_net",
    "lateral_distance",
    "polyline_distance",
    "reversed_internal_lanes",
]


def polyline_distance(p: np.ndarray, line: np.ndarray) -> float:
    """Euclidean distance from point ``p`` (2,) to polyline ``line`` (n, 2) [m]."""
    a, b = line[:-1], line[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum(np.einsum("ij,ij->i", ab, ab),
                                                                 1e-12), 0.0, 1.0)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def lateral_distance(p: np.ndarray, line: np.ndarray) -> float:
    """Lateral distance from ``p`` (2,) to polyline ``line`` (n, 2) [m].

    Like :func:`polyline_distance`, but a point before the start or after the end of the line is
    measured perpendicular to the extended first or last segment.
    """
    d = polyline_distance(p, line)
    for a, b in ((line[0], line[1]), (line[-1], line[-2])):
        ab = b - a
        if np.dot(p - a, ab) < 0:  # before the start (or after the end)
            n = np.hypot(*ab)
            d = min(d, abs(float(ab[0] * (p - a)[1] - ab[1] * (p - a)[0])) / max(n, 1e-12))
    return d


@dataclass(frozen=True)
class LaneletCheck:
    """Result for one lanelet."""

    lanelet: int
    """Lanelet id."""
    lane: str
    """SUMO lane id ('' if missing)."""
    max_lateral: float
    """Largest lateral distance of a lanelet2 centre-line point from the SUMO lane [m]."""
    map_width: float
    """Mean width in the map [m]."""
    sumo_width: float
    """Width of the SUMO lane [m]."""
    ends_in_map: bool
    """Whether the lanelet has no successor in the map."""
    has_outgoing: bool
    """Whether the SUMO lane has an outgoing connection."""
    worst: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """``(x, y, s)`` of the centre-line point farthest from the SUMO lane: map x/y [m] and
    its distance along the lanelet [m]."""
    start: tuple[float, float] = (0.0, 0.0)
    """First point ``(x, y)`` of the lanelet's centre line [m]."""
    end: tuple[float, float] = (0.0, 0.0)
    """Last point ``(x, y)`` of the lanelet's centre line [m]."""
    width_range: tuple[float, float] = (0.0, 0.0)
    """Smallest and largest width along the lanelet [m] (it narrows or widens in between)."""
    length: float = 0.0
    """Length of the lanelet's centre line [m]."""


@dataclass(frozen=True)
class NetCheck:
    """Result of :func:`check_net`."""

    lanelets: tuple[LaneletCheck, ...]
    """Per-lanelet results, sorted by lanelet id."""
    n_edges: int
    """Number of normal (non-internal) edges."""
    n_lanes: int
    """Number of lanes on normal edges."""
    ending_lanes: tuple[str, ...]
    """SUMO lanes with no outgoing connection while a lane of the same edge has one."""
    max_lateral: float
    """Tolerance used for the lateral distance [m]."""
    max_width_error: float
    """Tolerance used for widths [m]."""
    reversed_internal: tuple[str, ...] = ()
    """Internal junction lanes pointing against the lane they lead into."""

    @property
    def failures(self) -> tuple[str, ...]:
        """Human-readable failures; empty when the network passes."""
        out = [f"internal lane {lane}: points against the lane it leads into (SUMO mirrors a "
               f"car's lateral offset on it)" for lane in self.reversed_internal]  # fmt: skip
        for c in self.lanelets:
            extent = (f"from ({c.start[0]:.2f}, {c.start[1]:.2f}) to ({c.end[0]:.2f}, "
                      f"{c.end[1]:.2f})")
            if not c.lane:
                out.append(f"lanelet {c.lanelet}: no SUMO lane carries it ({extent})")
                continue
            if c.max_lateral > self.max_lateral:
                x, y, at = c.worst
                out.append(f"lanelet {c.lanelet} ({c.lane}): centre line {c.max_lateral:.3f} m "
                           f"off the SUMO lane (> {self.max_lateral} m) at ({x:.2f}, {y:.2f}), "
                           f"{at:.1f} m along the lanelet")
            if abs(c.map_width - c.sumo_width) > self.max_width_error:
                lo, hi = c.width_range
                out.append(f"lanelet {c.lanelet} ({c.lane}): width {c.sumo_width:.2f} m in SUMO, "
                           f"{c.map_width:.2f} m in the map (mean over its {c.length:.1f} m "
                           f"{extent}; {lo:.2f} to {hi:.2f} m along it; tolerance "
                           f"{self.max_width_error} m)")
            if c.ends_in_map == c.has_outgoing:
                what = "ends in the map but has" if c.ends_in_map else "continues but has no"
                out.append(f"lanelet {c.lanelet} ({c.lane}): {what} outgoing connection (its end "
                           f"({c.end[0]:.2f}, {c.end[1]:.2f}))")
        return tuple(out)

    @property
    def ok(self) -> bool:
        """Whether every check passed."""
        return not self.failures

    def summary(self) -> str:
        """Multi-line text report."""
        worst_lat = max(c.max_lateral for c in self.lanelets)
        worst_w = max(abs(c.map_width - c.sumo_width) for c in self.lanelets)
        lines = [
            f"edges: {self.n_edges}  lanes: {self.n_lanes}  lanelets: {len(self.lanelets)}",
            f"max lateral distance of centre-line points: {worst_lat:.3f} m "
            f"(tolerance {self.max_lateral} m)",
            f"max width error: {worst_w:.3f} m (tolerance {self.max_width_error} m)",
            f"ending lanes: {', '.join(self.ending_lanes) or 'none'}",
        ]
        lines += [f"FAIL {f}" for f in self.failures]
        lines.append("OK" if self.ok else f"{len(self.failures)} failures")
        return "\n".join(lines)


def check_net(
    net_path: str | Path,
    map_path: str | Path,
    *,
    max_lateral: float = 0.3,
    max_width_error: float = 0.1,
) -> NetCheck:
    """Compare a SUMO network with its Lanelet2 map (see the module docstring).

    Args:
        net_path: The ``.net.xml``.
        map_path: The Lanelet2 ``.osm``.
        max_lateral: Tolerance of the lateral distance [m].
        max_width_error: Tolerance of the width [m].

    Returns:
        The per-lanelet results and counts.

    Raises:
        ValueError: A file is missing or unreadable.
    """
    net_path = Path(net_path)
    if not net_path.is_file():
        raise ValueError(f"net {net_path}: no such file")
    lanelets = load_lanelets(map_path)
    import sumolib  # lazy

    net = sumolib.net.readNet(str(net_path), withInternal=False)
    by_lanelet: dict[int, Any] = {}
    n_lanes = 0
    ending: list[str] = []
    for edge in net.getEdges():
        lanes = edge.getLanes()
        n_lanes += len(lanes)
        outs = [bool(lane.getOutgoing()) for lane in lanes]
        for lane, out in zip(lanes, outs):
            if not out and any(outs):
                ending.append(lane.getID())
            ll = lane.getParam("lanelet")
            if ll is not None:
                by_lanelet[int(ll)] = lane
    results = []
    for g in lanelets:
        ends = not any(is_successor(g, b) for b in lanelets if b.id != g.id)
        lane = by_lanelet.get(g.id)
        c = g.centerline_l2
        s_along, widths = width_profile(g)
        place = dict(start=(float(c[0, 0]), float(c[0, 1])), end=(float(c[-1, 0]),
                     float(c[-1, 1])), width_range=(float(widths.min()), float(widths.max())),
                     length=float(s_along[-1]))  # fmt: skip
        if lane is None:
            results.append(LaneletCheck(g.id, "", float("inf"), mean_width(g), 0.0, ends, False,
                                        **place))  # type: ignore[arg-type]
            continue
        shape = np.asarray(lane.getShape(), dtype=float)
        lats = [lateral_distance(p, shape) for p in c]
        k = int(np.argmax(lats))
        results.append(
            LaneletCheck(
                lanelet=g.id,
                lane=lane.getID(),
                max_lateral=float(lats[k]),
                map_width=mean_width(g),
                sumo_width=float(lane.getWidth()),
                ends_in_map=ends,
                has_outgoing=bool(lane.getOutgoing()),
                worst=(float(c[k, 0]), float(c[k, 1]), float(s_along[k])),
                **place,  # type: ignore[arg-type]
            )
        )
    return NetCheck(
        lanelets=tuple(results),
        n_edges=len(net.getEdges()),
        n_lanes=n_lanes,
        ending_lanes=tuple(sorted(ending)),
        max_lateral=max_lateral,
        max_width_error=max_width_error,
        reversed_internal=reversed_internal_lanes(net_path),
    )


def reversed_internal_lanes(net_path: str | Path) -> tuple[str, ...]:
    """Internal junction lanes of a network whose direction is against their outgoing lane's.

    Such a lane (netconvert makes them, 0.1 m long, where an incoming lane ends past the
    outgoing lane's cut start) runs backwards: a car whose step ends on it is placed at its
    lateral offset from a centre line pointing the other way, mirrored sideways (traced on
    the shipped network before :data:`sumo_scenarios.lanelet2sumo.JUNCTION_GAP`: up to 5.7 m
    in one step, DEVELOPERS.md). Judged by the sign of the dot product of the internal lane's
    end-to-end vector and the first segment of the lane it leads into.
    """
    import sumolib  # lazy

    net = sumolib.net.readNet(str(net_path), withInternal=True)
    out = []
    for edge in net.getEdges(withInternal=True):
        if not edge.getID().startswith(":"):
            continue
        for lane in edge.getLanes():
            sh = lane.getShape()
            for conn in lane.getOutgoing():
                o = conn.getToLane().getShape()
                d = (sh[-1][0] - sh[0][0]) * (o[1][0] - o[0][0]) + (sh[-1][1] - sh[0][1]) * (
                    o[1][1] - o[0][1])  # fmt: skip
                if d < 0.0:
                    out.append(lane.getID())
                    break
    return tuple(sorted(out))
