"""The cars around a learned pair as the safety layer sees them, and what SUMO does with them.

:class:`FrameCar` is a car in the merge frame with its footprint; :class:`SumoNumbers`
reads (once per call) the vType numbers and car-following answers SUMO gives for it;
:func:`sumo_blind` says when SUMO's driver behind a car will not brake for it. Used by the
safety layer's bounds (:mod:`._pair_bounds`, which re-exports these names) and by the
sight assist (:mod:`._sight_assist`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Any

__all__ = [
    "CONTROLLED_SPEED_MODE",
    "LAT_MARGIN",
    "LOOKAHEAD",
    "STOP_SPEED",
    "TOL",
    "TURN_SPREAD",
    "FrameCar",
    "SumoNumbers",
    "band",
    "edge_speed",
    "min_future_gap",
    "overlaps",
    "sumo_blind",
    "swept",
    "turned",
]

LAT_MARGIN = 0.3  # [m] lateral margin of a car's lane band (as the replay clearance)
LOOKAHEAD = 100.0  # [m] SUMO getLeader look-ahead
TURN_SPREAD = 0.5  # [m] footprint wider than the car by more than this: turned (about 6 deg)
STOP_SPEED = 0.05  # [m/s] a bounded speed below this is a stop (no creeping into minGap)
TOL = 1e-9  # [m], [m/s] tolerance of the layer's position and speed comparisons
CONTROLLED_SPEED_MODE = 32  # speedMode of a car under the bridge's speed control
_HORIZON = 200  # steps of min_future_gap (100 s at 0.5 s: every stop at <= 50 m/s)


@dataclass(frozen=True)
class FrameCar:
    """A car in the merge frame at the start of a step.

    ``front``, ``rear``, ``lo`` and ``hi`` are the car's footprint in the merge frame (its
    outline's corners projected); without them the footprint is the upright rectangle of
    ``length`` x ``width`` behind ``(s, lat)``. A car that SUMO turned while it moved sideways
    at low speed, or one standing at an angle, covers more of the neighbouring lane than
    its width says: the footprint keeps it in the bands it really covers.
    """

    vid: str
    """SUMO vehicle id."""
    s: float
    """Front-bumper position along the carriageway [m]."""
    lat: float
    """Lateral offset from the ending-lane centre toward the target lane [m]."""
    speed: float
    """Speed [m/s]."""
    length: float
    """Length [m]."""
    width: float
    """Width [m]."""
    front: float = math.nan
    """Largest ``s`` of the footprint [m] (default ``s``)."""
    rear: float = math.nan
    """Smallest ``s`` of the footprint [m] (default ``s - length``)."""
    lo: float = math.nan
    """Smallest ``lat`` of the footprint [m] (default ``lat - width / 2``)."""
    hi: float = math.nan
    """Largest ``lat`` of the footprint [m] (default ``lat + width / 2``)."""
    controlled: bool = field(default=False, compare=False)
    """Unused by the layer (it asks SUMO's speed mode); kept for callers' bookkeeping."""
    commanded: float = math.nan
    """Speed [m/s] the bridge has already commanded this car for the coming step (a car of
    another controlled pair, bounded earlier in the same step); ``nan``: not known."""

    def __post_init__(self) -> None:
        for name in ("s", "lat", "speed", "length", "width"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"FrameCar.{name}: expected a finite number ({self.vid})")
        defaults = {"front": self.s, "rear": self.s - self.length,
                    "lo": self.lat - self.width / 2, "hi": self.lat + self.width / 2}  # fmt: skip
        for name, value in defaults.items():
            if math.isnan(getattr(self, name)):
                object.__setattr__(self, name, value)
            elif not math.isfinite(getattr(self, name)):
                raise ValueError(f"FrameCar.{name}: expected a finite number ({self.vid})")
        if not (math.isnan(self.commanded) or (math.isfinite(self.commanded)
                                                and self.commanded >= 0.0)):  # fmt: skip
            raise ValueError(f"FrameCar.commanded: expected nan or a speed >= 0 ({self.vid})")
        if self.rear > self.front or self.lo > self.hi:
            raise ValueError(f"FrameCar: footprint with rear > front or lo > hi ({self.vid})")


def min_future_gap(
    gap: float, v_lead: float, b_lead: float, v_fol: float, b_fol: float, dt: float
) -> float:
    """Smallest bumper gap [m] while a leader and its follower both brake to a stop.

    Both cars start from the given speeds [m/s] and brake at ``b_lead`` and ``b_fol``
    [m/s^2] from the next step on, SUMO's Euler update (``x' = x + v' * dt``). The gap is
    smallest either at a step where the follower is still faster, or when it stands.
    """
    best = g = gap
    vl, vf = v_lead, v_fol
    for _ in range(_HORIZON):
        if vf <= 0.0:
            break
        vl = max(vl - b_lead * dt, 0.0)
        vf = max(vf - b_fol * dt, 0.0)
        g += (vl - vf) * dt
        best = min(best, g)
    return best


def turned(lo: float, hi: float, width: float) -> bool:
    """Whether a car whose footprint spans ``[lo, hi]`` [m] across the lanes is turned.

    Its footprint is wider than the car (``width`` [m]) by more than ``TURN_SPREAD``: a car
    SUMO turned while it moved sideways at low speed, its rear still reaching into the lane
    it came from (SUMO keeps a car's back on the path its front took).
    """
    return hi - lo > width + TURN_SPREAD


def overlaps(n: FrameCar, lo: float, hi: float) -> bool:
    """Whether ``n``'s footprint meets the lateral band ``[lo, hi]`` (with the margin)."""
    return n.hi > lo - LAT_MARGIN and n.lo < hi + LAT_MARGIN


def band(car: FrameCar, lat_to: float) -> tuple[float, float]:
    """Lateral band [m] a car's footprint sweeps moving from its ``lat`` to ``lat_to``."""
    return _widened(car, lat_to - car.lat)


def swept(car: FrameCar, move: float) -> FrameCar:
    """``car`` with its footprint covering a lateral move of ``move`` [m] (frame ``lat``).

    A SUMO car changing lanes moves ``getLateralSpeed * dt`` sideways in the coming step,
    and SUMO turns it while it does: judged at its footprint at the start of the step, a
    car in the lane beyond reaches a pair car the layer had found clear (DEVELOPERS.md).
    """
    lo, hi = _widened(car, move)
    return replace(car, lo=lo, hi=hi)


def _widened(car: FrameCar, d: float) -> tuple[float, float]:
    return car.lo + min(d, 0.0), car.hi + max(d, 0.0)


class SumoNumbers:
    """Cached vType numbers of the cars of one call (one libsumo call each)."""

    def __init__(self, conn: Any, brake: float, dt: float) -> None:
        self.veh = conn.vehicle
        self.dt = dt
        self.brake = brake
        self._cache: dict[tuple[str, str], Any] = {}

    def _get(self, what: str, vid: str) -> Any:
        key = (what, vid)
        if key not in self._cache:
            self._cache[key] = getattr(self.veh, what)(vid)
        return self._cache[key]

    def min_gap(self, vid: str) -> float:
        """Standstill gap ``minGap`` of ``vid`` [m]."""
        return float(self._get("getMinGap", vid))

    def emergency_decel(self, vid: str) -> float:
        """``emergencyDecel`` of ``vid`` [m/s^2]."""
        return float(self._get("getEmergencyDecel", vid))

    def decel(self, vid: str) -> float:
        """Comfortable braking ``decel`` of ``vid`` [m/s^2]."""
        return float(self._get("getDecel", vid))

    def accel(self, vid: str) -> float:
        """Acceleration ``accel`` of ``vid`` [m/s^2]."""
        return float(self._get("getAccel", vid))

    def controlled(self, vid: str) -> bool:
        """Whether ``vid`` runs under the bridge's speed control (:data:`CONTROLLED_SPEED_MODE`)."""
        return int(self._get("getSpeedMode", vid)) == CONTROLLED_SPEED_MODE

    def leader_decel(self, vid: str) -> float:
        """The braking a follower must expect of ``vid`` [m/s^2]."""
        d = self.decel(vid)
        return max(d, self.brake) if self.controlled(vid) else d

    def capacity(self, vid: str) -> float:
        """The hardest braking of ``vid`` [m/s^2] (``emergencyDecel``, or the game's)."""
        e = self.emergency_decel(vid)
        return max(e, self.brake) if self.controlled(vid) else e

    def within_braking(self, vid: str, v: float, v_safe: float) -> float:
        """``v_safe`` [m/s], never below what ``vid`` at ``v`` can brake to in one step.

        The car brakes at most at the larger of the game's hardest braking and its
        ``emergencyDecel``; a speed below ``STOP_SPEED`` is a stop.
        """
        fs = max(v_safe, v - max(self.brake, self.emergency_decel(vid)) * self.dt)
        return fs if fs >= STOP_SPEED else 0.0

    def next_speed(self, vid: str, v: float) -> float:
        """Speed [m/s] of a car after this step if it does not react (at most ``accel``)."""
        return v if self.controlled(vid) else v + self.accel(vid) * self.dt

    def step_speed(self, car: FrameCar) -> float:
        """Speed [m/s] of ``car`` after this step: its command when known.

        A car of another pair bounded earlier in the step moves as it was commanded
        (:attr:`FrameCar.commanded`); any other car as :meth:`next_speed` says.
        """
        if not math.isnan(car.commanded):
            return car.commanded
        return self.next_speed(car.vid, car.speed)

    def follow_speed(
        self, vid: str, v: float, v_cmd: float, gap: float, leader: str, v_leader: float,
        b_leader: float | None = None,
    ) -> float:
        """Safe speed of ``vid`` behind ``leader`` at bumper gap ``gap`` (see module doc).

        ``b_leader`` [m/s^2]: the braking expected of the leader (default
        :meth:`leader_decel`).
        """
        if gap <= 0.0:
            return 0.0
        net = gap - self.min_gap(vid)
        b = self.leader_decel(leader) if b_leader is None else b_leader
        fs = self.krauss(vid, v, v_cmd, net, v_leader, b, leader)
        fs = min(fs, gap / self.dt)
        return fs if fs >= STOP_SPEED else 0.0

    def krauss(self, vid: str, v: float, v_cmd: float, net: float, v_leader: float,
               b_leader: float, leader: str = "") -> float:  # fmt: skip
        """SUMO's ``getFollowSpeed`` [m/s] at net gap ``net`` [m] (``leader`` ``""``: none).

        ``getFollowSpeed`` also caps its answer at ``v + accel * dt``; when that cap binds
        the speed is asked again with the commanded speed as the current one (module doc).
        """
        fs = float(self.veh.getFollowSpeed(vid, v, net, v_leader, b_leader, leader))
        if fs >= v + self.accel(vid) * self.dt - 1e-6 and v_cmd > fs:
            fs = float(self.veh.getFollowSpeed(vid, v_cmd, net, v_leader, b_leader, leader))
        return fs


def sumo_blind(conn: Any, sumo: SumoNumbers, f: FrameCar, car: FrameCar, gap: float) -> bool:
    """Whether SUMO's driver ``f``, ``gap`` [m] behind ``car``'s rear, will not brake for it.

    SUMO's car following brakes for the leader its lane bookkeeping names
    (``vehicle.getLeader``), and in the sublane model only where that leader's *upright*
    extent (its lateral position +- half its width; SUMO ignores the car's angle) meets
    the driver's own. A car turned while it moved sideways at low speed reaches into lanes
    where it is neither (DEVELOPERS.md): ``f`` is blind to it when its leader is neither
    the car nor a car before it, or is the car without upright overlap.
    """
    lead = conn.vehicle.getLeader(f.vid, LOOKAHEAD)
    if not lead:
        return True
    if lead[0] == car.vid:
        return abs(f.lat - car.lat) >= (f.width + car.width) / 2
    return float(lead[1]) + sumo.min_gap(f.vid) > gap


def edge_speed(ok: Callable[[float], bool], bad: float, good: float) -> float:
    """The speed nearest ``bad`` at which ``ok`` holds (40 halvings of ``[bad, good]``).

    ``ok`` is monotone between ``bad`` (where it fails) and ``good`` (where it holds).
    """
    for _ in range(40):
        mid = 0.5 * (bad + good)
        if ok(mid):
            good = mid
        else:
            bad = mid
    return good
