"""The safety layer's rules for a pair car's *partner*, in a step whose commands it changed.

How the two cars of a learned pair deal with each other is the model's: it plans their
interaction on the grid, each car expecting the other to do what the game's policy says,
and the layer (:mod:`._pair_bounds`) never treats the partner as an obstacle for that.
When the layer changes a car's speed (a SUMO car ahead, a follower behind, the lane end),
that car no longer does what its partner's model expects, and the pair's plan can bring the
two into each other where the model's own commands would not have. In such a step the
partner is an obstacle like any other car, judged with what it will actually do in this
step (its commanded speed and lateral move, both known to the layer):

* :func:`partner_speed` (the **partner bound**, logged ``partner``): a car behind its
  partner in the partner's lane band, the band the partner sweeps in this step included,
  follows it with SUMO's car following, the partner taken at the lower of its speed and
  its commanded speed;
* :func:`partner_drift_speed` (the drift bound against the partner, logged ``drift``):
  a merger that keeps its lateral cell is where the game plans it, at the cell's centre;
  on a taper SUMO carries it on with its lane's centre toward the target lane, which the
  game does not know. A merger behind its partner goes only as fast as keeps that drift
  from bringing the two within ``minGap`` where the game's plan would not have (traced
  twice, PR2 and LF: mergers carried 0.73 m sideways into their partner's rear);
* :func:`drifted_partner_speed` (the same, for the target car, logged ``drift``): where the
  merger's lane carries it toward the target lane ahead of its partner (converging lanes
  at a zipper: the lanes meet over the junction), the target car follows it in the band
  the drift sweeps it into. Without it, 10 live seeds of 300 s at the netconvert zipper
  (``python -m tests.sumo_scenarios.live_shapes``) give 5 pair collisions, each a merger
  carried beside or ahead of its partner while the layer held it in its lane;
* :func:`partner_hold` (logged ``side`` with the partner as the obstacle): the merger's
  lateral step toward the target lane is cut short at the partner's band when, at the
  bounded speeds, the two outlines end the step closer than the rear car's ``minGap`` and
  closer than at the model's own speeds: the layer never brings the pair closer together
  than the model planned, where that is within ``minGap``.

Positions after a step follow SUMO's Euler update (``front' = front + v' dt``). Measured
against the code before (live, 60 seeds, DEVELOPERS.md): most pair collisions that the
model's own joint action did not lead into came right after the layer had changed a speed.
"""

from __future__ import annotations

import math
from collections.abc import Callable

from bridge.sim.safety._frame_cars import (
    LAT_MARGIN,
    TOL,
    FrameCar,
    SumoNumbers,
    edge_speed,
    overlaps,
    swept,
)

__all__ = ["drifted_partner_speed", "partner_drift_speed", "partner_hold", "partner_speed",
           "step_gap"]


def partner_speed(
    sumo: SumoNumbers,
    car: FrameCar,
    partner: FrameCar,
    v_cmd: float,
    lo: float,
    hi: float,
    *,
    v_partner: float = math.inf,
    partner_move: float = 0.0,
) -> float:
    """Safe speed [m/s] of a pair car behind its partner (``inf``: the partner is not ahead).

    Args:
        sumo: the step's vType numbers.
        car: the car to bound, at the start of the step.
        partner: its partner, at the start of the step.
        v_cmd: the car's commanded speed [m/s].
        lo: lower edge of the band the car sweeps in this step [m] (frame ``lat``).
        hi: upper edge of that band [m].
        v_partner: the partner's commanded speed for this step [m/s] (``inf``: unknown).
        partner_move: the partner's commanded lateral move in this step [m].

    The partner is the leader when it is ahead and its footprint, swept over its lateral
    move, meets the car's band; it is taken at the lower of its speed and its commanded
    speed, braking further at its vType's ``decel`` (a car the layer slowed brakes as
    SUMO's car following does; expecting the game's 12 m/s^2 made the partner brake so
    hard that the SUMO cars behind it could not follow, DEVELOPERS.md).
    """
    p = swept(partner, partner_move) if abs(partner_move) > TOL else partner
    if partner.s <= car.s or not overlaps(p, lo, hi):
        return math.inf
    v_lead = min(partner.speed, max(v_partner, 0.0))
    fs = sumo.follow_speed(car.vid, car.speed, v_cmd, partner.rear - car.front,
                           partner.vid, v_lead, sumo.decel(partner.vid))  # fmt: skip
    return sumo.within_braking(car.vid, car.speed, fs)


def step_gap(
    sumo: SumoNumbers, merger: FrameCar, target: FrameCar, v1: float, v2: float, lat1: float
) -> tuple[float, str]:
    """The pair's bumper gap [m] at the end of this step, and the rear car's id.

    Args:
        sumo: the step's vType numbers (``dt``).
        merger: the merger at the start of the step.
        target: the target-lane car at the start of the step.
        v1: the merger's commanded speed [m/s].
        v2: the target-lane car's commanded speed [m/s].
        lat1: the merger's commanded lateral offset [m].

    Laterally the merger's footprint is swept over its move (with the lane band's margin):
    ``(inf, "")`` when it does not meet the target car's. Longitudinally both cars are
    taken at the end of the step; a negative gap is the overlap (side by side: the rear
    car is the one whose front is behind).
    """
    m = swept(merger, lat1 - merger.lat)
    if not overlaps(target, m.lo, m.hi):
        return math.inf, ""
    dt = sumo.dt
    m_front, m_rear = merger.front + v1 * dt, merger.rear + v1 * dt
    t_front, t_rear = target.front + v2 * dt, target.rear + v2 * dt
    if m_front <= t_front:
        return t_rear - m_front, merger.vid
    return m_rear - t_front, target.vid


def partner_hold(
    sumo: SumoNumbers,
    merger: FrameCar,
    target: FrameCar,
    speeds: tuple[float, float],
    model_speeds: tuple[float, float],
    lat1: float,
    lat1_hold: float,
) -> float | None:
    """The merger's lateral offset [m] held short of its partner, or ``None`` (no hold).

    Args:
        sumo: the step's vType numbers.
        merger: the merger at the start of the step.
        target: the target-lane car (its partner) at the start of the step.
        speeds: ``(v1, v2)``, the commanded speeds after the layer's bounds [m/s].
        model_speeds: ``(v1, v2)``, the model's own commanded speeds [m/s].
        lat1: the merger's commanded lateral offset [m].
        lat1_hold: the largest offset at which the merger is still on its SUMO lane [m].

    A step toward the target lane is held when, at ``speeds``, the pair ends the step
    closer than the rear car's ``minGap`` and closer than at ``model_speeds``
    (:func:`step_gap`): the layer's speeds, not the model's plan, bring the two together.
    The merger then moves at most until its footprint's margin touches the partner's band,
    and never beyond ``lat1_hold`` (the side guard's rule, :mod:`._pair_bounds`).
    """
    if lat1 <= merger.lat + TOL or target.lat <= merger.lat:
        return None
    gap, rear = step_gap(sumo, merger, target, *speeds, lat1)
    if not rear or not gap < sumo.min_gap(rear):
        return None
    if not gap < step_gap(sumo, merger, target, *model_speeds, lat1)[0] - TOL:
        return None
    room = max(target.lo - LAT_MARGIN - merger.hi - TOL, 0.0)
    new = min(merger.lat + room, lat1_hold, lat1)
    return new if new < lat1 - TOL else None


def partner_drift_speed(
    sumo: SumoNumbers,
    merger: FrameCar,
    target: FrameCar,
    v_cmd: float,
    v_target: float,
    lat1: float,
    drift: Callable[[float], float],
) -> float:
    """Most speed [m/s] at which its lane's drift does not carry the merger into its partner.

    Args:
        sumo: the step's vType numbers.
        merger: the merger at the start of the step (behind its partner, or no bound).
        target: its partner at the start of the step.
        v_cmd: the merger's commanded speed [m/s].
        v_target: the partner's commanded speed [m/s].
        lat1: the merger's commanded lateral offset [m].
        drift: ``drift(s_next)`` [m], how far its lane carries the merger toward the target
            lane when its front moves on to ``s_next`` (the engine's ``lane_drift``).

    At speed ``v`` the step is *clear* unless, at its end (:func:`step_gap`), the merger
    carried by the drift is closer to its partner than its ``minGap`` and closer than at
    ``lat1`` itself (the game's plan), or the drift alone takes its outline into the
    partner's band (the plan only within the band's margin: traced at a Lanelet2 zipper,
    a merger one cell from its partner carried 1 m into it). ``inf`` when ``v_cmd`` is
    clear; else the speed nearest ``v_cmd`` that is (at least what the merger's hardest
    braking leaves).
    """
    if target.lat <= merger.lat or target.s <= merger.s:
        return math.inf
    dt = sumo.dt

    def clear(v: float) -> bool:
        carried = max(drift(merger.s + v * dt), 0.0)
        if carried <= TOL:
            return True
        gap, rear = step_gap(sumo, merger, target, v, v_target, lat1 + carried)
        if rear != merger.vid or not gap < sumo.min_gap(rear):
            return True
        planned_hi = merger.hi + max(lat1 - merger.lat, 0.0)
        if planned_hi <= target.lo < planned_hi + carried:
            return False  # the drift alone takes the outlines into each other
        return not gap < step_gap(sumo, merger, target, v, v_target, lat1)[0] - TOL

    if clear(v_cmd):
        return math.inf
    v_lo = sumo.within_braking(merger.vid, merger.speed, 0.0)
    if v_lo >= v_cmd or not clear(v_lo):
        return min(v_lo, v_cmd)
    return edge_speed(clear, v_cmd, v_lo)


def drifted_partner_speed(
    sumo: SumoNumbers,
    target: FrameCar,
    merger: FrameCar,
    v_cmd: float,
    v_merger: float,
    lat1: float,
    drift: Callable[[float], float],
    lo: float,
    hi: float,
) -> float:
    """Safe speed [m/s] of the target car behind a merger its lane carries into its band.

    Args:
        sumo: the step's vType numbers.
        target: the target-lane car at the start of the step.
        merger: its partner, the merger, at the start of the step (ahead, or no bound).
        v_cmd: the target car's commanded speed [m/s].
        v_merger: the merger's commanded speed [m/s].
        lat1: the merger's commanded lateral offset [m].
        drift: ``drift(s_next)`` [m] (:func:`partner_drift_speed`).
        lo: lower edge of the band the target car sweeps in this step [m].
        hi: upper edge of that band [m].

    The merger's footprint is swept over its commanded move plus the drift of this step;
    when that meets the target's band the target follows it (:func:`partner_speed`).
    ``inf``: no drift, or the merger is not ahead.
    """
    carried = max(drift(merger.s + max(v_merger, 0.0) * sumo.dt), 0.0)
    if carried <= TOL:
        return math.inf
    return partner_speed(sumo, target, merger, v_cmd, lo, hi, v_partner=v_merger,
                         partner_move=lat1 - merger.lat + carried)  # fmt: skip
