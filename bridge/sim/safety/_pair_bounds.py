"""The safety layer around a learned pair: it keeps the controlled cars out of other traffic.

A learned pair is a model of two drivers who see each other and nothing else. The layer
sits between the model's intended commands and SUMO (:func:`bound_pair` is called by
:mod:`bridge.sim.engine` where a pair's commands are applied) and changes them only where
they would drive a controlled car into a car that is *not its partner*:

1. **Lateral gate** (the merger only). A lateral move toward the target lane *starts*
   (leaves the ending-lane cell) only when every non-partner car on the target side of
   the merger (``lat`` above the merger's) whose lane band meets the merger's band
   anywhere between the commanded offset and the target-lane centre leaves a safe gap:
   the merger checks the target-lane gap as if it were already there, so that it waits
   in its own lane, not straddling the lane line (where SUMO may move a straddling car on
   its own at a lane taper, see README). A move under way is held too (**side guard**,
   :func:`_side_guard`): every step toward the target lane that would bring the merger's
   footprint into the band of a car whose gap is not safe one step ahead is cut short, and
   a held merger waits on its own SUMO lane (``PairCommand.lat1_hold``): SUMO puts a car
   whose centre leaves its lane onto the next lane, and on the shipped taper, where SUMO
   spaces lanes by their widths and not by their drawn shapes, that moved mergers 1.1 m
   sideways in one step (DEVELOPERS.md). A step that does take the merger's centre off
   its lane lands where it is commanded: the bridge subtracts SUMO's lane-spacing error
   (:func:`bridge.sim.engine._sublane.sumo_lateral_move`), so the layer judges the commanded
   offset. A safe gap means:
   no longitudinal overlap; at least the standstill gap ``minGap`` of the rear car;
   a car ahead must not force the merger to brake harder than its vType's
   ``emergencyDecel`` (SUMO's car-following answer ``vehicle.getFollowSpeed`` for the
   merger behind it), and a car behind must not have to brake harder than its own
   ``emergencyDecel`` for the merger (its ``getFollowSpeed`` with the merger's commanded
   speed as the leader speed): no collision, with SUMO's car-following numbers. (With the
   comfortable ``decel`` instead, mergers waited for gaps that dense traffic at the merge
   does not offer and stood at the lane end: README.)
   A held move keeps the merger on the centre of its current lateral cell.
2. **Follow bound** (both cars, :func:`._follow_bounds.speed_bound`). The commanded
   speed ``v'`` of each controlled car is at most the safe following speed to its nearest
   non-partner leader: the car whose front bumper is ahead and whose lane band overlaps
   the band the car sweeps in this step.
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

3. **Rear bound** (both cars, :func:`._follow_bounds.rear_bound`). A SUMO follower
   brakes at most at its ``emergencyDecel`` (9 m/s^2 in the shipped scenario), the game at
   12 m/s^2: the commanded speed is at least the least speed from which every non-partner follower
   behind the car can still stop (:func:`min_future_gap` with both braking at the
   follower's ``emergencyDecel`` from the next step, the follower moving on in this step
   as it planned). It never makes a car faster than it is, and the follow bound wins
   over it (a car ahead is never driven into). A follower that SUMO does not let see the
   car (:func:`sumo_blind`: its ``getLeader`` names neither the car nor a car before it, or
   names the car but their upright extents do not meet; a car turned while it moved
   sideways reaches back into the lane beside, where SUMO's drivers do not brake for it)
   will not brake for it at all: the car then keeps out of its reach, both at
   their speeds, for ``BLIND_HORIZON``. A speed the rear bound adds never takes the car
   closer to its partner ahead than following it allows (the partner bound's rule): the
   layer does not drive a car into its partner. Logged as ``rear`` (speed added).

4. **Drift bound** (the merger, :func:`._drift_bounds.drift_speed`). A merger that stays on
   its ending lane keeps its offset from the lane's centre, and on a taper that centre runs toward
   the target lane (on the shipped one from frame lat 0 to 2.3 m): a held merger driving
   on along it is carried sideways into the band of a target-lane car beside it, which the
   side guard (judging the commanded offset only) let happen. The merger then goes only
   as far along its lane as keeps it out of that band, when that car's gap is not safe
   one step ahead (the side guard's rule). Logged as ``drift`` (speed lowered). The same
   drift carried mergers that kept their cell into their partner, which the game plans at
   the cell's centre: a merger behind its partner also goes only as fast as keeps the
   drift from bringing the two within ``minGap`` where the game's plan would not have
   (:func:`._partner_rules.partner_drift_speed`; logged ``drift`` with the partner as
   the obstacle).

5. **Partner bound** (both cars) and **partner hold** (the merger), in
   :mod:`._partner_rules`. A pair car whose speed the layer changed in this step is not
   doing what its partner's model expects of it. The partner behind it in its lane band
   (the band it sweeps in this step included) follows it in that step like any other
   leader, taken at its commanded speed (logged as ``partner``); the cars are bounded in
   the order of their position, the car ahead first. And a lateral step of the merger that
   ends the step with the two outlines closer than ``minGap`` at the bounded speeds, and
   closer than at the model's own speeds, is cut short at the partner's band (logged as
   ``side`` with the partner as the obstacle).

6. **Exited partner** (both cars). The game's last position cell of each car is its exit
   cell: a car there has left the modelled road section and is no obstacle for the other
   car, so the game's plan no longer keeps the two apart, while on the road the exited car
   is still ahead and, driven by its model where nothing depends on its actions any more,
   may brake to a stop (traced: ours' target cars stood at 0 m/s 3 m past their exit cell,
   their mergers driving into them, DEVELOPERS.md). A car whose partner is in its exit cell
   in the state the game moves to (``exited``) follows it like any leader (the partner
   bound's rule, logged ``exited``).

**Cars of other controlled pairs.** The pairs of a step are bounded one after the other
(:mod:`bridge.sim.engine`, oldest first). A car of a pair bounded earlier in the step is
seen at what it was commanded (:attr:`FrameCar.commanded`, its footprint swept over its
commanded lateral move and, for a merger, over its lane's drift): a follower moves on at
its command, a leader is taken at the lower of its speed and its command. A car of a pair
bounded later is taken as it is; that pair's layer then sees this pair's commands.
A background car on a converging ending lane is seen over the drift its lane will carry it
by (the engine's ``_carried``): at a zipper, the leader of the pair car it will be ahead of.

Gaps and lane bands use each car's *footprint* in the merge frame (the outline's corners
projected), so that a car SUMO turned while moving sideways at low speed, or one standing
at an angle, is seen in the bands it covers. The lateral gate judges the gap when the
merger's footprint meets the other car's band (one or more steps ahead, the other car
not yet reacting and free to accelerate).

Apart from rules 5 and 6 the partner is never an obstacle: how the two pair cars
deal with each other is the model's. Each override is returned as an
:class:`~._override_log.Override` (which bound, the obstacle, by how much);
:mod:`bridge.sim.engine` logs it in ``steps.csv`` (``safety_override``,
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

from collections.abc import Callable, Sequence
from dataclasses import replace
from typing import Any

from bridge.sim.safety._drift_bounds import (
    carry_beyond,
    drift_speed,
    final_drift,
    lane_gap_conflict,
    stays_on_its_lane,
)
from bridge.sim.safety._follow_bounds import rear_bound, speed_bound
from bridge.sim.safety._frame_cars import (
    LAT_MARGIN,
    TOL,
    FrameCar,
    SumoNumbers,
    band,
    overlaps,
)
from bridge.sim.safety._override_log import Override, PairCommand
from bridge.sim.safety._partner_rules import (
    drifted_partner_speed,
    partner_drift_speed,
    partner_hold,
    partner_speed,
)

__all__ = ["bound_pair"]

LANE_END_MARGIN = 0.5  # [m] a held merger stops this far before the end of its lane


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
    drift: Callable[[float], float] | None = None,
    numbers: SumoNumbers | None = None,
    exited: tuple[bool, bool] = (False, False),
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
        drift: ``drift(s_next)`` [m], how far the merger's ending lane carries it toward
            the target lane when its front moves on to ``s_next`` (SUMO keeps a car's
            offset from its lane's centre; the engine's ``lane_drift``); ``None``:
            not known (no drift bound).
        numbers: the step's cached vType numbers (made with ``brake`` and ``dt``; default:
            new ones), to share with the sight assist.
        exited: whether the merger / the target is in its exit cell in the game's
            successor state (:meth:`bridge.mapping.GridMap.exited`): its partner then
            follows it like any leader (rule 6).

    Returns:
        ``(command, overrides)``: the command to apply (``intended`` itself when nothing
        changed) and the overrides, merger first.
    """
    sumo = numbers if numbers is not None else SumoNumbers(conn, brake, dt)
    out: list[Override] = []
    others = [n for n in nearby if n.vid not in (merger.vid, target.vid)]
    cmd = _lane_gap_hold(sumo, merger, intended, others, dt, target_lat, out)
    cmd = _side_guard(sumo, merger, cmd, others, dt, out)
    roles = [("merger", merger, target), ("target", target, merger)]
    if target.s > merger.s:  # the car ahead first: its partner may have to follow it
        roles.reverse()
    for role, car, partner in roles:
        v_cmd = cmd.speed1 if role == "merger" else cmd.speed2
        v = _bounded_speed(conn, sumo, role, car, partner, merger, cmd, others, drift=drift,
                           exited=exited[1 if role == "merger" else 0], out=out)  # fmt: skip
        if v != v_cmd:
            cmd = replace(cmd, speed1=v) if role == "merger" else replace(cmd, speed2=v)
    moved = ("follow", "rear", "partner", "drift", "exited")  # a speed bound other than the end
    if any(o.role == "merger" and o.bound in moved for o in out):
        cmd = _side_guard(sumo, merger, cmd, others, dt, out)  # again at the bounded speed
    held = partner_hold(sumo, merger, target, (cmd.speed1, cmd.speed2),
                        (intended.speed1, intended.speed2), cmd.lat1, cmd.lat1_hold)  # fmt: skip
    if held is not None:
        out.append(Override("merger", "side", target.vid, cmd.lat1 - held))
        cmd = replace(cmd, lat1=held)
    if stays_on_its_lane(merger, cmd):
        cmd = _lane_end_bound(sumo, merger, target, cmd, out)
    if drift is not None:  # the drift once more, at the final lateral command and speed
        cmd = final_drift(sumo, merger, target, cmd, others, drift, out)
    return cmd, tuple(sorted(out, key=lambda o: o.role != "merger"))  # merger first


def _lane_gap_hold(
    sumo: SumoNumbers,
    merger: FrameCar,
    cmd: PairCommand,
    others: Sequence[FrameCar],
    dt: float,
    target_lat: float,
    out: list[Override],
) -> PairCommand:
    """The lane-gap bound: a move that leaves the ending-lane cell waits for a gap beside it.

    The first conflicting car (nearest in ``s``) holds the merger in its cell; the override
    is appended to ``out``.
    """
    step = cmd.lat1 - merger.lat
    starting = cmd.lat1_keep <= TOL  # the move leaves the ending-lane cell
    if not (starting and step > TOL and cmd.lat1 > cmd.lat1_keep + TOL):
        return cmd
    lo = merger.lo + step
    hi = merger.hi + max(target_lat - merger.lat, step)
    checked = [n for n in others if n.lat > merger.lat + TOL and overlaps(n, lo, hi)]
    for n in sorted(checked, key=lambda c: (abs(c.s - merger.s), c.vid)):
        # steps until the footprint meets n's band, moving by `step` per step
        k = 1
        while k < 8 and merger.hi + k * step + LAT_MARGIN <= n.lo:
            k += 1
        if lane_gap_conflict(sumo, merger, cmd.speed1, n, dt, steps=k):
            out.append(Override("merger", "lane_gap", n.vid, cmd.lat1 - cmd.lat1_keep))
            return replace(cmd, lat1=cmd.lat1_keep)
    return cmd


def _bounded_speed(
    conn: Any,
    sumo: SumoNumbers,
    role: str,
    car: FrameCar,
    partner: FrameCar,
    merger: FrameCar,
    cmd: PairCommand,
    others: Sequence[FrameCar],
    *,
    drift: Callable[[float], float] | None,
    exited: bool,
    out: list[Override],
) -> float:
    """One pair car's commanded speed bounded by the speed rules; the override into ``out``.

    The rear bound raises the speed (never into the partner), then the follow, drift,
    exited-partner and partner bounds lower it; ``exited``: the partner has left the
    game's road.
    """
    v_cmd = cmd.speed1 if role == "merger" else cmd.speed2
    lo, hi = band(car, cmd.lat1 if role == "merger" else car.lat)
    # what the partner does in this step (the car ahead was bounded first)
    at = {"v_partner": cmd.speed2 if role == "merger" else cmd.speed1,
          "partner_move": 0.0 if role == "merger" else cmd.lat1 - merger.lat}  # fmt: skip
    v_min, rear_who = rear_bound(conn, sumo, car, partner.vid, v_cmd, lo, hi, others)
    v_up = max(v_cmd, v_min)
    if v_up > v_cmd + TOL:  # a speed the layer adds never takes the car into its partner
        v_up = max(v_cmd, min(v_up, partner_speed(sumo, car, partner, v_up, lo, hi, **at)))
    v_max, lead_who = speed_bound(conn, sumo, car, partner.vid, v_up, lo, hi, others)
    bound = "follow"
    carry = None if drift is None else carry_beyond(drift, merger, cmd)
    if role == "merger" and carry is not None:  # judged at the speed the leaders leave
        v_d, d_who = drift_speed(sumo, car, cmd, min(v_up, v_max), others, carry)
        if v_d < v_max:
            v_max, lead_who, bound = v_d, d_who, "drift"
        v_d = partner_drift_speed(sumo, car, partner, min(v_up, v_max), cmd.speed2, cmd.lat1,
                                  carry)  # fmt: skip
        if v_d < v_max:  # the partner too: the game does not know the drift
            v_max, lead_who, bound = v_d, partner.vid, "drift"
    if role == "target" and carry is not None:
        v_d = drifted_partner_speed(sumo, car, partner, v_up, cmd.speed1, cmd.lat1, carry, lo, hi)
        if v_d < v_max:  # the merger ahead, carried into this car's band
            v_max, lead_who, bound = v_d, partner.vid, "drift"
    if exited:  # the partner has left the game's road
        v_x = partner_speed(sumo, car, partner, v_up, lo, hi, **at)
        if v_x < v_max:
            v_max, lead_who, bound = v_x, partner.vid, "exited"
    if any(o.role != role and o.bound in ("follow", "partner", "drift", "exited")
           for o in out):  # fmt: skip
        v_p = partner_speed(sumo, car, partner, v_up, lo, hi, **at)
        if v_p < v_max:
            v_max, lead_who, bound = v_p, partner.vid, "partner"
    v = min(v_up, v_max)
    if v > v_cmd + TOL:
        out.append(Override(role, "rear", rear_who, v - v_cmd))
    elif v < v_cmd - TOL:
        out.append(Override(role, bound, lead_who, v_cmd - v))
    return v


def _lane_end_bound(
    sumo: SumoNumbers,
    merger: FrameCar,
    target: FrameCar,
    cmd: PairCommand,
    out: list[Override],
) -> PairCommand:
    """A merger that stays on its ending lane stops before its end; its partner follows."""
    v_end = _lane_end_speed(sumo, merger, cmd.speed1)
    if v_end >= cmd.speed1 - TOL:
        return cmd
    out.append(Override("merger", "lane_end", "", cmd.speed1 - v_end))
    cmd = replace(cmd, speed1=v_end)
    v_p = partner_speed(sumo, target, merger, cmd.speed2, *band(target, target.lat),
                        v_partner=cmd.speed1, partner_move=cmd.lat1 - merger.lat)
    if v_p < cmd.speed2 - TOL:
        out.append(Override("target", "partner", merger.vid, cmd.speed2 - v_p))
        cmd = replace(cmd, speed2=v_p)
    return cmd


def _lane_end_speed(sumo: SumoNumbers, m: FrameCar, v_cmd: float) -> float:
    """Safe speed [m/s] of a merger on the ending lane toward its end (``s = 0``).

    The lane end is a standing obstacle ``LANE_END_MARGIN`` ahead of it (SUMO's drivers
    stop there too): SUMO's ``getFollowSpeed`` for a standing leader, never more than the
    speed that reaches it within the step, and never braking harder than the car can.
    """
    gap = -m.s - LANE_END_MARGIN
    if gap <= 0.0:
        return 0.0
    fs = min(sumo.krauss(m.vid, m.speed, v_cmd, gap, 0.0, 0.0), gap / sumo.dt)
    return sumo.within_braking(m.vid, m.speed, fs)


def _side_guard(
    sumo: SumoNumbers,
    m: FrameCar,
    cmd: PairCommand,
    others: Sequence[FrameCar],
    dt: float,
    out: list[Override],
) -> PairCommand:
    """Hold a lateral step of the merger that would bring it beside a car at an unsafe gap.

    Every step toward the target lane (a move under way too) is checked against each
    non-partner car on the target side whose band the merger's footprint meets during the
    step: the gap to it must be safe one step ahead (:func:`lane_gap_conflict` with
    ``steps=1``; a car behind may brake as hard as it can, as in the rear bound: judged with
    its comfortable ``decel`` like a move's start, held mergers waited at the lane end in
    29% of the paper replays, DEVELOPERS.md). When it is not, the merger moves at most
    until its footprint's margin touches that car's band, and never beyond ``lat1_hold``,
    where it would leave its SUMO lane (module doc). Logged as ``side`` (lateral move held,
    m).
    """
    d = cmd.lat1 - m.lat
    if d <= TOL:
        return cmd
    room, who = d, ""
    for n in sorted(others, key=lambda c: (abs(c.s - m.s), c.vid)):
        if n.lat <= m.lat or not overlaps(n, m.lo, m.hi + d):
            continue
        if lane_gap_conflict(sumo, m, cmd.speed1, n, dt, steps=1, under_way=True):
            clear = max(n.lo - LAT_MARGIN - m.hi - TOL, 0.0)
            if clear < room:
                room, who = clear, n.vid
    if not who:
        return cmd
    new = min(m.lat + room, cmd.lat1_hold)
    out.append(Override("merger", "side", who, cmd.lat1 - new))
    return replace(cmd, lat1=new)
