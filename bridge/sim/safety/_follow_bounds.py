"""The safety layer's speed bounds of a controlled car against non-partner leaders and followers.

Rules 2 and 3 of :mod:`._pair_bounds` (which calls them from
:func:`~bridge.sim.safety.bound_pair` for both cars of a pair, and whose docstring gives
the rules in full):

* :func:`speed_bound` (the **follow bound**, logged ``follow``): the commanded speed is at
  most SUMO's safe following speed to the car's nearest non-partner leader, from SUMO's
  ``getLeader`` and from the merge-frame positions of the pair's neighbours;
* :func:`rear_bound` (the **rear bound**, logged ``rear``): the commanded speed is at least
  the least speed from which every non-partner follower can still stop behind the car, and
  a follower SUMO does not let see the car is kept out of its reach for
  :data:`BLIND_HORIZON`.

The partner is never an obstacle here (:mod:`._partner_rules` owns its rules).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

from bridge.sim.safety._frame_cars import (
    LOOKAHEAD,
    FrameCar,
    SumoNumbers,
    edge_speed,
    min_future_gap,
    overlaps,
    sumo_blind,
)

__all__ = ["BLIND_HORIZON", "REAR_MARGIN", "rear_bound", "speed_bound"]

REAR_MARGIN = 0.5  # [m] least bumper gap a follower keeps in the rear bound's worst case
BLIND_HORIZON = 3.0  # [s] how long a car keeps out of reach of a follower blind to it


def _sumo_leader(conn: Any, car: FrameCar, partner: str) -> tuple[str, float] | None:
    """SUMO's leader of ``car`` and the bumper-to-bumper gap [m] (None: none, or the partner)."""
    res = conn.vehicle.getLeader(car.vid, LOOKAHEAD)
    if not res or not res[0] or res[0] == partner:
        return None
    return str(res[0]), float(res[1]) + float(conn.vehicle.getMinGap(car.vid))


def speed_bound(
    conn: Any,
    sumo: SumoNumbers,
    car: FrameCar,
    partner: str,
    v_cmd: float,
    lo: float,
    hi: float,
    nearby: Sequence[FrameCar],
) -> tuple[float, str]:
    """Lowest safe speed over the car's leaders and the leader that sets it."""
    # a leader already commanded in this step: the lower of its speed and its command
    speeds = {n.vid: n.speed if math.isnan(n.commanded) else min(n.speed, n.commanded)
              for n in nearby}  # fmt: skip
    leaders: dict[str, float] = {}
    for n in nearby:
        if n.vid == partner or n.vid == car.vid or n.s <= car.s:
            continue
        if overlaps(n, lo, hi):
            gap = n.rear - car.front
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
        best = sumo.within_braking(car.vid, car.speed, best)
    return best, who


def rear_bound(
    conn: Any,
    sumo: SumoNumbers,
    car: FrameCar,
    partner: str,
    v_cmd: float,
    lo: float,
    hi: float,
    nearby: Sequence[FrameCar],
) -> tuple[float, str]:
    """Least speed [m/s] at which every non-partner follower can still stop behind the car.

    A follower is a car behind (its front bumper behind the car's rear) whose footprint
    meets the band the car covers in this step. It moves on in this step as it planned
    from the car's current speed (SUMO's ``getFollowSpeed`` when SUMO sees the car as its
    leader, else its free acceleration); from the next step on both brake as hard as the
    follower can (its ``emergencyDecel``): the car is never asked to brake harder than
    that later, so the bound can always be kept. A SUMO follower whose ``getLeader`` is
    neither the car nor a car before it is *blind* to the car and does not brake for it:
    the car keeps out of its reach for ``BLIND_HORIZON`` (both at constant speed; in the
    live runs such followers drove into mergers that had braked to a stop, turned by a
    sideways step, DEVELOPERS.md). Returns ``(0, "")`` without followers;
    never more than the car's current speed (the layer does not make a car accelerate).
    """
    dt = sumo.dt
    floor, who = 0.0, ""
    for f in nearby:
        if f.vid == partner or f.vid == car.vid or f.s >= car.s:
            continue
        if not overlaps(f, lo, hi):
            continue
        gap = car.rear - f.front
        if gap < 0.0:
            continue  # alongside: not behind
        b_f = sumo.capacity(f.vid)
        v_f = sumo.step_speed(f)
        blind = False
        if not sumo.controlled(f.vid):
            blind = sumo_blind(conn, sumo, f, car, gap)
            if not blind and conn.vehicle.getLeader(f.vid, LOOKAHEAD)[0] == car.vid:
                fs = float(conn.vehicle.getFollowSpeed(
                    f.vid, f.speed, max(gap - sumo.min_gap(f.vid), 0.0), car.speed,
                    float(conn.vehicle.getApparentDecel(car.vid)), car.vid))  # fmt: skip
                v_f = max(min(v_f, fs), f.speed - b_f * dt, 0.0)

        def safe(
            v: float, gap: float = gap, v_f: float = v_f, b_f: float = b_f, blind: bool = blind
        ) -> bool:
            if blind:  # it does not brake for the car: out of its reach for BLIND_HORIZON
                return gap + (v - v_f) * (dt + BLIND_HORIZON) >= REAR_MARGIN
            return min_future_gap(gap + (v - v_f) * dt, v, b_f, v_f, b_f, dt) >= REAR_MARGIN

        hi_v = max(car.speed, 0.0)
        if v_cmd >= hi_v or safe(v_cmd):
            continue
        if not safe(hi_v):
            need = hi_v
        else:
            need = edge_speed(safe, v_cmd, hi_v)
        if need > floor:
            floor, who = need, f.vid
    return floor, who
