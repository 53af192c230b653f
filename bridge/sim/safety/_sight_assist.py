"""SUMO drivers who have lost a controlled car: the leader SUMO does not give them.

SUMO's car following brakes for the leader SUMO's lane bookkeeping names
(``vehicle.getLeader``), and in the sublane model only where that leader's upright extent
(lateral position +- half its width; SUMO ignores the angle) meets the driver's own. A
controlled car that moved sideways at low speed stands turned (SUMO turns a car by
``atan(v_lat / v)``), its rear reaching back into the lane beside it: the SUMO driver
there either has no leader (SUMO keeps the car's back on the lane before the one its
front is on) or has the car as its leader without upright overlap, and drives into it
(DEVELOPERS.md, "SUMO drivers who lose a pair car"; :func:`._frame_cars.sumo_blind`).
The safety layer's rear bound keeps a *moving* car out of such a driver's reach; a
standing car it cannot help. Behind a turned car even a driver whose ``getLeader`` names
the car with upright overlap was seen to drive on into it without braking (traced,
DEVELOPERS.md): behind a turned car no driver is taken to see it. Nor is a driver behind a
car that SUMO has on another lane: one whose ``getLeader`` named an upright merger astride
the lane line, on the lane beside, drove into it braking at its comfortable ``decel`` only.

This module gives such a driver, for one step, the speed SUMO's own car following
(``vehicle.getFollowSpeed``, the driver's vType) gives it behind that car, had SUMO named
the car as its leader: the driver stays SUMO's, with the leader it should have seen. It
is commanded with ``setSpeed`` under :data:`ASSIST_SPEED_MODE` (SUMO's safe speeds and
acceleration still apply; the braking is limited to the driver's ``emergencyDecel`` here,
as SUMO's car following limits it), and given back (``setSpeed(-1)`` and its own speed
mode) at the start of the next step unless it is still blind then.

Pure functions over the layer's :class:`~bridge.sim.safety.FrameCar` plus the connection;
:class:`SightAssist` keeps which drivers are commanded.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from bridge.sim.safety._frame_cars import FrameCar, SumoNumbers, overlaps, sumo_blind, turned

__all__ = ["ASSIST_SPEED_MODE", "Assist", "SightAssist", "beside_lane", "blind_assists"]

ASSIST_SPEED_MODE = 27  # SUMO's default 31 without bit 2: commanded braking not capped at decel


@dataclass(frozen=True)
class Assist:
    """One SUMO driver given the speed of its lost leader for one step."""

    vid: str
    """The SUMO driver."""
    leader: str
    """The controlled car SUMO does not let it see."""
    speed: float
    """Its commanded speed for the step [m/s]."""
    cut: float
    """How much below its current speed [m/s] (negative: it may still speed up)."""


def beside_lane(conn: Any, driver: str, car: str) -> bool:
    """Whether SUMO has ``car`` on another lane index than ``driver``.

    The car then reaches into the driver's lane from beside it, seen only through SUMO's
    sublane bookkeeping.

    Traced (PR2, seed 8, DEVELOPERS.md): a merger standing upright astride the lane line on
    the target lane, reaching 0.7 m into the ending lane; the SUMO driver behind it on the
    ending lane, ``getLeader`` naming the merger at 24, 15, 8 and 1 m with their upright
    extents meeting, braked at its comfortable ``decel`` only (20.5 -> 11.5 m/s in 2 s)
    and drove into it: SUMO's car following did not brake for the car ``getLeader`` named.
    """
    veh = conn.vehicle
    return int(veh.getLaneIndex(driver)) != int(veh.getLaneIndex(car))


def blind_assists(
    conn: Any,
    sumo: SumoNumbers,
    cars: Sequence[tuple[FrameCar, float, float]],
    nearby: Sequence[FrameCar],
) -> list[Assist]:
    """The SUMO drivers blind to a controlled car that would have to brake for it.

    Args:
        conn: the open SUMO connection (read only here).
        sumo: cached vType numbers of the step.
        cars: ``(car, lo, hi)`` of the controlled cars: the car at the start of the step and
            the lateral band [m] it covers in the step.
        nearby: the other cars near them.

    A driver is behind a car (front bumper behind its rear) with its footprint in the car's
    band, not under the bridge's control, and blind to it
    (:func:`._frame_cars.sumo_blind`), or the car is turned
    (:func:`bridge.sim.safety.turned`): behind a turned car SUMO's driver was seen to
    drive on although ``getLeader`` named the car with upright overlap (module doc), or the
    car is on another lane than the driver (:func:`beside_lane`). It is
    assisted when SUMO's car following behind the car (gap and speeds now, the car braking
    as the layer expects of a controlled car) is below the most it could reach in the step.
    Several cars: the least speed.
    """
    dt = sumo.dt
    best: dict[str, Assist] = {}
    ids = {c.vid for c, *_ in cars}
    for car, lo, hi in cars:
        unseen = turned(car.lo, car.hi, car.width)  # behind it no driver is taken to see it
        for f in nearby:
            if f.vid in ids or f.s >= car.s or not overlaps(f, lo, hi):
                continue
            gap = car.rear - f.front
            if gap < 0.0 or sumo.controlled(f.vid):
                continue
            if not (unseen or beside_lane(conn, f.vid, car.vid)
                    or sumo_blind(conn, sumo, f, car, gap)):
                continue  # SUMO lets it see the car, or a car before it
            net = max(gap - sumo.min_gap(f.vid), 0.0)
            fs = float(conn.vehicle.getFollowSpeed(
                f.vid, f.speed, net, car.speed, sumo.leader_decel(car.vid), car.vid))  # fmt: skip
            fs = max(fs, f.speed - sumo.emergency_decel(f.vid) * dt, 0.0)
            if fs >= f.speed + sumo.accel(f.vid) * dt - 1e-6:
                continue  # it would not have braked for the car in this step
            if f.vid not in best or fs < best[f.vid].speed:
                best[f.vid] = Assist(f.vid, car.vid, fs, f.speed - fs)
    return [best[v] for v in sorted(best)]


class SightAssist:
    """The drivers commanded by :func:`blind_assists` in the current step.

    :meth:`release` at the start of each step gives them back; :meth:`apply` commands
    this step's.
    """

    def __init__(self) -> None:
        self.saved: dict[str, int] = {}  # vid -> its speed mode before the assist

    def release(self, conn: Any, present: set[str]) -> None:
        """Give every assisted driver back to SUMO (those still in the network)."""
        for vid in sorted(self.saved):
            if vid in present:
                conn.vehicle.setSpeed(vid, -1)
                conn.vehicle.setSpeedMode(vid, self.saved[vid])
        self.saved.clear()

    def apply(self, conn: Any, assists: Sequence[Assist]) -> None:
        """Command this step's assists (the least speed per driver)."""
        least: dict[str, float] = {}
        for a in assists:
            least[a.vid] = min(least.get(a.vid, a.speed), a.speed)
        for vid in sorted(least):
            if vid not in self.saved:
                self.saved[vid] = int(conn.vehicle.getSpeedMode(vid))
            conn.vehicle.setSpeedMode(vid, ASSIST_SPEED_MODE)
            conn.vehicle.setSpeed(vid, least[vid])
