"""The safety layer and the cars of other controlled pairs, commanded earlier in the step.

The traced live case (LF, seed 15, DEVELOPERS.md): pair 1's merger stood at s = -16.4 m on
its ending lane (lat 1.33 m) and stepped into the target lane; pair 2's target car, 4.1 m
behind its rear at 3.1 m/s, was commanded 9 m/s in the same step. Each pair's layer judged
the other pair's car where it was at the start of the step, and the two touched.
"""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import pytest

from bridge.sim.engine._control_step import _as_seen
from bridge.sim.safety import FrameCar, PairCommand, SumoNumbers, bound_pair
from tests.bridge.sim.safety_fixture import toy_conn

DT = 0.5  # [s]
KW: dict[str, Any] = dict(dt=DT, target_lat=4.0, brake=12.0)


def _car(vid: str, s: float, lat: float, speed: float) -> FrameCar:
    return FrameCar(vid, s=s, lat=lat, speed=speed, length=5.0, width=1.8)


def test_a_car_seen_at_its_command_is_swept_over_its_move_and_carries_its_speed() -> None:
    m1 = _car("m1", -16.4, 1.33, 0.0)
    assert _as_seen(m1, 0.0, None) == m1
    assert _as_seen(m1, 0.0, {}) == m1
    seen = _as_seen(m1, 0.0, {"m1": ((1.33, 0.0), 0.0)})
    assert (seen.lo, seen.hi) == pytest.approx((m1.lo, m1.hi + 1.33))
    assert seen.commanded == 0.0
    # commanded back to its cell's centre while its lane carries it 0.5 m the other way:
    # swept over both
    seen = _as_seen(m1, 0.0, {"m1": ((-0.3, 0.5), 4.0)})
    assert (seen.lo, seen.hi, seen.commanded) == pytest.approx((m1.lo - 0.3, m1.hi + 0.5, 4.0))
    # a target car's lateral move stays SUMO's; its speed is the command
    g1 = _car("g1", -8.0, 4.0, 6.0)
    seen = _as_seen(g1, -0.2, {"g1": ((), 9.0)})
    assert (seen.lo, seen.hi, seen.commanded) == pytest.approx((g1.lo - 0.2, g1.hi, 9.0))
    with pytest.raises(ValueError, match="commanded"):
        replace(g1, commanded=-1.0)


def test_a_target_car_behind_another_pairs_merger_moving_over_follows_it() -> None:
    """Pair 2's target car, commanded 9 m/s, is held to a speed at which it stops behind the
    standing merger of pair 1 that was commanded into its lane earlier in the step."""
    conn = toy_conn(krauss=True)
    m2 = _car("m2", -48.0, 0.0, 6.0)  # pair 2's merger, far back on its ending lane
    g2 = _car("g2", -25.5, 4.0, 3.08)
    m1 = _car("m1", -16.37, 1.33, 0.0)  # pair 1's merger, standing
    cmd = PairCommand(6.0, 9.0, 0.0, 0.0, lat1_hold=2.2)
    unseen, ov = bound_pair(conn, m2, g2, cmd, [m1], **KW)
    assert unseen.speed2 == 9.0 and not [o for o in ov if o.role == "target"]  # the old view
    seen, ov = bound_pair(conn, m2, g2, cmd, [_as_seen(m1, 0.0, {"m1": ((1.33, 0.0), 0.0)})],
                         **KW)  # fmt: skip
    follow = [o for o in ov if o.role == "target"]
    assert [(o.bound, o.obstacle) for o in follow] == [("follow", "m1")]
    gap = (m1.rear - g2.front) - seen.speed2 * DT  # bumper gap after the step
    assert seen.speed2 < 9.0 and gap > 0.0
    assert seen.speed2 ** 2 / (2 * 12.0) < gap  # and it can still stop behind the merger


def test_a_merger_waits_for_another_pairs_car_commanded_to_speed_up_behind_it() -> None:
    """Pair 1 stepped after pair 2: its merger's lateral step is judged with pair 2's
    target car at its command (9 m/s), not at its speed (3.1 m/s)."""
    conn = toy_conn(krauss=True)
    m1 = _car("m1", -16.37, 1.33, 0.0)
    g1 = _car("g1", 1.4, 4.0, 6.0)  # its partner, far ahead
    g2 = _car("g2", -25.5, 4.0, 3.08)
    cmd = PairCommand(0.0, 6.0, 2.66, 1.33, lat1_hold=2.2)
    free, ov = bound_pair(conn, m1, g1, cmd, [g2], **KW)
    assert free.lat1 == 2.66 and not ov
    held, ov = bound_pair(conn, m1, g1, cmd, [replace(g2, commanded=9.0)], **KW)
    assert [(o.role, o.bound, o.obstacle) for o in ov] == [("merger", "side", "g2")]
    assert held.lat1 < 2.66


def test_a_committed_leader_is_taken_at_the_lower_of_its_speed_and_its_command() -> None:
    numbers = SumoNumbers(toy_conn(krauss=True), 12.0, DT)
    lead = _car("b", -10.0, 4.0, 8.0)
    assert numbers.step_speed(lead) == 8.0  # controlled, not yet commanded: keeps its speed
    assert numbers.step_speed(replace(lead, commanded=2.0)) == 2.0
    conn = toy_conn(krauss=True)
    m = _car("m", -60.0, 0.0, 6.0)
    g = _car("g", -25.0, 4.0, 10.0)
    cmd = PairCommand(6.0, 10.0, 0.0, 0.0, lat1_hold=2.2)
    base, _ = bound_pair(conn, m, g, cmd, [lead], **KW)
    slower, _ = bound_pair(conn, m, g, cmd, [replace(lead, commanded=2.0)], **KW)
    faster, _ = bound_pair(conn, m, g, cmd, [replace(lead, commanded=14.0)], **KW)
    assert slower.speed2 < base.speed2 == faster.speed2
    assert math.isfinite(base.speed2)
