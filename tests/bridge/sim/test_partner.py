"""The layer's rules for a pair car's partner (``_partner_rules``), with a toy connection."""

from __future__ import annotations

import math
from typing import Any

import pytest

from bridge.sim.safety import FrameCar, PairCommand, SumoNumbers, bound_pair
from bridge.sim.safety._partner_rules import partner_hold, partner_speed, step_gap
from tests.bridge.sim.safety_fixture import toy_conn

DT = 0.5  # [s]


def _car(vid: str, s: float, lat: float, speed: float) -> FrameCar:
    return FrameCar(vid, s=s, lat=lat, speed=speed, length=5.0, width=1.8)


def _numbers() -> SumoNumbers:
    return SumoNumbers(toy_conn(krauss=True), 12.0, DT)


def test_step_gap_sweeps_the_merger_over_its_move_and_takes_the_cars_at_the_step_end() -> None:
    sumo = _numbers()
    m = _car("m", -20.0, 1.33, 10.0)  # on its ending lane, 4 m ahead of the partner's front
    g = _car("g", -29.0, 4.0, 10.0)
    assert step_gap(sumo, m, g, 10.0, 10.0, 1.33) == (math.inf, "")  # bands do not meet
    assert step_gap(sumo, m, g, 10.0, 10.0, 2.66) == pytest.approx((4.0, "g"))
    assert step_gap(sumo, m, g, 4.0, 10.0, 2.66) == pytest.approx((1.0, "g"))
    assert step_gap(sumo, m, g, 0.0, 10.0, 2.66) == pytest.approx((-1.0, "g"))  # overlap
    ahead = _car("g", -10.0, 4.0, 0.0)  # the partner 5 m ahead of the merger's front
    assert step_gap(sumo, m, ahead, 6.0, 0.0, 2.66) == pytest.approx((2.0, "m"))


def test_the_partner_bound_sees_the_band_the_partner_moves_into_at_its_commanded_speed() -> None:
    sumo = _numbers()
    m = _car("m", -20.0, 1.33, 10.0)
    g = _car("g", -29.0, 4.0, 10.0)
    lo, hi = 3.1, 4.9  # the target car's band
    assert partner_speed(sumo, g, m, 10.0, lo, hi) == math.inf  # where the merger is now
    moving = partner_speed(sumo, g, m, 10.0, lo, hi, partner_move=1.33)
    slowed = partner_speed(sumo, g, m, 10.0, lo, hi, v_partner=4.0, partner_move=1.33)
    assert math.isfinite(moving) and slowed < moving
    # a commanded speed above the partner's own does not loosen the bound
    assert partner_speed(sumo, g, m, 10.0, lo, hi, v_partner=20.0, partner_move=1.33) == moving
    assert partner_speed(sumo, m, g, 10.0, lo, hi, partner_move=0.0) == math.inf  # behind


def test_the_merger_is_held_short_of_its_partner_only_where_the_layer_closed_the_gap() -> None:
    sumo = _numbers()
    m = _car("m", -20.0, 1.33, 10.0)
    g = _car("g", -29.0, 4.0, 10.0)
    # the layer slowed the merger to 4 m/s: 1 m gap at the step end, the model planned 4 m
    held = partner_hold(sumo, m, g, (4.0, 10.0), (10.0, 10.0), 2.66, math.inf)
    assert held == pytest.approx(m.lat + g.lo - 0.3 - m.hi)  # its margin touches the band
    assert partner_hold(sumo, m, g, (4.0, 10.0), (10.0, 10.0), 2.66, 1.5) == 1.5  # its lane
    # the model itself planned the 1 m gap: its business
    assert partner_hold(sumo, m, g, (4.0, 10.0), (4.0, 10.0), 2.66, math.inf) is None
    # the layer's speeds keep at least minGap (2.5 m): no hold
    assert partner_hold(sumo, m, g, (8.0, 10.0), (10.0, 10.0), 2.66, math.inf) is None
    # a move that stays out of the partner's band: nothing to hold
    assert partner_hold(sumo, _car("m", -20.0, 0.0, 10.0), g, (4.0, 10.0), (10.0, 10.0), 0.5,
                        math.inf) is None  # fmt: skip
    # no move toward the partner: nothing to hold
    assert partner_hold(sumo, m, g, (4.0, 10.0), (10.0, 10.0), 1.33, math.inf) is None


def test_a_merger_slowed_while_it_moves_over_in_front_of_its_partner_is_followed() -> None:
    """The traced live case (DEVELOPERS.md): a car ahead in the target lane slows the merger
    moving over 4 m ahead of its partner; before, the partner bound looked at the merger's
    band at the start of the step, did not see it coming and left the partner at 10 m/s."""
    conn = toy_conn(krauss=True)
    m = _car("m", -20.0, 1.33, 10.0)
    g = _car("g", -29.0, 4.0, 10.0)
    b = _car("b", -2.0, 4.0, 6.0)
    cmd = PairCommand(10.0, 10.0, 2.66, 1.33, lat1_hold=2.2)
    kw: dict[str, Any] = dict(dt=DT, target_lat=4.0, brake=12.0)
    out, overrides = bound_pair(conn, m, g, cmd, [b], **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [
        ("merger", "follow", "b"), ("target", "partner", "m")]
    gap, _ = step_gap(SumoNumbers(conn, 12.0, DT), m, g, out.speed1, out.speed2, out.lat1)
    assert out.lat1 == cmd.lat1 and gap >= 2.5  # it moves over, its partner keeps minGap
    # with nothing ahead the pair's interaction is the model's
    out, overrides = bound_pair(conn, m, g, cmd, [], **kw)
    assert overrides == () and out == cmd


def test_a_merger_the_rear_bound_speeds_up_beside_its_partner_waits_on_its_lane() -> None:
    """The traced LF cases (DEVELOPERS.md): the merger brakes to let its partner pass and
    moves over behind it; a SUMO follower behind makes the rear bound keep the merger's
    speed, which would put it beside its partner at the end of the step."""
    m = _car("m", -34.5, 1.33, 6.0)
    g = _car("g", -37.0, 4.0, 12.0)  # 2.5 m behind the merger's front, passing it
    f = _car("f", -42.0, 1.33, 6.0)  # a SUMO car close behind the merger on its lane
    conn = toy_conn(sumo_driven=("f",), krauss=True)
    brake = PairCommand(0.0, 12.0, 2.66, 1.33, lat1_hold=2.2)
    out, overrides = bound_pair(conn, m, g, brake, [f], dt=DT, target_lat=4.0, brake=12.0)
    bounds = [(o.role, o.bound, o.obstacle) for o in overrides]
    assert ("merger", "rear", "f") in bounds and ("merger", "side", "g") in bounds
    assert out.speed1 > 0.0 and out.lat1 < brake.lat1
    gap, _ = step_gap(SumoNumbers(conn, 12.0, DT), m, g, out.speed1, out.speed2, out.lat1)
    assert gap == math.inf  # out of its partner's band
    # no follower: the model's braking merger moves over behind its partner
    out, overrides = bound_pair(conn, m, g, brake, [], dt=DT, target_lat=4.0, brake=12.0)
    assert overrides == () and out == brake
