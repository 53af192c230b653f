"""The safety layer around a learned pair: it keeps the controlled cars out of other traffic.

A learned pair is a model of two drivers who see each other and nothing else. The layer
sits between the model's intended commands and SUMO (:func:`bound_pair` is called by
:mod:`bridge.sim.cosim` where a pair's commands are applied) and changes them only where
they would drive a controlled car into a car that is *not its partner*:

1. **Lateral gate** (the merger only). A lateral move toward the target lane *starts*
   (leaves the ending-lane cell) only when every non-partner car on the target side of
   the merger (``lat`` above the merger's) whose lane band meets the merger's band
   anywhere between the commanded offset and the target-lane centre leaves a safe gap:
   the merger checks the target-lane gap as if it were already there, so that it waits
   in its own lane, not straddling the lane line (where SUMO may move a straddling car on
   its own at a lane taper, see README). A move under way is not held: a merger held
   astride the lane line and then released to SUMO can stop there for good and block the
   ending lane (``/work/shared/notes/sumo.md``; measured on the paper replays, README);
   the follow bound still applies to it. A safe gap means:
   no longitudinal overlap; at least the standstill gap ``minGap`` of the rear car;
   a car ahead must not force the merger to brake harder than its vType's
   ``emergencyDecel`` (SUMO's car-following answer ``vehicle.getFollowSpeed`` for the
   merger behind it), and a car behind must not have to brake harder than its own
   ``emergencyDecel`` for the merger (its ``getFollowSpeed`` with the merger's commanded
   speed as the leader speed): no collision, with SUMO's car-following numbers. (With the
   comfortable ``decel`` instead, mergers waited for gaps that dense traffic at the merge
   does not offer and stood at the lane end: README.)
   A held move keeps the merger on the centre of its current lateral cell.
2. **Follow bound** (both cars). The commanded speed ``v'`` of each controlled car is at
   most the safe following speed to its nearest non-partner leader: the car whose front
   bumper is ahead and whose lane band overlaps the band the car sweeps in this step.
   Leaders come from two sources, and the smaller bound wins: SUMO's own
   ``vehicle.getLeader`` (it sees the road ahead beyond the logged neighbours), and the
   merge-frame positions of the pair's neighbours, because SUMO does not see a car that
   straddles two lanes while it is still on its old lane (``/work/shared/notes/sumo.md``).
   The bound is SUMO's ``getFollowSpeed`` of the controlled car's vType (Krauss with its
   ``tau`` and ``decel``; the leader's ``decel``, or the game's hardest braking for a
   leader under the bridge's control, i.e. in speedMode 32), and never more than the
   speed that would reach the leader's current rear bumper within the step (``gap / dt``):
   SUMO caps its answer from below by an emergency deceleration, which is not safe when
   the gap is already gone. It never asks for more braking than the car can give in one
   step (the larger of the game's hardest braking and the vType's ``emergencyDecel``).
   A bound below ``STOP_SPEED`` is a stop.
   ``getFollowSpeed`` also caps its answer at ``v + accel * dt`` (the vType's
   acceleration); that cap is not a safety bound, so when it binds the speed is asked
   again with the commanded speed as the current one.

The partner is never an obstacle: how the two pair cars deal with each other is the
model's. Each override is returned as an :class:`Override` (which bound, the obstacle,
by how much); :mod:`bridge.sim.cosim` logs it in ``steps.csv`` (``safety_override``,
``safety_speed_cut``, ``safety_lat_held``) and counts it in the interaction summary
(``safety_overrides``).

**Overrides and the online level inference.** The observer's level posterior (paper
eq. 5) is updated with the action the *model chose*, also at a step whose command the
layer changed, and that step is flagged in ``steps.csv``. The posterior is the model's
belief about the drivers' reasoning; the layer is not part of the drivers, and its
override is not an action of the game (a bounded speed is in general no speed level of
the grid). The next step's grid state is read back from SUMO, so what the layer did is
seen there.

``safety = False`` (``qlk-sumo simulate --safety off``, ``[experiment.simulation] safety =
"off"``) does not call the layer at all: the pure-model behaviour, with the trajectories
of the bridge before the layer existed.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

__all__ = [
    "BOUNDS",
    "FrameCar",
    "Override",
    "PairCommand",
    "bound_pair",
    "log_fields",
]

BOUNDS = ("follow", "lane_gap")
"""Names of the layer's bounds (:attr:`Override.bound`)."""
LAT_MARGIN = 0.3  # [m] lateral margin of a car's lane band (as the replay clearance)
LOOKAHEAD = 100.0  # [m] SUMO getLeader look-ahead
STOP_SPEED = 0.05  # [m/s] a bounded speed below this is a stop (no creeping into minGap)
CONTROLLED_SPEED_MODE = 32  # speedMode of a car under the bridge's speed control
_EPS = 1e-9


@dataclass(frozen=True)
class FrameCar:
    """A car in the merge frame at the start of a step."""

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

    def __post_init__(self) -> None:
        for name in ("s", "lat", "speed", "length", "width"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"FrameCar.{name}: expected a finite number ({self.vid})")


@dataclass(frozen=True)
class PairCommand:
    """The commands of one pair for the next step."""

    speed1: float
    """Merger's speed after the step [m/s]."""
    speed2: float
    """Target-lane car's speed after the step [m/s]."""
    lat1: float
    """Merger's lateral offset after the step [m] (the centre of the chosen cell)."""
    lat1_keep: float
    """Merger's lateral offset if its lateral move is held [m] (centre of its cell)."""


@dataclass(frozen=True)
class Override:
    """One change the layer made to a pair's commands."""

    role: str
    """``merger`` or ``target``."""
    bound: str
    """``follow`` (speed bound) or ``lane_gap`` (lateral move held)."""
    obstacle: str
    """Vehicle id of the car the bound protects."""
    amount: float
    """``follow``: speed taken off the command [m/s]; ``lane_gap``: lateral move held [m]."""


def _band_overlap(lat: float, width: float, lo: float, hi: float, own_width: float) -> bool:
    """Whether a car at ``lat`` overlaps the band swept by a car between ``lo`` and ``hi``."""
    half = (width + own_width) / 2 + LAT_MARGIN
    return lat > lo - half and lat < hi + half


class _Sumo:
    """Cached vType numbers of the cars of one call (one libsumo call each)."""

    def __init__(self, conn: Any, brake: float, dt: float) -> None:
        self.veh = conn.vehicle
        self.dt = dt
        self.brake = brake
        self._cache: dict[tuple[str, str], float] = {}

    def _get(self, what: str, vid: str) -> float:
        key = (what, vid)
        if key not in self._cache:
            self._cache[key] = float(getattr(self.veh, what)(vid))
        return self._cache[key]

    def min_gap(self, vid: str) -> float:
        return self._get("getMinGap", vid)

    def emergency_decel(self, vid: str) -> float:
        return self._get("getEmergencyDecel", vid)

    def decel(self, vid: str) -> float:
        return self._get("getDecel", vid)

    def leader_decel(self, vid: str) -> float:
        """The braking a follower must expect of ``vid`` [m/s^2]."""
        d = self.decel(vid)
        controlled = self._get("getSpeedMode", vid) == CONTROLLED_SPEED_MODE
        return max(d, self.brake) if controlled else d

    def follow_speed(
        self, vid: str, v: float, v_cmd: float, gap: float, leader: str, v_leader: float
    ) -> float:
        """Safe speed of ``vid`` behind ``leader`` at bumper gap ``gap`` (see module doc)."""
        if gap <= 0.0:
            return 0.0
        net = gap - self.min_gap(vid)
        bl = self.leader_decel(leader)
        fs = float(self.veh.getFollowSpeed(vid, v, net, v_leader, bl, leader))
        free = v + self._get("getAccel", vid) * self.dt
        if fs >= free - 1e-6 and v_cmd > fs:
            fs = float(self.veh.getFollowSpeed(vid, v_cmd, net, v_leader, bl, leader))
        fs = min(fs, gap / self.dt)
        return fs if fs >= STOP_SPEED else 0.0


def _lane_gap_conflict(sumo: _Sumo, m: FrameCar, v_cmd: float, n: FrameCar, dt: float) -> bool:
    """Whether the merger entering ``n``'s lane band now leaves an unsafe gap (module doc)."""
    ahead = n.s - n.length - m.s  # bumper gap, n ahead of the merger
    behind = m.s - m.length - n.s  # bumper gap, n behind the merger
    if ahead < 0.0 and behind < 0.0:
        return True  # side by side
    if ahead >= 0.0:
        if ahead < sumo.min_gap(m.vid):
            return True
        fs = sumo.follow_speed(m.vid, m.speed, max(v_cmd, m.speed), ahead, n.vid, n.speed)
        return fs < m.speed - sumo.emergency_decel(m.vid) * dt - 1e-6
    if behind < sumo.min_gap(n.vid):
        return True
    fs = sumo.follow_speed(n.vid, n.speed, n.speed, behind, m.vid, v_cmd)
    return fs < n.speed - sumo.emergency_decel(n.vid) * dt - 1e-6


def _sumo_leader(conn: Any, car: FrameCar, partner: str) -> tuple[str, float] | None:
    """SUMO's leader of ``car`` and the bumper-to-bumper gap [m] (None: none, or the partner)."""
    res = conn.vehicle.getLeader(car.vid, LOOKAHEAD)
    if not res or not res[0] or res[0] == partner:
        return None
    return str(res[0]), float(res[1]) + float(conn.vehicle.getMinGap(car.vid))


def _speed_bound(
    conn: Any,
    sumo: _Sumo,
    car: FrameCar,
    partner: str,
    v_cmd: float,
    lo: float,
    hi: float,
    nearby: Sequence[FrameCar],
) -> tuple[float, str]:
    """Lowest safe speed over the car's leaders and the leader that sets it."""
    speeds = {n.vid: n.speed for n in nearby}
    leaders: dict[str, float] = {}
    for n in nearby:
        if n.vid == partner or n.vid == car.vid or n.s <= car.s:
            continue
        if _band_overlap(n.lat, n.width, lo, hi, car.width):
            gap = n.s - n.length - car.s
            if gap < leaders.get(n.vid, math.inf):
                leaders[n.vid] = gap
    if leaders:  # the nearest one in the merge frame
        vid = min(leaders, key=lambda k: (leaders[k], k))
        leaders = {vid: leaders[vid]}
    sumo_lead = _sumo_leader(conn, car, partner)
    if sumo_lead is not None:
        lid, gap = sumo_lead
        leaders[lid] = min(gap, leaders.get(lid, math.inf))
    best, who = math.inf, ""
    for lid in sorted(leaders):
        v_lead = speeds[lid] if lid in speeds else float(conn.vehicle.getSpeed(lid))
        fs = sumo.follow_speed(car.vid, car.speed, v_cmd, leaders[lid], lid, v_lead)
        if fs < best:
            best, who = fs, lid
    if who:  # never brake harder than the car can: the game's hardest braking
        best = max(best, car.speed - max(sumo.brake, sumo.emergency_decel(car.vid)) * sumo.dt)
        best = best if best >= STOP_SPEED else 0.0
    return best, who


def bound_pair(
    conn: Any,
    merger: FrameCar,
    target: FrameCar,
    intended: PairCommand,
    nearby: Sequence[FrameCar],
    *,
    dt: float,
    target_lat: float,
    brake: float = 0.0,
) -> tuple[PairCommand, tuple[Override, ...]]:
    """Bound a pair's intended commands (rules in the module doc).

    Args:
        conn: the open SUMO connection (read only: vType numbers, ``getLeader``,
            ``getFollowSpeed``).
        merger: the merger at the start of the step.
        target: the target-lane car at the start of the step.
        intended: the model's commands.
        nearby: the other cars near the pair (the partner excluded or not: it is skipped).
        dt: step length [s].
        target_lat: merge-frame offset of the target-lane centre [m] (the game's
            ``lane_width``).
        brake: hardest braking of a controlled car [m/s^2] (the game's); a leader is
            controlled when it runs under :data:`CONTROLLED_SPEED_MODE`.

    Returns:
        ``(command, overrides)``: the command to apply (``intended`` itself when nothing
        changed) and the overrides, merger first.
    """
    sumo = _Sumo(conn, brake, dt)
    out: list[Override] = []
    cmd = intended
    others = [n for n in nearby if n.vid not in (merger.vid, target.vid)]
    starting = cmd.lat1_keep <= _EPS  # the move leaves the ending-lane cell
    if starting and cmd.lat1 > cmd.lat1_keep + _EPS and cmd.lat1 > merger.lat + _EPS:
        lo, hi = min(cmd.lat1, target_lat), max(cmd.lat1, target_lat)
        beside = [
            n for n in others
            if n.lat > merger.lat + _EPS and _band_overlap(n.lat, n.width, lo, hi, merger.width)
        ]  # fmt: skip
        for n in sorted(beside, key=lambda c: (abs(c.s - merger.s), c.vid)):
            if _lane_gap_conflict(sumo, merger, cmd.speed1, n, dt):
                out.append(Override("merger", "lane_gap", n.vid, cmd.lat1 - cmd.lat1_keep))
                cmd = replace(cmd, lat1=cmd.lat1_keep)
                break
    lo1, hi1 = min(merger.lat, cmd.lat1), max(merger.lat, cmd.lat1)
    v1, who1 = _speed_bound(conn, sumo, merger, target.vid, cmd.speed1, lo1, hi1, others)
    if v1 < cmd.speed1 - _EPS:
        out.append(Override("merger", "follow", who1, cmd.speed1 - v1))
        cmd = replace(cmd, speed1=v1)
    v2, who2 = _speed_bound(
        conn, sumo, target, merger.vid, cmd.speed2, target.lat, target.lat, others
    )
    if v2 < cmd.speed2 - _EPS:
        out.append(Override("target", "follow", who2, cmd.speed2 - v2))
        cmd = replace(cmd, speed2=v2)
    return cmd, tuple(out)


def log_fields(overrides: Sequence[Override], role: str) -> tuple[str, float, float]:
    """``steps.csv`` fields of one car's overrides.

    Returns ``(safety_override, safety_speed_cut [m/s], safety_lat_held [m])``:
    ``safety_override`` joins ``bound:obstacle`` of the car's overrides with ``;`` (empty:
    the model's command was applied unchanged).
    """
    mine = [o for o in overrides if o.role == role]
    text = ";".join(f"{o.bound}:{o.obstacle}" for o in mine)
    cut = sum(o.amount for o in mine if o.bound == "follow")
    held = sum(o.amount for o in mine if o.bound == "lane_gap")
    return text, cut, held
