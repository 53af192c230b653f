"""What the engine reads of a pair at one step: the one observation of a controlled pair.

:func:`observe_pair` reads both cars of a pair (and, for the control step, the background
cars near them) from SUMO, maps them into the merge frame and onto the merge game's grid
state. The control step (:mod:`._control_step`), :meth:`CoSimEngine.observe
<bridge.sim.engine.CoSimEngine.observe>` (the PettingZoo env's observations) and the step
listener all see a pair through it. Values are read with direct getter calls, not
subscriptions: with libsumo a call costs about 1 us, and subscription results would arrive
one step late.

The footprints of the cars (:func:`sumo_outline`, :func:`frame_cars`) and the two checks
of a live pair before take-over (:func:`touching`, :func:`target_settled`) live here too:
they read the same cars the same way.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from bridge.mapping import GridMap, heading_from_sumo_angle
from bridge.sim.engine._merge_pairs import MergeFrame, target_on_centre
from bridge.sim.engine._outlines import Outline, colliding_pairs
from bridge.sim.engine._sublane import frame_sl, lane_centre_lat
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.safety import FrameCar

__all__ = [
    "CarReading",
    "PairObservation",
    "frame_cars",
    "nearby_cars",
    "observe_pair",
    "read_car",
    "sumo_outline",
    "target_settled",
    "touching",
]


@dataclass(frozen=True)
class CarReading:
    """One car as SUMO reports it (front bumper, SUMO units) and where it is in the frame."""

    vid: str
    x: float
    """Front-bumper ``x`` [m]."""
    y: float
    """Front-bumper ``y`` [m]."""
    speed: float
    """[m/s]"""
    accel: float
    """[m/s^2]"""
    angle: float
    """SUMO's angle [deg] (navigation: 0 = north, clockwise)."""
    lane: str
    """SUMO's lane id."""
    s: float
    """Merge-frame ``s`` of the front bumper [m]."""
    lat: float
    """Merge-frame ``lat`` of the front bumper [m]."""


@dataclass(frozen=True)
class PairObservation:
    """A pair at one step: both cars, the grid state and the background cars near them."""

    merger: CarReading
    target: CarReading
    state: int
    """The pair's grid state (:meth:`bridge.mapping.GridMap.cells`)."""
    cells: tuple[int, int, int, int, int]
    """The grid cells ``(c1, y1, c2, j1, j2)`` of the state."""
    neighbours: tuple[CarReading, ...] = ()
    """Background cars within the settings' ``neighbour_radius`` (control step only)."""

    @property
    def continuous(self) -> tuple[float, float, float, float, float]:
        """``(s1, lat1, s2, v1, v2)``: the continuous state the controllers see."""
        m, g = self.merger, self.target
        return (m.s, m.lat, g.s, m.speed, g.speed)


def read_car(conn: SumoConnection, vid: str) -> tuple[float, float, float, float, float, str]:
    """``(x, y, speed, acceleration, angle, lane)`` of a car (front bumper, SUMO units)."""
    v = conn.vehicle
    x, y = v.getPosition(vid)
    return (x, y, v.getSpeed(vid), v.getAcceleration(vid), v.getAngle(vid), v.getLaneID(vid))


def nearby_cars(
    positions: dict[str, tuple[float, float]],
    pair: tuple[str, str],
    centres: tuple[tuple[float, float], tuple[float, float]],
    radius: float,
) -> list[str]:
    """The ids of the cars other than the pair within ``radius`` [m] of either pair car.

    ``positions``: ``(x, y)`` of every car present; ``centres``: the pair cars' ``(x, y)``.
    Sorted by id (the order the rows are logged in).
    """
    (x1, y1), (x2, y2) = centres
    return [
        vid for vid in sorted(positions)
        if vid not in pair
        and min(math.hypot(positions[vid][0] - x1, positions[vid][1] - y1),
                math.hypot(positions[vid][0] - x2, positions[vid][1] - y2)) <= radius
    ]  # fmt: skip


def observe_pair(
    conn: SumoConnection,
    frame: MergeFrame,
    grid: GridMap,
    pair: tuple[str, str],
    prev: tuple[float, float] | None,
    *,
    positions: dict[str, tuple[float, float]] | None = None,
    radius: float = 0.0,
) -> PairObservation:
    """Read pair ``(merger, target)`` now and map it onto the grid.

    Args:
        conn: the open connection.
        frame: the merge frame.
        grid: the game's grid mapping.
        pair: vehicle ids of the merger and the target car (both present).
        prev: ``(s1, s2)`` [m] observed at the previous step (speed levels from
            displacements; ``None``: from the measured speeds).
        positions: ``(x, y)`` of every car present; with it the background cars within
            ``radius`` [m] of the pair are read too (the control step's neighbours).
        radius: see ``positions``.
    """
    r1, r2 = read_car(conn, pair[0]), read_car(conn, pair[1])
    ids: list[str] = []
    if positions is not None:
        ids = nearby_cars(positions, pair, ((r1[0], r1[1]), (r2[0], r2[1])), radius)
    raw = [r1, r2, *(read_car(conn, vid) for vid in ids)]
    sl = frame_sl(frame, [(r[0], r[1]) for r in raw])
    cars = [
        CarReading(vid, *r, s=s, lat=lat)
        for vid, r, (s, lat) in zip((*pair, *ids), raw, sl, strict=True)
    ]
    m, g = cars[0], cars[1]
    state, cells = grid.cells(m.s, m.lat, g.s, m.speed, g.speed, prev=prev)
    return PairObservation(m, g, state, cells, tuple(cars[2:]))


def sumo_outline(conn: SumoConnection, vid: str, x: float, y: float, angle: float) -> Outline:
    """The outline of SUMO car ``vid`` at front bumper ``(x, y)`` and SUMO ``angle`` [deg]."""
    veh = conn.vehicle
    return Outline(x, y, heading_from_sumo_angle(angle), veh.getLength(vid), veh.getWidth(vid))


def frame_cars(
    frame: MergeFrame,
    cars: Sequence[tuple[str, float, float, float]],
    outlines: dict[str, Outline],
) -> list[FrameCar]:
    """:class:`FrameCar` of ``(vid, s, lat, speed)`` with their outline's footprint.

    The outline's four corners are projected into the merge frame (one call for all cars).
    """
    corners = [outlines[vid].corners() for vid, *_ in cars]
    pts = [(float(x), float(y)) for c in corners for x, y in c]
    sl = np.array(frame_sl(frame, pts), dtype=np.float64).reshape(len(cars), 4, 2)
    out = []
    for (vid, s, lat, v), c in zip(cars, sl, strict=True):
        o = outlines[vid]
        out.append(FrameCar(vid, s, lat, v, o.length, o.width,
                            front=max(float(c[:, 0].max()), s), rear=float(c[:, 0].min()),
                            lo=float(c[:, 1].min()), hi=float(c[:, 1].max())))  # fmt: skip
    return out


def touching(
    conn: SumoConnection, vids: tuple[str, ...], positions: dict[str, tuple[float, float]]
) -> bool:
    """Whether a car of ``vids`` overlaps another car now (the collision flags' outlines).

    ``positions``: ``(x, y)`` of every car present. A pair whose car already touches
    another car (SUMO's drivers turn slow lane changers by up to 90 degrees) is not taken
    over: the contact is not the learned drivers' (DEVELOPERS.md).
    """
    veh = conn.vehicle
    reach = 20.0  # [m] two cars' lengths: nothing farther can touch
    near = [
        vid for vid in sorted(positions)
        if any(math.dist(positions[vid], positions[c]) <= reach for c in vids)
    ]  # fmt: skip
    outlines = {vid: sumo_outline(conn, vid, *positions[vid], veh.getAngle(vid)) for vid in near}
    return any(a in vids or b in vids for a, b in colliding_pairs(outlines))


def target_settled(
    conn: SumoConnection,
    frame: MergeFrame,
    vid: str,
    positions: dict[str, tuple[float, float]],
) -> bool:
    """Whether target-lane car ``vid`` is upright on its lane's centre (:func:`target_on_centre`).

    Its footprint is its SUMO outline (SUMO's angle) in the merge frame, its lane's centre
    where SUMO's lateral lane position says (the game's ``lane_width`` is the centre only
    where the road's lanes are that far apart: at the shipped road's westbound merge they
    are 2.8 m apart); ``positions``: ``(x, y)`` of the cars present.
    """
    x, y = positions[vid]
    veh = conn.vehicle
    outline = sumo_outline(conn, vid, x, y, veh.getAngle(vid))
    ((s, lat),) = frame_sl(frame, [(x, y)])
    (car,) = frame_cars(frame, [(vid, s, lat, 0.0)], {vid: outline})
    centre = lane_centre_lat(conn, frame, vid, lat)
    return target_on_centre(car.lo, car.hi, outline.width, centre)
