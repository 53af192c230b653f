"""The safety layer's drift rules: where the merger's own lane carries it toward the target lane.

Rule 4 of :mod:`._pair_bounds` and its final check. A merger on an ending lane is carried
sideways by its lane (a taper, the converging junction lanes of a zipper): :func:`drift_speed`
keeps that carry out of non-partner cars whose gap is not safe one step ahead
(:func:`lane_gap_conflict`, the lateral gate's and the side guard's rule),
:func:`carry_beyond` says how far the lane carries the merger beyond its command, and
:func:`final_drift` judges the drift again at the merger's final command.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import replace

from bridge.sim.safety._follow_bounds import REAR_MARGIN
from bridge.sim.safety._frame_cars import (
    LAT_MARGIN,
    TOL,
    FrameCar,
    SumoNumbers,
    edge_speed,
    min_future_gap,
    overlaps,
)
from bridge.sim.safety._override_log import Override, PairCommand
from bridge.sim.safety._partner_rules import partner_drift_speed

__all__ = ["carry_beyond", "drift_speed", "final_drift", "lane_gap_conflict",
           "stays_on_its_lane"]


def lane_gap_conflict(
    sumo: SumoNumbers,
    m: FrameCar,
    v_cmd: float,
    n: FrameCar,
    dt: float,
    *,
    steps: int,
    under_way: bool = False,
) -> bool:
    """Whether the merger entering ``n``'s lane band leaves an unsafe gap (module doc).

    Judged when the merger's footprint meets ``n``'s band, ``steps`` steps from now: until
    then ``n`` does not react (it may accelerate; a car already commanded in this step moves
    at its command in it) and the merger keeps ``v_cmd``. A car
    ahead must leave the merger room to stop behind it when both brake as hard as they
    can; a car behind must be able to stop behind the merger with its comfortable
    ``decel`` while the merger brakes as hard as that car's ``emergencyDecel`` (``under_way``,
    a step of a move already started: with its ``emergencyDecel`` too, the rear bound's
    worst case); no overlap, and at least each rear car's ``minGap``.
    """
    v_n = n.speed
    n_front, n_rear = n.front, n.rear
    for k in range(steps):  # a car already commanded in this step moves as commanded
        v_n = sumo.step_speed(n) if k == 0 else sumo.next_speed(n.vid, v_n)
        n_front, n_rear = n_front + v_n * dt, n_rear + v_n * dt
    m_front, m_rear = m.front + v_cmd * dt * steps, m.rear + v_cmd * dt * steps
    ahead, behind = n_rear - m_front, m_rear - n_front
    if ahead < 0.0 and behind < 0.0:
        return True  # side by side
    if ahead >= 0.0:
        if ahead < sumo.min_gap(m.vid):
            return True
        g = min_future_gap(ahead, v_n, sumo.capacity(n.vid), v_cmd,
                           sumo.emergency_decel(m.vid), dt)  # fmt: skip
        return g < REAR_MARGIN
    if behind < sumo.min_gap(n.vid):
        return True
    b_n = sumo.decel(n.vid) if not (under_way or sumo.controlled(n.vid)) else sumo.capacity(n.vid)
    g = min_future_gap(behind, v_cmd, sumo.emergency_decel(n.vid), v_n, b_n, dt)
    return g < REAR_MARGIN


def stays_on_its_lane(m: FrameCar, cmd: PairCommand) -> bool:
    """Whether the merger is still on its ending lane after the step.

    It is on one now (``lat1_hold`` finite) and is commanded no further toward the target
    lane than its hold, or than it already is: SUMO puts a car onto the next lane only
    when a lateral move takes its centre past its lane's edge; the lane's drift carries it
    along on the same lane. (Judged by the hold alone, a merger the taper had already
    carried past its hold and that kept its cell was left to the drift: traced, PR2 seed
    22, carried 0.98 m into a car beside; DEVELOPERS.md.)
    """
    return cmd.lat1_hold < math.inf and cmd.lat1 <= max(cmd.lat1_hold, m.lat) + TOL


def carry_beyond(
    drift: Callable[[float], float], m: FrameCar, cmd: PairCommand
) -> Callable[[float], float]:
    """How far [m] the lane carries the merger beyond its commanded ``lat1``, by ``s_next``.

    A merger that stays on its lane is carried by its lane's whole drift. One that moves
    over lands at the farther of its command and its lane's drift (the bridge's request
    aims short by the drift, :func:`bridge.sim.engine`'s ``moving_request``): at a zipper,
    where the junction lanes converge, the drift outruns a one-cell move.
    """
    if stays_on_its_lane(m, cmd):
        return drift
    return lambda s_next: max(m.lat + drift(s_next) - cmd.lat1, 0.0)


def drift_speed(
    sumo: SumoNumbers,
    m: FrameCar,
    cmd: PairCommand,
    v_cmd: float,
    others: Sequence[FrameCar],
    drift: Callable[[float], float],
) -> tuple[float, str]:
    """Most speed [m/s] at which the lane's drift does not carry the merger into a car.

    The **drift bound**. A merger that stays on its ending lane keeps its offset from the
    lane's centre, and on a taper that centre runs toward the target lane: driving on
    moves the merger sideways by ``drift(s_next)`` [m] on top of its command. Where that
    brings its footprint into the band of a car on the target side whose gap is not safe
    one step ahead (the side guard's rule), the merger goes only as far along its lane as
    keeps it out (at least what braking as hard as it can leaves); a car it leaves behind
    (:func:`_yields_to`) is no conflict (else a merger stopped in a zipper's junction ahead
    of a standing SUMO car waits for it for good). ``(inf, "")``: no such car.
    """
    dt = sumo.dt
    v_lo = sumo.within_braking(m.vid, m.speed, 0.0)
    step = cmd.lat1 - m.lat
    best, who = math.inf, ""
    for n in others:
        if n.lat <= m.lat:
            continue

        def clear(v: float, n: FrameCar = n) -> bool:
            carried = drift(m.s + v * dt)
            if carried <= TOL:  # nothing toward the car beyond the command (the side guard's)
                return True
            if not overlaps(n, m.lo + min(step, 0.0), m.hi + max(step, 0.0) + carried):
                return True
            if _yields_to(sumo, m, v, n, drift, max(step, 0.0)):
                return True
            return not lane_gap_conflict(sumo, m, v, n, dt, steps=1, under_way=True)

        if clear(v_cmd):
            continue
        if not clear(v_lo):
            need = v_lo
        else:
            need = edge_speed(clear, v_cmd, v_lo)
        if need < best:
            best, who = need, n.vid
    return best, who


def _yields_to(sumo: SumoNumbers, m: FrameCar, v: float, n: FrameCar,
              drift: Callable[[float], float], move: float) -> bool:
    """Whether car ``n`` stays behind the merger carried by its lane at speed ``v``.

    ``n`` does not close in (its next speed is at most ``v``) and, at the step's end, the
    merger's front is ahead of ``n``'s and the part of the merger level with ``n``'s front
    (its body follows its lane: carried by ``drift`` of that point) is out of ``n``'s band.
    """
    v_n = sumo.step_speed(n)
    n_front, m_front = n.front + v_n * sumo.dt, m.front + v * sumo.dt
    if v_n > v or n_front >= m_front:
        return False
    if n_front <= m.rear + v * sumo.dt:
        return True  # wholly behind
    return m.hi + move + drift(n_front) + LAT_MARGIN <= n.lo


def final_drift(
    sumo: SumoNumbers,
    merger: FrameCar,
    target: FrameCar,
    cmd: PairCommand,
    others: Sequence[FrameCar],
    drift: Callable[[float], float],
    out: list[Override],
) -> PairCommand:
    """The drift bounds at the merger's final command (held moves, the lane end's speed).

    The speed rules judge the drift at the lateral command and speed of their turn; a move
    the side guard holds afterwards, or a speed the lane end lowers, changes what the lane
    carries the merger into (traced at the angled zipper: a held merger carried 0.8 m into
    a background car beside it).
    """
    carry = carry_beyond(drift, merger, cmd)
    v_d, who = drift_speed(sumo, merger, cmd, cmd.speed1, others, carry)
    v_p = partner_drift_speed(sumo, merger, target, cmd.speed1, cmd.speed2, cmd.lat1, carry)
    if v_p < v_d:
        v_d, who = v_p, target.vid
    if v_d >= cmd.speed1 - TOL:
        return cmd
    out.append(Override("merger", "drift", who, cmd.speed1 - v_d))
    return replace(cmd, speed1=v_d)
