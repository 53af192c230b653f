"""SUMO drivers who have lost a controlled car (bridge.sim.safety)."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import pytest

from bridge.sim.safety import FrameCar, SightAssist, SumoNumbers, band, blind_assists
from bridge.sim.safety._sight_assist import ASSIST_SPEED_MODE

DT = 0.5  # [s]


def _toy_conn(leaders: dict[str, tuple[str, float]] | None = None,
              sumo_driven: tuple[str, ...] = ("f",),
              lanes: dict[str, int] | None = None) -> Any:  # fmt: skip
    """SUMO's vType numbers and a toy Krauss (``min(v + 1.3, net gap)``); ``lanes``: the
    lane index SUMO has each car on (default 0)."""
    leaders = leaders or {}
    lanes = lanes or {}
    veh = SimpleNamespace(
        getLeader=lambda vid, dist: leaders.get(vid), getMinGap=lambda vid: 2.5,
        getEmergencyDecel=lambda vid: 9.0, getDecel=lambda vid: 4.5, getAccel=lambda vid: 2.6,
        getSpeedMode=lambda vid: 31 if vid in sumo_driven else 32,
        getFollowSpeed=lambda vid, v, gap, vl, bl, lid="": min(v + 1.3, gap),
        getLaneIndex=lambda vid: lanes.get(vid, 0),
    )  # fmt: skip
    return SimpleNamespace(vehicle=veh)


# the traced case (DEVELOPERS.md): a merged merger standing turned, its rear reaching back to
# lat 1.5 m, and a SUMO car coming up behind it in the lane beside at 10.8 m/s
MERGER = FrameCar("m", s=-27.0, lat=4.0, speed=0.0, length=4.5, width=1.8, lo=1.5)
TARGET = FrameCar("g", s=-60.0, lat=4.0, speed=5.0, length=4.5, width=1.8)


# the same merger upright, astride the lane line at lat 2.65 m (SUMO's getLeader decides)
UPRIGHT = FrameCar("m", s=-27.0, lat=2.65, speed=0.0, length=4.5, width=1.8)


def _assists(conn: Any, follower: FrameCar, merger: FrameCar = MERGER) -> list[Any]:
    cars = [(merger, *band(merger, merger.lat)), (TARGET, *band(TARGET, TARGET.lat))]
    return blind_assists(conn, SumoNumbers(conn, 12.0, DT), cars, [follower])


def test_a_driver_sumo_does_not_let_see_a_standing_car_brakes_for_it() -> None:
    """The blind driver gets SUMO's car-following speed behind the car, no harder than its
    ``emergencyDecel``; one that sees an upright car, or a car before it, is SUMO's alone,
    and behind a turned car none is taken to see it."""
    f = FrameCar("f", s=-38.0, lat=1.5, speed=10.8, length=4.5, width=1.8)  # 6.5 m behind
    (a,) = _assists(_toy_conn(), f)
    assert (a.vid, a.leader) == ("f", "m")
    # the toy Krauss asks for 4.0 m/s (the net gap), braking is capped at 9 m/s^2
    assert a.speed == pytest.approx(10.8 - 9.0 * DT) and a.cut == pytest.approx(9.0 * DT)
    near = FrameCar("f", s=-32.5, lat=1.5, speed=3.0, length=4.5, width=1.8)  # 1 m behind
    (a,) = _assists(_toy_conn(), near)
    assert a.speed == pytest.approx(0.0)  # the net gap is gone: stop
    # behind an upright car, SUMO's getLeader decides
    assert _assists(_toy_conn({"f": ("m", 6.5)}), f, UPRIGHT) == []  # SUMO names the car
    # ... but not when SUMO has the car on the lane beside the driver's (traced, PR2 seed 8:
    # the driver behind an upright merger astride, SUMO naming it, drove into it)
    assert _assists(_toy_conn({"f": ("m", 6.5)}, lanes={"m": 1}), f, UPRIGHT) != []
    assert _assists(_toy_conn(), f, UPRIGHT) != []  # SUMO names no leader
    assert _assists(_toy_conn({"f": ("x", 3.0)}), f, UPRIGHT) == []  # a car before it
    assert _assists(_toy_conn({"f": ("x", 40.0)}), f, UPRIGHT) != []  # a car beyond it: blind
    # behind a turned car, a driver SUMO lets see it with upright overlap drove on into it
    # (traced, DEVELOPERS.md): it is assisted whatever SUMO names
    behind = FrameCar("f", s=-38.0, lat=3.0, speed=10.8, length=4.5, width=1.8)
    assert _assists(_toy_conn({"f": ("m", 6.5)}), behind) != []
    assert _assists(_toy_conn({"f": ("m", 6.5)}), behind, UPRIGHT) == []  # upright: it sees
    # SUMO names it without upright overlap (the car's rear reaches f, its upright extent
    # does not): SUMO's sublane car following ignores the angle (traced, DEVELOPERS.md)
    assert _assists(_toy_conn({"f": ("m", 6.5)}), f) != []
    assert _assists(_toy_conn(sumo_driven=()), f) == []  # under the bridge's control
    far = FrameCar("f", s=-80.0, lat=1.5, speed=10.8, length=4.5, width=1.8)
    assert _assists(_toy_conn(), far) == []  # SUMO's answer would not brake it in this step
    aside = FrameCar("f", s=-38.0, lat=-1.0, speed=10.8, length=4.5, width=1.8)
    assert _assists(_toy_conn(), aside) == []  # not in the car's band
    alongside = FrameCar("f", s=-28.0, lat=1.5, speed=10.8, length=4.5, width=1.8)
    assert _assists(_toy_conn(), alongside) == []  # beside it, not behind


def test_an_assisted_sumo_driver_brakes_harder_than_decel_and_is_given_back() -> None:
    """Against SUMO: the assist brakes a SUMO car at its ``emergencyDecel`` (the same
    ``setSpeed`` under SUMO's default speed mode is capped at ``decel``: car ``c``), and the
    next step's release gives the car its own speed mode and SUMO's driving back."""
    from bridge.sim.engine import open_sumo
    from bridge.sim.jobs import scenario_sumo_args
    from bridge.sim.safety import Assist

    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        v.add("f", "west_main", departLane="0", departPos="5", departSpeed="12")
        v.add("c", "west_ramp", departLane="0", departPos="5", departSpeed="12")
        conn.step()
        conn.step()
        assert v.getSpeedMode("f") == 31
        v_f, v_c = v.getSpeed("f"), v.getSpeed("c")
        e, d = v.getEmergencyDecel("f"), v.getDecel("f")
        assert v_f > e * DT and v_c > e * DT and d < e
        sight = SightAssist()
        sight.apply(conn, [Assist("f", "m", v_f - e * DT, e * DT)])
        v.setSpeed("c", v_c - e * DT)
        assert v.getSpeedMode("f") == ASSIST_SPEED_MODE
        conn.step()
        assert v.getSpeed("f") == pytest.approx(v_f - e * DT)
        assert v.getSpeed("c") == pytest.approx(v_c - d * DT)
        sight.release(conn, set(v.getIDList()))
        assert v.getSpeedMode("f") == 31 and sight.saved == {}
        conn.step()
        assert v.getSpeed("f") > v_f - e * DT  # SUMO drives it again: it speeds up


def test_an_assist_keeps_sumos_safe_speed_for_a_leader_sumo_sees() -> None:
    """Against SUMO: an assist never makes a driver faster than SUMO's car following lets
    it drive behind a car it sees (``ASSIST_SPEED_MODE`` keeps SUMO's safe speed): asked
    every step to keep its speed, it still stops behind the standing car."""
    from bridge.sim.engine import open_sumo
    from bridge.sim.jobs import scenario_sumo_args
    from bridge.sim.safety import Assist

    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        v.add("l", "west_main", departLane="0", departPos="60", departSpeed="0")
        v.add("f", "west_main", departLane="0", departPos="5", departSpeed="8")
        conn.step()
        assert {"l", "f"} <= set(v.getIDList())
        v.setLaneChangeMode("f", 0)  # it stays behind the standing car
        sight, speeds = SightAssist(), []
        for _ in range(20):
            for other in set(v.getIDList()) - {"l", "f"}:  # the scenario's own traffic
                v.remove(other)
            v.setSpeed("l", 0.0)
            assert v.getLeader("f", 100.0)[0] == "l"
            sight.release(conn, {"f"})
            speeds.append(v.getSpeed("f"))
            sight.apply(conn, [Assist("f", "l", speeds[-1], 0.0)])  # keep your speed
            conn.step()
        gap = v.getLanePosition("l") - v.getLength("l") - v.getLanePosition("f")
        assert v.getSpeed("f") < 0.1 and 0.0 < gap < 5.0  # stopped behind it, no contact
        assert speeds[0] > 7.0
