"""The safety layer where the ending lane converges into the target lane (a zipper).

At a zipper the two lanes meet over the junction: a car that keeps its lane is carried into
the target lane. The layer sees that carry three ways: a target car follows a merger its
lane carries in front of it, a background car on the converging lane is a leader of the pair
car it will be carried in front of, and a car's carry includes SUMO's return to its lane's
centre. A merger ahead of a standing car behind it still moves on.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from bridge.sim.safety import FrameCar, PairCommand, bound_pair
from tests.bridge.sim.safety_fixture import toy_conn

DT = 0.5  # [s]


def _car(vid: str, s: float, lat: float, speed: float) -> FrameCar:
    return FrameCar(vid, s=s, lat=lat, speed=speed, length=5.0, width=1.8)


def _bounds(merger: FrameCar, target: FrameCar, cmd: PairCommand, nearby: list[FrameCar],
            carry: float) -> tuple[PairCommand, tuple]:  # type: ignore[type-arg]
    return bound_pair(toy_conn(krauss=True), merger, target, cmd, nearby, dt=DT,
                      target_lat=3.5, brake=12.0, drift=lambda s_next: carry)  # fmt: skip


def test_a_target_car_follows_the_merger_its_converging_lane_carries_in_front_of_it() -> None:
    m = _car("m", -40.0, 0.5, 6.0)  # keeps its lane, 4 m ahead of its partner's front
    g = _car("g", -44.0, 3.5, 6.0)
    cmd = PairCommand(6.0, 6.0, 0.5, 0.0, lat1_hold=1.6)
    out, overrides = _bounds(m, g, cmd, [], carry=0.0)
    assert out == cmd and overrides == ()  # lanes side by side: the model's business
    out, overrides = _bounds(m, g, cmd, [], carry=2.0)  # the lanes meet: 2 m of carry
    assert out.speed1 == 6.0 and out.speed2 < 6.0 - 1.0
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("target", "drift", "m")]


def test_a_merger_stopped_ahead_of_a_standing_car_moves_on_while_its_lane_converges() -> None:
    m = _car("m", -40.0, 1.2, 0.0)  # in the junction, held in its lane
    g = _car("g", -60.0, 3.5, 0.0)
    behind = _car("b", -45.1, 3.5, 0.0)  # its front 0.1 m behind the merger's rear
    cmd = PairCommand(3.0, 0.0, 1.2, 0.0, lat1_hold=1.6)
    out, overrides = _bounds(m, g, cmd, [behind], carry=1.0)
    assert out.speed1 == 3.0 and not [o for o in overrides if o.bound == "drift"]
    fast = _car("b", -45.1, 3.5, 8.0)  # the same car closing in at 8 m/s: the merger waits
    out, overrides = _bounds(m, g, cmd, [fast], carry=1.0)
    assert out.speed1 < 3.0 and any(o.bound == "drift" and o.obstacle == "b" for o in overrides)


@pytest.fixture(scope="module")
def zipper(tmp_path_factory: pytest.TempPathFactory) -> object:
    from sumo_scenarios import merge_zone
    from tests.sumo_scenarios.merge_nets import build

    c = build("zipper", Path(tmp_path_factory.mktemp("zipper")))
    return merge_zone(c.net, merge_id=c.merge_id)


def test_the_carry_includes_the_return_to_the_lanes_centre(zipper: object) -> None:
    from bridge.sim.engine._sublane import _chain_profile, lane_carry, lane_drift

    lane = ":B_0_0"  # the ending road's junction lane, converging over 16 m
    prof = _chain_profile(zipper, lane)  # type: ignore[arg-type]
    assert prof is not None
    centre = float(np.interp(-8.0, *prof))
    drift = lane_drift(zipper, lane, -8.0, -5.0)  # type: ignore[arg-type]
    assert drift > 0.5  # the lane runs toward the target lane
    on = lane_carry(zipper, lane, -8.0, centre, -5.0)  # type: ignore[arg-type]
    assert on == pytest.approx(drift)  # on the centre: the lane's drift
    off = lane_carry(zipper, lane, -8.0, centre - 0.6, -5.0)  # type: ignore[arg-type]
    assert off == pytest.approx(drift + 0.6)  # off it toward the ending side: back to it
    away = lane_carry(zipper, lane, -8.0, centre + 0.6, -5.0)  # type: ignore[arg-type]
    assert away == pytest.approx(drift)  # off it toward the target: keeps its offset
    assert lane_carry(zipper, "left_0", -8.0, 3.5, -5.0) == 0.0  # type: ignore[arg-type]


def test_a_background_car_on_the_converging_lane_is_seen_over_its_coming_carry(
    zipper: object,
) -> None:
    from bridge.sim.engine._control_step import _as_seen, _carried
    from bridge.sim.engine._pair_observation import CarReading

    def reading(s: float, lane: str, lat: float) -> CarReading:
        return CarReading("b", 0.0, 0.0, 2.0, 0.0, 0.0, lane, s=s, lat=lat)

    near = _carried(zipper, reading(-14.0, "right_0", 0.0))  # type: ignore[arg-type]
    far = _carried(zipper, reading(-80.0, "right_0", 0.0))  # type: ignore[arg-type]
    beside = _carried(zipper, reading(-14.0, "left_0", 3.5))  # type: ignore[arg-type]
    assert near > 0.3 and far == pytest.approx(0.0, abs=1e-6) and beside == 0.0
    car = _car("b", -14.0, 0.0, 2.0)
    seen = _as_seen(car, 0.0, None, carried=near)
    assert seen.hi == pytest.approx(car.hi + near) and seen.lo == car.lo
    assert math.isnan(seen.commanded)
