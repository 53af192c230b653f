"""Forced merges of any SUMO network: detection and classification (sumolib).

A *merge* is a lane whose cars must move into another lane: the *ending lane* (a chain of
SUMO lanes, upstream to downstream, its last lane the one that ends) and the *target lane*
(a chain of SUMO lanes that carries on past the end of the ending lane). Only lanes that
allow class ``passenger`` take part (sidewalks and bicycle lanes of OpenStreetMap networks
end everywhere). Two situations are found:

1. **A lane without a successor beside one that continues** (the same edge). The target is
   its left neighbour, or its right one when only that continues. Kinds:

   - ``on_ramp`` when the ending lane, where it first runs beside the target lane, is fed
     from another edge than the target lane (an acceleration lane: the ramp's lane
     continues beside the main road and ends);
   - ``lane_end`` when the lane ends *inside* the road cross-section: its last SUMO lane is
     narrower than 0.8 of the target lane (a taper, as lanelet maps draw it) or its end
     lies more than a quarter of the lane spacing closer to the target lane than the lane
     does upstream;
   - ``lane_drop`` otherwise: the lane runs at full width to the node where the next edge
     has one lane less (netconvert's own lane drop, or plain XML with explicit
     connections).

2. **Converging connections**: two or more lanes connected straight on (direction ``s``,
   ``R`` or ``L``, no turns) into the same lane. Kinds:

   - ``lane_drop`` when the lanes belong to one edge (two lanes squeezed into one);
   - ``on_ramp`` when they belong to different edges of different rank, the lower one
     ending: rank = (edge priority, number of lanes of the edge); which link SUMO makes
     major at a priority junction of equal roads (by angle) does not count;
   - ``zipper`` when the ranks are equal (netconvert's ``zipper`` junctions, or two roads
     of equal priority); the ending lane is then the one that turns more into the joint
     lane (a road joining a straight one at an angle, from either side) when the two turns
     differ by more than :data:`ZIPPER_TURN`, else the one on the right in the driving
     direction (a fixed rule, so that the id is stable).

The ending lane is extended upstream through unique predecessors that lead only into it;
the target lane upstream through its straight (or only) predecessors until it is at least
:data:`TARGET_MARGIN` longer than the ending lane, and downstream through straight
successors. A merge's id is the SUMO id of the last ending lane: stable as long as the
network is, and unique (a lane ends at most one merge).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

__all__ = ["KINDS", "Merge", "find_merges", "read_net", "via_lanes"]

KINDS: tuple[str, ...] = ("lane_end", "lane_drop", "on_ramp", "zipper")
"""The merge kinds (module docstring)."""
TAPER_WIDTH = 0.8  # [-] last ending lane narrower than this fraction of the target: a taper
TAPER_SHIFT = 0.25  # [-] lane end closer to the target by this fraction of the spacing: a taper
TARGET_MARGIN = 20.0  # [m] the target chain reaches this far upstream of the ending chain
STRAIGHT = ("s", "R", "L")  # link directions that count as going on (no turns)
MAJOR_STATES = ("M", "=", "Z", "O", "G", "g")
ZIPPER_TURN = math.radians(5.0)  # [rad] roads of a zipper whose turns differ more: not a tie


@dataclass(frozen=True)
class Merge:
    """One forced merge of a SUMO network (module docstring)."""

    id: str
    """Stable id: the SUMO id of the last ending lane."""
    kind: str
    """One of :data:`KINDS`."""
    ending_lanes: tuple[str, ...]
    """SUMO lanes of the ending lane, upstream to downstream."""
    target_lanes: tuple[str, ...]
    """SUMO lanes of the target lane, upstream to downstream."""
    target_lane: str
    """The lane of ``target_lanes`` beside (or joined by) the last ending lane at its end."""
    lane_end: tuple[float, float]
    """End ``(x, y)`` [m] of the last ending lane's shape."""
    length_m: float
    """Length of the ending lane chain [m]."""
    side: int
    """+1: the target lane lies to the left of the ending lane (driving direction); -1: right."""

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"Merge {self.id}.kind: expected one of {KINDS}, got {self.kind!r}")
        if not self.ending_lanes or not self.target_lanes:
            raise ValueError(f"Merge {self.id}: ending_lanes and target_lanes must not be empty")
        if self.target_lane not in self.target_lanes:
            raise ValueError(f"Merge {self.id}.target_lane: not one of target_lanes")
        if self.side not in (1, -1):
            raise ValueError(f"Merge {self.id}.side: expected +1 or -1, got {self.side}")
        if not (self.length_m > 0 and math.isfinite(self.length_m)):
            raise ValueError(f"Merge {self.id}.length_m: expected > 0 [m], got {self.length_m}")

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dictionary (``qlk-sumo net merges --json``)."""
        return {
            "id": self.id,
            "kind": self.kind,
            "ending_lane": self.ending_lanes[-1],
            "target_lane": self.target_lane,
            "ending_lanes": list(self.ending_lanes),
            "target_lanes": list(self.target_lanes),
            "x": round(self.lane_end[0], 3),
            "y": round(self.lane_end[1], 3),
            "length_m": round(self.length_m, 3),
            "side": "left" if self.side > 0 else "right",
        }

    def line(self) -> str:
        """One line of ``qlk-sumo net merges``."""
        return (f"{self.id}  {self.kind:<9}  at ({self.lane_end[0]:.2f}, {self.lane_end[1]:.2f})"
                f"  length {self.length_m:.1f} m  target {self.target_lane}")


def read_net(net_path: str | Path, *, internal: bool = False) -> Any:
    """Read a SUMO network with sumolib (with junction-internal lanes if ``internal``).

    Raises:
        ValueError: No such file, or sumolib cannot read it.
    """
    net_path = Path(net_path)
    if not net_path.is_file():
        raise ValueError(f"net {net_path}: no such file")
    import sumolib  # lazy

    try:
        return sumolib.net.readNet(str(net_path), withInternal=internal)
    except Exception as exc:  # sumolib raises xml.sax / KeyError / ... on bad files
        raise ValueError(f"net {net_path}: sumolib cannot read it: {exc}") from exc


def _car(lane: Any) -> bool:
    return bool(lane.allows("passenger")) and not lane.getID().startswith(":")


def _succ(lane: Any) -> list[Any]:
    return [c for c in lane.getOutgoing() if _car(c.getToLane())]


def _pred(lane: Any) -> list[Any]:
    return [c for c in lane.getIncomingConnections() if _car(c.getFromLane())]


def via_lanes(net: Any, lane: Any, to_lane: Any) -> list[Any]:
    """The junction-internal lanes from ``lane`` to ``to_lane`` of a sumolib ``net``.

    Returns ``[]`` when the net was read without internal lanes (or has none).
    """
    out: list[Any] = []
    link = next((c for c in lane.getOutgoing() if c.getToLane() == to_lane), None)
    while link is not None and link.getViaLaneID():
        try:
            via = net.getLane(link.getViaLaneID())
        except KeyError:  # read without internal lanes
            break
        if via in out:
            break
        out.append(via)
        link = next(iter(via.getOutgoing()), None)
    return out


def _length(lanes: list[Any]) -> float:
    return float(sum(lane.getLength() for lane in lanes))


def _ending_chain(last: Any) -> list[Any]:
    """The ending lane upstream: unique predecessors that lead only into it."""
    chain = [last]
    while True:
        inc = _pred(chain[0])
        if len(inc) != 1:
            break
        lane = inc[0].getFromLane()
        if len(_succ(lane)) != 1 or lane in chain:
            break
        chain.insert(0, lane)
    return chain


def _best_link(links: list[Any]) -> Any | None:
    """The straight-on link among ``links`` (straight first, then major), or None."""
    links = [c for c in links if c.getDirection() in STRAIGHT]
    if not links:
        return None
    return min(links, key=lambda c: (c.getDirection() != "s",
                                     c.getState() not in MAJOR_STATES))


def _target_chain(start: list[Any], reach: float) -> list[Any]:
    """Extend ``start`` (upstream to downstream) upstream to ``reach`` [m] and downstream."""
    chain = list(start)
    while _length(chain) < reach:
        link = _best_link(_pred(chain[0]))
        if link is None or link.getFromLane() in chain:
            break
        chain.insert(0, link.getFromLane())
    while True:
        link = _best_link(_succ(chain[-1]))
        if link is None or link.getToLane() in chain:
            break
        chain.append(link.getToLane())
    return chain


def _xy(lane: Any, k: int) -> np.ndarray:
    return np.asarray(lane.getShape()[k], dtype=float)


def _lateral(p: np.ndarray, lane: Any) -> float:
    """Distance [m] of point ``p`` from a lane's centre line."""
    sh = np.asarray(lane.getShape(), dtype=float)
    a, b = sh[:-1], sh[1:]
    ab = b - a
    t = np.clip(np.einsum("ij,ij->i", p - a, ab) / np.maximum((ab**2).sum(1), 1e-12), 0, 1)
    return float(np.min(np.hypot(*(a + t[:, None] * ab - p).T)))


def _is_taper(end: Any, target: Any) -> bool:
    if end.getWidth() < TAPER_WIDTH * target.getWidth():
        return True
    sh = np.asarray(end.getShape(), dtype=float)
    spacing = float(np.median([_lateral(p, target) for p in sh]))
    return _lateral(sh[-1], target) < (1.0 - TAPER_SHIFT) * spacing


def _from_edge(lane: Any) -> set[str]:
    return {c.getFrom().getID() for c in _pred(lane)}


def _lane_without_successor(end: Any, target: Any, side: int) -> Merge:
    ending = _ending_chain(end)
    # the ending lane where it first runs beside a lane on the target side, and that lane
    beside = next(lane for lane in ending
                  if 0 <= lane.getIndex() + side < lane.getEdge().getLaneNumber())
    first = beside.getEdge().getLanes()[beside.getIndex() + side]
    fed_e, fed_t = _from_edge(beside), _from_edge(first)
    if fed_e and fed_t and not fed_e & fed_t:
        kind = "on_ramp"
    elif _is_taper(end, target):
        kind = "lane_end"
    else:
        kind = "lane_drop"
    return _merge(kind, ending, target, side)


def _merge(kind: str, ending: list[Any], target_lane: Any, side: int) -> Merge:
    end = ending[-1]
    p = _xy(end, -1)
    target = _target_chain([target_lane], _length(ending) + TARGET_MARGIN)
    return Merge(id=end.getID(), kind=kind, ending_lanes=tuple(lane.getID() for lane in ending),
                 target_lanes=tuple(lane.getID() for lane in target),
                 target_lane=target_lane.getID(),
                 lane_end=(float(p[0]), float(p[1])), length_m=_length(ending), side=side)


def _rank(link: Any) -> tuple[int, int]:
    edge = link.getFrom()
    return (int(edge.getPriority()), int(edge.getLaneNumber()))


def _right_of(a: Any, b: Any, to_lane: Any) -> bool:
    """Whether lane ``a`` ends to the right of lane ``b`` (seen along ``to_lane``)."""
    sh = np.asarray(to_lane.getShape(), dtype=float)
    d = sh[min(1, len(sh) - 1)] - sh[0]
    w = _xy(a, -1) - _xy(b, -1)
    return float(d[0] * w[1] - d[1] * w[0]) < 0.0


def _turn(lane: Any, to_lane: Any) -> float:
    """Angle [rad] between the last segment of ``lane`` and the first one of ``to_lane``."""
    a = np.asarray(lane.getShape()[-2:], dtype=float)
    b = np.asarray(to_lane.getShape()[:2], dtype=float)
    da, db = a[1] - a[0], b[1] - b[0]
    return abs(math.atan2(float(da[0] * db[1] - da[1] * db[0]), float(np.dot(da, db))))


def _converging(to_lane: Any, links: list[Any]) -> Merge:
    froms = [c.getFromLane() for c in links]
    if len({lane.getEdge() for lane in froms}) == 1:
        by_index = sorted(froms, key=lambda lane: lane.getIndex())
        if by_index[0].getIndex() == 0:  # the right lane of the edge is squeezed out
            end, target, side, kind = by_index[0], by_index[1], 1, "lane_drop"
        else:
            end, target, side, kind = by_index[-1], by_index[-2], -1, "lane_drop"
    else:
        ranked = sorted(links, key=lambda c: (_rank(c), c.getFromLane().getID()), reverse=True)
        hi, lo = ranked[0], ranked[1]
        if _rank(hi) == _rank(lo):
            kind = "zipper"
            a, b = hi.getFromLane(), lo.getFromLane()
            turn_a, turn_b = _turn(a, to_lane), _turn(b, to_lane)
            if abs(turn_a - turn_b) > ZIPPER_TURN:  # the road that turns into the lane ends
                end, target = (a, b) if turn_a > turn_b else (b, a)
            else:
                end, target = (a, b) if _right_of(a, b, to_lane) else (b, a)
        else:
            kind = "on_ramp"
            end, target = lo.getFromLane(), hi.getFromLane()
        side = 1 if _right_of(end, target, to_lane) else -1
    ending = _ending_chain(end)
    return _merge(kind, ending, target, side)


def find_merges(net: Any) -> tuple[Merge, ...]:
    """Every forced merge of a sumolib network (module docstring), sorted by id.

    Args:
        net: A ``sumolib.net.Net`` (:func:`read_net`).

    Returns:
        The merges.
    """
    out: dict[str, Merge] = {}
    for edge in net.getEdges(withInternal=False):
        lanes = [lane for lane in edge.getLanes()]
        for lane in lanes:
            if not _car(lane):
                continue
            if not _succ(lane):
                i = lane.getIndex()
                for j, side in ((i + 1, 1), (i - 1, -1)):
                    if 0 <= j < len(lanes) and _car(lanes[j]) and _succ(lanes[j]):
                        m = _lane_without_successor(lane, lanes[j], side)
                        out[m.id] = m
                        break
            links = [c for c in _pred(lane) if c.getDirection() in STRAIGHT]
            if len({c.getFromLane() for c in links}) >= 2:
                m = _converging(lane, links)
                out.setdefault(m.id, m)
    return tuple(out[k] for k in sorted(out))
