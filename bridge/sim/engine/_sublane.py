"""Where SUMO puts a merger sideways: the ending lanes' edges and SUMO's lane spacing.

The merge frame (:mod:`sumo_scenarios.merge_zone`) measures a car's lateral offset ``lat``
on the drawn lanes. SUMO's sublane model keeps a car's offset from the centre of the lane
it is on, moves a car whose centre leaves its lane onto the lane beside it, and places it
there at its own lane spacing, half the sum of the two lane widths. Where the drawn centre
lines lie further apart (the shipped taper's start: 1.07 m), offsets just beyond the lane's
edge cannot be reached, and a merger commanded one lateral cell moved 2.3 m; where they lie
closer (its end: 0.9 m), a car that leaves its lane lands short. The bridge
asks here where a commanded offset lands and how to command it
(:func:`._control_step.control_pair`); the safety layer asks where a held merger stays
on its lane (:func:`lane_hold`).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from bridge.sim.engine._merge_pairs import MergeFrame
from bridge.sim.engine._sumo_connection import SumoConnection

__all__ = [
    "HOLD_MARGIN",
    "JUMP_MIN",
    "frame_sl",
    "lane_centre_lat",
    "lane_crossing",
    "ending_lane",
    "lane_carry",
    "lane_drift",
    "lane_hold",
    "lane_end_crossing",
    "moving_request",
    "reachable_command",
    "reachable_lat",
    "sumo_lateral_move",
    "zone_of",
]


def frame_sl(frame: MergeFrame, xy: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``(s, lat)`` of network points (one vectorised ``project`` when the frame has one)."""
    project = getattr(frame, "project", None)
    if project is not None:
        return [(float(s), float(la)) for s, la in project(np.array(xy, dtype=np.float64))]
    return [frame.to_merge_frame(x, y)[:2] for x, y in xy]


def lane_centre_lat(conn: SumoConnection, frame: MergeFrame, vid: str, lat: float) -> float:
    """Merge-frame lat [m] of the centre of the lane SUMO has car ``vid`` on, beside it.

    ``lat`` is the car's own merge-frame lat; SUMO's lateral lane position is its offset
    from that lane's centre (positive to SUMO's left, which is ``+lat`` unless the zone's
    ``side`` is -1).
    """
    side = getattr(zone_of(frame), "side", 1)
    return float(lat - side * conn.vehicle.getLateralLanePosition(vid))


HOLD_MARGIN = 0.05  # [m] a held merger's centre stays this far inside its lane


def ending_lane(conn: SumoConnection, frame: MergeFrame, lane: str) -> str | None:
    """The ending lane a car on ``lane`` is on or leads to (``None``: no ending lane).

    ``lane`` itself when it is one of the zone's ending lanes; for an internal junction lane
    (``:...``), the ending lane it links to.
    """
    chain = list(getattr(zone_of(frame), "ending_lanes", ()))
    if lane in chain:
        return lane
    if lane.startswith(":"):
        for link in conn.lane.getLinks(lane):
            if link[0] in chain:
                return str(link[0])
    return None


def lane_hold(conn: SumoConnection, frame: MergeFrame, vid: str, lane: str, lat: float) -> float:
    """Largest merge-frame lat [m] at which a merger on an ending lane stays on its lane.

    SUMO moves a car onto the next lane when its centre leaves its lane, and places it
    there by the lane widths; where those do not match the drawn lanes (a taper) the car
    jumps sideways. The limit is the car's centre ``HOLD_MARGIN`` inside the narrower of its
    lane and the next ending lane (the one it is about to enter), measured from SUMO's own
    lateral position; ``inf`` when the car is on no ending lane (it has changed lanes). A
    car inside the junction between two ending lanes is held on the lane it leads to
    (:func:`ending_lane`): there SUMO carries its offset onto the next lane, and on the
    shipped taper, 2.36 m wide, an offset beyond 1.18 m puts it onto the target lane
    (DEVELOPERS.md).
    """
    zone = zone_of(frame)
    chain = list(getattr(zone, "ending_lanes", ()))
    ending = ending_lane(conn, frame, lane)
    if ending is None:
        return math.inf
    widths = [float(conn.lane.getWidth(lane))]  # the junction lane's own, inside a junction
    if ending != lane:
        widths.append(float(conn.lane.getWidth(ending)))
    if chain.index(ending) + 1 < len(chain):
        nxt = chain[chain.index(ending) + 1]
        widths += [g.width for g in getattr(zone, "lanes", ()) if g.id == nxt]
    pos_lat = getattr(zone, "side", 1) * conn.vehicle.getLateralLanePosition(vid)
    return lat + min(widths) / 2 - HOLD_MARGIN - pos_lat  # its lane's centre + half width


def lane_crossing(
    conn: SumoConnection, frame: MergeFrame, vid: str, lane: str, lat: float, s_next: float
) -> tuple[float, float]:
    """``(edge, jump)`` [m] of the ending lane the merger is on at the end of the step.

    ``edge`` is the merge-frame lat, in commanded terms (``lat`` plus the ``changeSublane``
    distance), beyond which its centre leaves that lane: SUMO judges it on the car's offset
    from its lane's centre, which it keeps when the car passes onto the next, narrower
    ending lane. ``jump`` is what SUMO then adds: it puts the car on the lane beside at its
    own lane spacing, half the sum of the two widths, not at the drawn distance between the
    two centre lines, at the car's front ``s_next`` [m] after the step. Along the shipped
    taper the drawn lanes lie 1.07 m further apart than their widths say at its start and
    0.9 m closer near its end (DEVELOPERS.md).
    The lane is the merger's own, or the next ending lane when ``s_next`` is past the end of
    its own lane; inside a junction, the ending lane it leads to (:func:`ending_lane`: SUMO
    carries the car's offset onto it; judged on the narrow junction lane itself, a merger
    there that kept its cell was put onto the target lane); ``(inf, 0)`` off the ending
    lanes or where the lane beside is unknown.
    """
    zone = zone_of(frame)
    chain = list(getattr(zone, "ending_lanes", ()))
    geoms = {g.id: g for g in getattr(zone, "lanes", ())}
    lane = ending_lane(conn, frame, lane) or lane
    if lane not in chain or lane not in geoms:
        return (math.inf, 0.0)
    here = lane
    nxt = chain.index(lane) + 1
    if nxt < len(chain) and chain[nxt] in geoms:
        if s_next > _lane_profile(frame, geoms[lane])[0][-1]:  # past its lane's end
            here = chain[nxt]
    edge = lane_centre_lat(conn, frame, vid, lat) + geoms[here].width / 2
    beside = _lane_beside(zone, geoms, here)
    if beside is None:
        return (math.inf, 0.0)
    own_s, own_lat = _lane_profile(frame, geoms[here])
    beside_s, beside_lat = _lane_profile(frame, beside)
    drawn = float(np.interp(s_next, beside_s, beside_lat) - np.interp(s_next, own_s, own_lat))
    return (edge, drawn - (geoms[here].width + beside.width) / 2)


_CHAINS: dict[tuple[int, str], tuple[Any, tuple[np.ndarray, np.ndarray] | None]] = {}


def _chain_profile(frame: MergeFrame, lane: str) -> tuple[np.ndarray, np.ndarray] | None:
    """``(s, lat)`` of an ending lane's centre, on to the next ending lane (``None``: none).

    Computed once per frame and lane (every neighbour of every pair asks, every step).
    """
    key = (id(frame), lane)
    hit = _CHAINS.get(key)
    if hit is None or hit[0] is not frame:
        if len(_CHAINS) > 256:
            _CHAINS.clear()
        hit = _CHAINS[key] = (frame, _chain_profile_of(frame, lane))
    return hit[1]


def _chain_profile_of(frame: MergeFrame, lane: str) -> tuple[np.ndarray, np.ndarray] | None:
    zone = zone_of(frame)
    chain = list(getattr(zone, "ending_lanes", ()))
    geoms = {g.id: g for g in getattr(zone, "lanes", ())}
    if lane not in chain or lane not in geoms:
        return None
    ss, ll = _lane_profile(frame, geoms[lane])
    nxt = chain.index(lane) + 1
    if nxt < len(chain) and chain[nxt] in geoms:
        s2, l2 = _lane_profile(frame, geoms[chain[nxt]])
        ss, ll = np.concatenate([ss, s2[s2 > ss[-1]]]), np.concatenate([ll, l2[s2 > ss[-1]]])
    return ss, ll


def lane_drift(frame: MergeFrame, lane: str, s: float, s_next: float) -> float:
    """How far [m] an ending lane's centre moves toward the target lane from ``s`` to ``s_next``.

    Merge frame; past the lane's end, along the next ending lane. SUMO keeps a car's
    offset from its lane's centre: where the lane's centre line runs toward the target
    lane (the shipped taper: frame lat 0 upstream, 2.3 m at its end), a car that keeps its
    offset moves that much sideways with it. 0 off the ending lanes.
    """
    prof = _chain_profile(frame, lane)
    if prof is None:
        return 0.0
    ss, ll = prof
    return float(np.interp(s_next, ss, ll) - np.interp(s, ss, ll))


def lane_carry(frame: MergeFrame, lane: str, s: float, lat: float, s_next: float) -> float:
    """The most [m] a car on an ending lane is carried toward the target lane by ``s_next``.

    The larger of its lane's drift with the car keeping its offset (:func:`lane_drift`)
    and the way back to its lane's centre at ``s_next``: a car that keeps no lateral
    command of its own is also taken back to its lane's centre by SUMO's lateral alignment.
    Traced at the angled zipper (``tests/sumo_scenarios/live_shapes.py``, seed 2): a held
    merger 0.59 m off the centre of its converging junction lane ended the step on it, 0.6 m
    further toward the target lane than its lane's drift, beside a background car. 0 off the
    ending lanes.
    """
    prof = _chain_profile(frame, lane)
    if prof is None:
        return 0.0
    ss, ll = prof
    centre = float(np.interp(s_next, ss, ll))
    return max(centre - float(np.interp(s, ss, ll)), centre - lat)


JUMP_MIN = 0.05  # [m] a lane-spacing error SUMO adds that the bridge leaves alone


def reachable_lat(target: float, edge: float, jump: float, *, cross: bool = True) -> float:
    """The merge-frame lat nearest ``target`` at which SUMO can place the merger [m].

    Beyond its lane's ``edge`` SUMO puts the car ``jump`` further (:func:`lane_crossing`):
    offsets between ``edge`` and ``edge + jump`` cannot be reached. A target there goes to
    the nearer end: ``HOLD_MARGIN`` inside the lane, or just past the jump (ties: inside).
    ``cross=False`` (the game keeps the car's lateral cell): a target beyond the edge goes
    inside, wherever it is. Where the taper narrows under a car, the centre of the cell it
    keeps can lie beyond its lane's edge; commanding it there moved the car onto the
    target lane, beside its partner, in a step the game had it keep its lane
    (DEVELOPERS.md, "The partner bound").
    """
    if target <= edge:
        return target
    if not cross:
        return edge - HOLD_MARGIN
    if jump <= JUMP_MIN or target >= edge + jump:
        return target
    inside, beyond = edge - HOLD_MARGIN, edge + jump + _PAST_EDGE
    return inside if target - inside <= beyond - target else beyond


def reachable_command(
    conn: SumoConnection, frame: MergeFrame, vid: str, lane: str, lat: float, s_next: float,
    target: float, *, cross: bool,
) -> tuple[float, float, float]:  # fmt: skip
    """``(lat, edge, jump)``: where SUMO can put a merger commanded toward ``target`` [m].

    The :func:`reachable_lat` nearest ``target`` for a merger at ``lat`` on ``lane`` whose
    front is at ``s_next`` [m] after the step, with the :func:`lane_crossing` it was judged
    on (``(inf, 0)`` for a target not beyond ``lat``).

    Judge it at the speed the car is *commanded*: the lane the car ends the step on is the
    next, narrower ending lane when the step takes it past its own lane's end. Judged at the
    model's speed 0 while the safety layer then drove the merger 2.9 m on into the taper
    junction, a merger that kept its cell at 0.34 m beyond the taper lane's half width was
    put onto the target lane into its partner (traced, DEVELOPERS.md).
    """
    edge, jump = (
        lane_crossing(conn, frame, vid, lane, lat, s_next) if target > lat else (math.inf, 0.0)
    )
    return reachable_lat(target, edge, jump, cross=cross), edge, jump


def lane_end_crossing(
    conn: SumoConnection, frame: MergeFrame, vid: str, lane: str, travel: float
) -> tuple[str, float] | None:
    """``(lane, pos)`` to put a merger moving onto the target lane at, or ``None``.

    SUMO moves a car along its lane before it moves it sideways, so a merger on the last
    ending lane whose step of ``travel`` [m] passes that lane's end is halted at the end in
    that step, whatever lateral move it was given (in the lane-drop fixture from 12 to
    0 m/s, left turned 41 degrees on the target lane; live, the target car behind drove
    into it, DEVELOPERS.md). Such a merger is put on the lane beside (the target lane)
    at the same share of its length before the step (``vehicle.moveTo``; SUMO puts it on
    that lane's centre, the game's target-lane cell) and drives its step there. ``None``:
    not on the last ending lane, the step ends on it, or no lane beside.
    """
    zone = zone_of(frame)
    chain = list(getattr(zone, "ending_lanes", ()))
    if not chain or lane != chain[-1]:
        return None
    pos = float(conn.vehicle.getLanePosition(vid))
    length = float(conn.lane.getLength(lane))
    if pos + travel <= length:
        return None
    beside = _lane_beside(zone, {g.id: g for g in getattr(zone, "lanes", ())}, lane)
    if beside is None:
        return None
    length_b = float(conn.lane.getLength(beside.id))
    return beside.id, min(pos * length_b / length, length_b)


def sumo_lateral_move(target: float, lat: float, edge: float, jump: float) -> float:
    """The ``changeSublane`` distance [m, toward the target lane] to merge-frame ``target``.

    ``target`` is a :func:`reachable_lat`; SUMO adds ``jump`` beyond ``edge`` (a negative
    one, where the drawn lanes lie closer than SUMO spaces them, puts the car short).
    """
    d = target - lat
    return d - jump if abs(jump) > JUMP_MIN and target > edge else d


def moving_request(target: float, lat: float, edge: float, jump: float, drift: float) -> float:
    """The ``changeSublane`` distance [m] that puts a merger *moving over* at frame ``target``.

    SUMO adds the lane's ``drift`` over the step (:func:`lane_drift`) to a car on an ending
    lane, also in the step it moves sideways (``lat + distance + drift``, plus ``jump`` when
    ``lat + distance`` passes ``edge``; measured on the shipped taper, where its edge
    between the two ending lanes carried a merger commanded one cell 0.9 m further, into its
    partner, DEVELOPERS.md). The request aims short by the drift, never away from the target
    lane; a merger that keeps its cell is left to drift with its lane (compensating that
    drove mergers against their lane's convergence, DEVELOPERS.md).
    """
    if drift <= JUMP_MIN:
        return sumo_lateral_move(target, lat, edge, jump)
    aim = reachable_lat(max(target - drift, lat), edge, jump)
    return sumo_lateral_move(aim, lat, edge, jump)


_PAST_EDGE = 0.01  # [m] how far past its lane's edge a merger is put to make SUMO move it


def _lane_beside(zone: Any, geoms: dict[str, Any], lane: str) -> Any:
    """The zone's lane next to ``lane`` on the target side (same edge), or ``None``."""
    edge_id, _, idx = lane.rpartition("_")
    return geoms.get(f"{edge_id}_{int(idx) + getattr(zone, 'side', 1)}")


_PROFILES: dict[tuple[int, str], tuple[Any, np.ndarray, np.ndarray]] = {}


def _lane_profile(frame: MergeFrame, lane: Any) -> tuple[np.ndarray, np.ndarray]:
    """A lane's drawn centre line in the merge frame: ``(s, lat)`` sorted by ``s``.

    Computed once per frame and lane (the frame is kept with it, so an id is never reused).
    """
    key = (id(frame), lane.id)
    hit = _PROFILES.get(key)
    if hit is None or hit[0] is not frame:
        if len(_PROFILES) > 256:
            _PROFILES.clear()
        pts = np.array(frame_sl(frame, [(float(x), float(y)) for x, y in lane.shape]))
        order = np.argsort(pts[:, 0])
        hit = _PROFILES[key] = (frame, pts[order, 0], pts[order, 1])
    return hit[1], hit[2]


def zone_of(frame: Any) -> Any:
    """The merge zone behind a frame (a :class:`~._fast_frame.FastFrame` keeps it)."""
    return getattr(frame, "zone", None) or frame
