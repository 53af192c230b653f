"""The forced merge of a SUMO network and its merge frame ``(s, lat)``.

On DR_CHN_Merging_ZS the eastbound carriageway's rightmost lane ends (about 118 m long inside the
map, the last ~22 m a taper) and its cars must merge into the middle lane, which continues
downstream. :func:`merge_zone` finds such a lane drop in a SUMO network with sumolib and returns
a :class:`MergeZone` that maps between dataset/SUMO x/y and the merge frame used by the merge
game (``qlk.games.merge``):

Merge frame
    - ``s`` [m]: longitudinal distance along the carriageway, measured as arc length along the
      *reference line* = the centre line of the target lane (the middle lane and its continuation
      downstream), resampled every 0.5 m and smoothed with a 3 m Gaussian to remove the kinks
      where SUMO lane shapes meet (it stays within a few cm of the lanes' centre lines).
      ``s = 0`` at the projection of the END of the ending lane (the lane-end point, where its
      SUMO shape ends); negative upstream, positive downstream.
    - ``lat`` [m]: lateral offset towards the target lane, ``lat = 0`` on the centre line of the
      ending lane and ``lat = lane_offset`` (about 4 m) on the centre line of the target lane.
      It is measured along the normal of the reference line: ``lat = lane_offset + d_left``,
      where ``d_left`` is the signed distance to the left of the target lane's centre line
      (the target lane lies to the left of the ending lane, in driving direction). The ending
      lane's centre line is thus the parallel of the reference line at ``lane_offset`` to its
      right; ``lane_offset`` is the median distance between the two SUMO centre lines over the
      ending lane's length (the ending lane's own centre line bends towards ``lat > 0`` in the
      taper).
    - ``heading`` [rad]: direction of the reference line at ``s``, counter-clockwise from +x
      (the dataset's ``psi_rad`` convention).

Beyond the reference line's ends, ``s`` and ``lat`` continue along its extended end segments.

Any merge of any network (:mod:`.merges`: ``lane_end``, ``lane_drop``, ``on_ramp``,
``zipper``) gets this frame: ``merge_zone(net, merge_id=ID)``. Where the target lane lies to
the right of the ending lane (a left lane drops), ``lat`` is measured along the right-hand
normal (``side = -1``); the side is the one the lanes' geometry shows where they run side
by side, whatever their SUMO indices say. A shape the frame cannot describe (an ending lane
on the target lane's centre line) raises one ``ValueError`` line naming the merge, its lanes
and the shape (:func:`zone_of`). Where the ending lane's centre line comes in at an angle (more than
``W + RIBBON_TOL`` from the target lane's: a ramp or a zipper), the frame is the ribbon of
:mod:`.ribbon` between the two centre lines, with the same meaning of ``s`` and ``lat``; the
lane spacing ``W`` is then the mean of the two lanes' widths.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sumo_scenarios.merges import Merge, find_merges, read_net, via_lanes
from sumo_scenarios.ribbon import ending_rungs, ribbon_point, ribbon_project

__all__ = ["LaneGeometry", "MergeZone", "default_merge", "find_lane_drops", "list_merges",
           "merge_zone", "smooth_reference", "zone_of"]

REF_SPACING = 0.5  # [m] point spacing of the reference line
REF_SIGMA = 3.0  # [m] Gaussian smoothing of the reference line
RIBBON_TOL = 1.0  # [m] ending line farther than W + this from the target line: ribbon frame
MIN_SPACING = 0.5  # [m] an ending lane closer than this to the target lane's centre: no frame


@dataclass(frozen=True, eq=False)
class LaneGeometry:
    """A SUMO lane's centre line and width (for mapping points to lanes without sumolib)."""

    id: str
    """SUMO lane id."""
    shape: np.ndarray
    """Centre line, ``shape[i] = (x, y)`` [m], shape (n, 2)."""
    width: float
    """Lane width [m]."""

    def __post_init__(self) -> None:
        if self.shape.ndim != 2 or self.shape.shape[1] != 2 or len(self.shape) < 2:
            raise ValueError(f"LaneGeometry {self.id}.shape: must be (n >= 2, 2)")
        if not self.width > 0:
            raise ValueError(f"LaneGeometry {self.id}.width: must be > 0 [m]")
        object.__setattr__(self, "length", float(np.hypot(*np.diff(self.shape, axis=0).T).sum()))
        pad = self.width / 2 + 1e-5  # the centre line's box grown by half the width
        object.__setattr__(self, "box", (*(self.shape.min(axis=0) - pad),
                                         *(self.shape.max(axis=0) + pad)))

    length: float = field(init=False, repr=False)
    """Length of the centre line [m]."""
    box: tuple[float, float, float, float] = field(init=False, repr=False)
    """``(x_min, y_min, x_max, y_max)`` [m]: no point outside it is in the lane."""


def _project(xy: np.ndarray, line: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Project points ``xy[k] = (x, y)`` onto polyline ``line``; extended end segments.

    Returns:
        ``s[k]`` arc length from ``line[0]`` [m], ``d[k]`` signed distance to the left [m],
        ``dist[k]`` Euclidean distance to the (non-extended) polyline [m].
    """
    a, b = line[:-1], line[1:]
    ab = b - a
    seg = np.hypot(ab[:, 0], ab[:, 1])
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    ap = xy[:, None, :] - a[None, :, :]  # (k, m, 2)
    t = np.einsum("kmj,mj->km", ap, ab) / seg**2
    tc = np.clip(t, 0.0, 1.0)
    foot = a[None] + tc[..., None] * ab[None]
    dist = np.hypot(*(xy[:, None, :] - foot).transpose(2, 0, 1))
    j = np.argmin(dist, axis=1)
    k = np.arange(len(xy))
    tj = t[k, j]
    # extend the first and last segment beyond the ends of the line
    tj = np.where((j == 0) & (tj < 0), tj, np.where((j == len(seg) - 1) & (tj > 1), tj,
                                                     tc[k, j]))
    s = cum[j] + tj * seg[j]
    cross = ab[j, 0] * ap[k, j, 1] - ab[j, 1] * ap[k, j, 0]
    return s, cross / seg[j], dist[k, j]


@dataclass(frozen=True, eq=False)
class MergeZone:
    """A forced merge: the ending lane, the target lane and the merge frame (module docstring)."""

    ending_lanes: tuple[str, ...]
    """SUMO lanes of the ending lane, upstream to downstream; the last has no outgoing link."""
    target_lanes: tuple[str, ...]
    """SUMO lanes of the target lane (beside the ending lanes, then downstream), in order."""
    lane_end: tuple[float, float]
    """End point ``(x, y)`` [m] of the ending lane (end of its SUMO shape)."""
    lane_offset: float
    """Distance between the two lanes' centre lines [m] (the target lane centre's lat)."""
    reference: np.ndarray = field(repr=False)
    """Centre line of the target lanes, ``reference[i] = (x, y)`` [m], shape (n, 2)."""
    s0: float = field(repr=False)
    """Arc length of the lane-end projection along ``reference`` [m] (s = arc length - s0)."""
    lanes: tuple[LaneGeometry, ...] = field(repr=False)
    """All lanes of the edges of the ending and target lanes (for ``lane_id``)."""
    s_range: tuple[float, float] = (0.0, 0.0)
    """``(s_min, s_max)`` [m] covered by the reference line."""
    ending_start_s: float = 0.0
    """s [m] of the upstream start of the ending lane (about -118 on DR_CHN_Merging_ZS)."""
    merge_id: str = ""
    """Id of the merge (:class:`~sumo_scenarios.merges.Merge`; the last ending lane)."""
    kind: str = "lane_end"
    """Merge kind (:data:`~sumo_scenarios.merges.KINDS`)."""
    side: int = 1
    """+1: target lane left of the ending lane (``lat`` along the left normal); -1: right."""
    ending_reference: np.ndarray | None = field(default=None, repr=False)
    """Ribbon frame only (:mod:`.ribbon`): ending end ``E[k] = (x, y)`` [m] of the rung at
    ``reference[k]``, shape like ``reference``; ``None`` for the single-line frame."""

    def __post_init__(self) -> None:
        if not self.ending_lanes or not self.target_lanes:
            raise ValueError("MergeZone: ending_lanes and target_lanes must not be empty")
        if self.reference.ndim != 2 or self.reference.shape[1] != 2 or len(self.reference) < 2:
            raise ValueError("MergeZone.reference: must have shape (n >= 2, 2)")
        if not self.lane_offset > 0:
            raise ValueError(f"MergeZone.lane_offset: must be > 0 [m], got {self.lane_offset}")
        if self.side not in (1, -1):
            raise ValueError(f"MergeZone.side: must be +1 or -1, got {self.side}")
        er = self.ending_reference
        if er is not None and er.shape != self.reference.shape:
            raise ValueError("MergeZone.ending_reference: must have the shape of reference")

    @property
    def exit_edge(self) -> str:
        """SUMO edge of the first target lane downstream of the last edge with an ending lane.

        A vehicle that leaves this edge has driven through the merge (the ``throughput`` of
        a live experiment). The last target lane's edge if the ending lane's edge is last.
        """
        ending = {lane.rsplit("_", 1)[0] for lane in self.ending_lanes}
        edges = [lane.rsplit("_", 1)[0] for lane in self.target_lanes]
        beside = [i for i, e in enumerate(edges) if e in ending]
        after = beside[-1] + 1 if beside else 0
        return edges[min(after, len(edges) - 1)]

    @property
    def single_line(self) -> bool:
        """Whether ``lat = lane_offset + d_left`` (the frame of DR_CHN_Merging_ZS's merge)."""
        return self.side == 1 and self.ending_reference is None

    def project(self, xy: np.ndarray) -> np.ndarray:
        """Vectorised :meth:`to_merge_frame` without lane ids.

        Args:
            xy: Points ``xy[k] = (x, y)`` [m], shape (k, 2).

        Returns:
            ``sl[k] = (s, lat)`` [m], shape (k, 2).
        """
        xy = np.asarray(xy, dtype=float)
        if xy.ndim != 2 or xy.shape[1] != 2:
            raise ValueError(f"xy: must have shape (k, 2), got {xy.shape}")
        if self.ending_reference is not None:
            return ribbon_project(xy, self.reference, self.ending_reference, self.s0,
                                  self.lane_offset)
        out = np.empty((len(xy), 2))
        for i in range(0, len(xy), 2048):  # bound the (k, m, 2) temporaries
            s, d, _ = _project(xy[i : i + 2048], self.reference)
            out[i : i + 2048, 0] = s - self.s0
            out[i : i + 2048, 1] = self.lane_offset + self.side * d
        return out

    def lane_id(self, x: float, y: float) -> str:
        """SUMO lane (of the merge's edges) containing ``(x, y)``, or ``""`` if none.

        A point is in a lane when its lateral distance from the lane's centre line is at most
        half the lane width and it lies between the lane's ends; among several, the nearest.
        """
        p = np.array([[x, y]], dtype=float)
        best, best_d = "", math.inf
        for lane in self.lanes:
            x0, y0, x1, y1 = lane.box
            if not (x0 <= x <= x1 and y0 <= y <= y1):
                continue
            s, d, dist = _project(p, lane.shape)
            if -1e-6 <= s[0] <= lane.length + 1e-6 and abs(d[0]) <= lane.width / 2 + 1e-9:
                if dist[0] < best_d:
                    best, best_d = lane.id, float(dist[0])
        return best

    def to_merge_frame(self, x: float, y: float) -> tuple[float, float, str]:
        """Map a point of the dataset/SUMO frame to the merge frame.

        Args:
            x: x [m].
            y: y [m].

        Returns:
            ``(s [m], lat [m], lane_id)``; ``lane_id`` is ``""`` off the merge's lanes.
        """
        s, lat = self.project(np.array([[x, y]], dtype=float))[0]
        return float(s), float(lat), self.lane_id(x, y)

    def from_merge_frame(self, s: float, lat: float) -> tuple[float, float, float]:
        """Inverse of :meth:`to_merge_frame`.

        Args:
            s: Longitudinal position [m] (0 at the end of the ending lane).
            lat: Lateral position [m] (0 on the ending lane's centre line, towards the target).

        Returns:
            ``(x [m], y [m], heading [rad])``, heading of the reference line at ``s``.
        """
        if self.ending_reference is not None:
            return ribbon_point(s, lat, self.reference, self.ending_reference, self.s0,
                                self.lane_offset)
        ref = self.reference
        ab = np.diff(ref, axis=0)
        seg = np.hypot(ab[:, 0], ab[:, 1])
        cum = np.concatenate([[0.0], np.cumsum(seg)])
        u = s + self.s0
        j = int(np.clip(np.searchsorted(cum, u, side="right") - 1, 0, len(seg) - 1))
        t = (u - cum[j]) / seg[j]
        tangent = ab[j] / seg[j]
        normal = np.array([-tangent[1], tangent[0]])  # to the left
        p = ref[j] + t * ab[j] + self.side * (lat - self.lane_offset) * normal
        return float(p[0]), float(p[1]), float(math.atan2(tangent[1], tangent[0]))


def _chain_lanes(shapes: list[np.ndarray]) -> np.ndarray:
    """Concatenate consecutive lane shapes, dropping points that step backwards or repeat."""
    line = np.concatenate(shapes)
    keep = [line[0]]
    for p in line[1:]:
        step = p - keep[-1]
        if np.hypot(*step) < 1e-3:
            continue
        if len(keep) >= 2 and np.dot(step, keep[-1] - keep[-2]) <= 0:
            continue  # overlapping ends of two lanes at a junction
        keep.append(p)
    return np.array(keep)


def _densify(line: np.ndarray, spacing: float = 1.0) -> np.ndarray:
    """Insert points on segments longer than ``spacing`` [m] (existing points are kept)."""
    out = [line[:1]]
    for a, b in zip(line[:-1], line[1:]):
        k = max(1, int(np.ceil(np.hypot(*(b - a)) / spacing - 1e-9)))
        out.append(a + np.arange(1, k + 1)[:, None] / k * (b - a))
    return np.concatenate(out)


def _resample(line: np.ndarray, spacing: float) -> np.ndarray:
    seg = np.hypot(*np.diff(line, axis=0).T)
    cum = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, int(np.ceil(cum[-1] / spacing)) + 1)
    t = np.linspace(0.0, cum[-1], n)
    return np.column_stack([np.interp(t, cum, line[:, 0]), np.interp(t, cum, line[:, 1])])


def smooth_reference(
    line: np.ndarray, *, spacing: float = REF_SPACING, sigma: float = REF_SIGMA
) -> np.ndarray:
    """Resample a centre line at ``spacing`` [m] and smooth it with a Gaussian of ``sigma`` [m].

    Smoothing removes the small kinks where lane shapes meet at junctions, so that the normals
    of consecutive segments differ by very little and the frame mapping is (nearly) exactly
    invertible. The ends are padded by linear extrapolation, so straight ends stay in place.

    Args:
        line: Points ``line[i] = (x, y)`` [m], shape (n, 2).
        spacing: Spacing of the output points [m].
        sigma: Standard deviation of the Gaussian kernel [m].

    Returns:
        The smoothed line, shape (m, 2) [m].
    """
    pts = _resample(line, 1.0)
    k = int(np.ceil(3 * sigma))
    kernel = np.exp(-0.5 * (np.arange(-k, k + 1) / sigma) ** 2)
    kernel /= kernel.sum()
    d0, d1 = pts[1] - pts[0], pts[-1] - pts[-2]
    pad0 = pts[0] - np.arange(k, 0, -1)[:, None] * d0
    pad1 = pts[-1] + np.arange(1, k + 1)[:, None] * d1
    ext = np.concatenate([pad0, pts, pad1])
    sm = np.column_stack([np.convolve(ext[:, i], kernel, mode="valid") for i in range(2)])
    return _resample(sm, spacing)


def find_lane_drops(net: Any) -> list[Any]:
    """Lanes of a sumolib net that have no outgoing connection while a lane of their edge has.

    Args:
        net: A ``sumolib.net.Net``.

    Returns:
        sumolib lanes, sorted by id.
    """
    out = []
    for edge in net.getEdges():
        lanes = edge.getLanes()
        has = [bool(lane.getOutgoing()) for lane in lanes]
        out += [lane for lane, h in zip(lanes, has) if not h and any(has)]
    return sorted(out, key=lambda lane: lane.getID())


def _heading_x(lane: Any) -> float:
    sh = np.asarray(lane.getShape(), dtype=float)
    d = sh[-1] - sh[0]
    return float(d[0] / max(np.hypot(*d), 1e-12))


def default_merge(net: Any, merges: tuple[Merge, ...]) -> Merge:
    """The merge chosen when none is named: the one whose ending lane drives most towards +x."""
    return max(merges, key=lambda m: _heading_x(net.getLane(m.ending_lanes[-1])))


def list_merges(net_path: str | Path) -> tuple[Merge, ...]:
    """Every forced merge of a SUMO network (:func:`sumo_scenarios.merges.find_merges`).

    Raises:
        ValueError: No such file, or not a SUMO network.
    """
    return find_merges(read_net(net_path))


def merge_zone(
    net_path: str | Path, *, merge_id: str | None = None, ending_lane: str | None = None
) -> MergeZone:
    """The merge frame of one forced merge of a SUMO network (sumolib).

    Args:
        net_path: The ``.net.xml``.
        merge_id: Id of the merge (``qlk-sumo net merges``). Default: of the network's merges,
            the one whose ending lane drives most towards +x (on DR_CHN_Merging_ZS: the
            eastbound forced merge).
        ending_lane: The same as ``merge_id`` (the id is the last ending lane's SUMO id).

    Returns:
        The merge zone.

    Raises:
        ValueError: No such file, no merge, or ``merge_id`` is not a merge of the network.
    """
    if merge_id is not None and ending_lane is not None and merge_id != ending_lane:
        raise ValueError(f"merge_id {merge_id!r} and ending_lane {ending_lane!r}: give one")
    wanted = merge_id if merge_id is not None else ending_lane
    net = read_net(net_path, internal=True)
    merges = find_merges(net)
    if not merges:
        raise ValueError(f"net {net_path}: no merge (no lane ends beside a continuing one, "
                         "no two lanes join into one)")
    if wanted is None:
        m = default_merge(net, merges)
    else:
        match = [m for m in merges if m.id == wanted]
        if not match:
            ids = ", ".join(m.id for m in merges)
            raise ValueError(f"merge: {wanted!r} is not a merge of {net_path} (merges: {ids})")
        m = match[0]
    return zone_of(net, m)


def zone_of(net: Any, m: Merge) -> MergeZone:
    """The :class:`MergeZone` of merge ``m`` of the sumolib network ``net``.

    Where the ending lane is connected into the target lane (two lanes join at a junction:
    a zipper, an on-ramp without acceleration lane), both lanes continue through their
    junction-internal lanes (when ``net`` has them): the ending lane ends where it has joined
    the target lane, at the start of the lane they share.

    Raises:
        ValueError: A shape the frame cannot describe, in one line naming the merge, its
            lanes and the shape.
    """
    try:
        return _zone(net, m)
    except ValueError as exc:
        raise ValueError(f"{_describe(m)}: shape not supported: {exc}") from None


def _describe(m: Merge) -> str:
    """``merge ID (KIND, ending lanes A, B; target lanes C, D; target on the left)``."""
    where = "left" if m.side > 0 else "right"
    return (f"merge {m.id} ({m.kind}, ending lanes {', '.join(m.ending_lanes)}; target lanes "
            f"{', '.join(m.target_lanes)}; target on the {where})")


def _shape(lane: Any) -> np.ndarray:
    return np.asarray(lane.getShape(), dtype=float)


def _spacing(m: Merge, beside: list[Any], reference: np.ndarray, end: Any,
             target: list[Any]) -> tuple[float, int]:
    """Lane spacing [m] and the side of the target lane (+1 left, -1 right).

    Where the lanes run side by side, the spacing is the median distance of the ending
    lane's centre line from the reference line, and the side the one the geometry shows
    (a merge from the left gets the mirrored frame whatever the lane indices say); where
    they only meet at a junction, the mean of the two lanes' widths and ``m.side``.

    Raises:
        ValueError: The ending lane runs (nearly) on the target lane's centre line.
    """
    if not beside:
        return 0.5 * (float(end.getWidth()) + float(target[0].getWidth())), m.side
    pts = _densify(_chain_lanes([_shape(lane) for lane in beside]))
    d = float(np.median(_project(pts, reference)[1]))
    if abs(d) < MIN_SPACING:
        raise ValueError(f"the ending lane runs {abs(d):.2f} m from the target lane's centre "
                         f"line (below {MIN_SPACING} m: the lanes overlap)")
    return abs(d), (-1 if d > 0 else 1)


def _zone(net: Any, m: Merge) -> MergeZone:
    """:func:`zone_of` without the one-line error."""
    ending = [net.getLane(i) for i in m.ending_lanes]
    target = [net.getLane(i) for i in m.target_lanes]
    joined = [c.getToLane() for c in ending[-1].getOutgoing() if c.getToLane() in target]
    if joined:
        ending += via_lanes(net, ending[-1], joined[0])
        k = target.index(joined[0])  # the target lane's own junction lanes into the shared one
        if k > 0:
            target[k:k] = via_lanes(net, target[k - 1], joined[0])
    end = ending[-1]
    reference = smooth_reference(_chain_lanes([_shape(lane) for lane in target]))
    lane_end = _shape(end)[-1]
    s_end, _, _ = _project(lane_end[None], reference)
    ending_pts = _chain_lanes([_shape(lane) for lane in ending])
    s_e, d_e, _ = _project(ending_pts, reference)
    target_edges = {lane.getEdge() for lane in target}
    beside = [lane for lane in ending if lane.getEdge() in target_edges]
    offset, side = _spacing(m, beside, reference, end, target)
    total = float(np.hypot(*np.diff(reference, axis=0).T).sum())
    edges = []
    for lane in ending + target:
        if lane.getEdge() not in edges:
            edges.append(lane.getEdge())
    lanes = tuple(LaneGeometry(lane.getID(), _shape(lane), float(lane.getWidth()))
                  for edge in edges for lane in edge.getLanes())
    rungs = None
    start_s = float(s_e[0] - s_end[0])
    if np.max(-side * d_e) > offset + RIBBON_TOL or np.min(-side * d_e) < -RIBBON_TOL:
        ending_line = ending_pts  # not smoothed: the rungs end on SUMO's own centre line
        length = float(np.hypot(*np.diff(ending_line, axis=0).T).sum())
        beside_from = -sum(lane.getLength() for lane in beside) if beside else None
        rungs = ending_rungs(reference, float(s_end[0]), ending_line, offset, side,
                             beside_from=beside_from)
        start_s = -length
    return MergeZone(
        ending_lanes=tuple(lane.getID() for lane in ending),
        target_lanes=tuple(lane.getID() for lane in target),
        lane_end=(float(lane_end[0]), float(lane_end[1])),
        lane_offset=offset,
        reference=reference,
        s0=float(s_end[0]),
        lanes=lanes,
        s_range=(-float(s_end[0]), total - float(s_end[0])),
        ending_start_s=start_s,
        merge_id=m.id,
        kind=m.kind,
        side=side,
        ending_reference=rungs,
    )
