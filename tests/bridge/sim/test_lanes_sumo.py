"""The lateral mapping against SUMO itself, on the shipped taper (the engine's ``_sublane``)."""

from __future__ import annotations

from typing import Any

import pytest

from bridge.sim.engine._takeover import Car, take_control

CELL = 4.0 / 3.0  # [m] one lateral cell of the merge grid


def _one_step(request: Any, depart: float = 1.0) -> tuple[float, float, float]:
    """A merger ``depart`` [m] into the taper lane at 6 m/s; ``request(lat, edge, jump)``
    gives the ``changeSublane`` distance. Returns ``lat`` and ``jump`` before, ``lat`` after."""
    import sumo_scenarios
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._fast_frame import fast_frame
    from bridge.sim.engine._sublane import frame_sl, lane_crossing
    from bridge.sim.jobs import scenario_sumo_args

    zone = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    frame = fast_frame(zone)
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        conn.route.add("taper", ["e30028_30023_30029", "e30037_30042", "e30018_30019"])
        v.add("m", "taper", departLane="0", departPos=f"{depart:g}", departSpeed="6")
        conn.step()
        take_control(conn, Car("m", v.getLength("m"), v.getWidth("m")))
        ((s, lat),) = frame_sl(frame, [v.getPosition("m")])
        assert v.getLaneID("m") == "e30028_30023_30029_0"
        edge, jump = lane_crossing(conn, frame, "m", "e30028_30023_30029_0", lat, s + 3.0)
        v.setSpeed("m", 6.0)
        v.changeSublane("m", zone.side * request(lat, edge, jump))
        conn.step()
        ((_, landed),) = frame_sl(frame, [v.getPosition("m")])
    return lat, jump, landed


def test_sumo_moves_a_merger_leaving_its_taper_lane_by_the_spacing_error() -> None:
    """Measured against SUMO: the lane's own drift along the taper (no move), SUMO's jump
    when the merger leaves its lane (0.4 m here, 3 m into the taper; 1.07 m at its start),
    and the command that takes it off.

    What SUMO still adds is the drift: SUMO keeps a car's offset from its lane's centre,
    and the taper lane's centre runs toward the target lane (DEVELOPERS.md).
    """
    from bridge.sim.engine._sublane import reachable_lat, sumo_lateral_move

    lat, jump, still = _one_step(lambda lat, edge, jump: 0.0)
    drift = still - lat
    assert drift > 0.3 and jump > 0.3  # the shipped taper: both are real
    lat, _, landed = _one_step(lambda lat, edge, jump: CELL)  # one cell, as the game says
    assert landed - (lat + drift + CELL) == pytest.approx(jump, abs=0.1)
    for target in (lat + 2 * CELL, lat + 0.5):  # beyond the unreachable band, and inside
        lat, _, landed = _one_step(
            lambda lat, edge, jump, t=target: sumo_lateral_move(
                reachable_lat(t, edge, jump), lat, edge, jump))  # fmt: skip
        assert landed - drift == pytest.approx(target, abs=0.05)


def test_near_the_taper_end_sumo_puts_a_merger_short_and_the_command_makes_up_for_it() -> None:
    """There the drawn lanes lie closer than SUMO spaces them: a negative jump."""
    from bridge.sim.engine._sublane import reachable_lat, sumo_lateral_move

    lat, jump, still = _one_step(lambda lat, edge, jump: 0.0, depart=15.0)
    drift = still - lat
    assert jump < -0.3
    lat, _, landed = _one_step(lambda lat, edge, jump: 1.5, depart=15.0)
    assert landed - (lat + drift + 1.5) == pytest.approx(jump, abs=0.1)
    target = lat + 1.5
    lat, _, landed = _one_step(
        lambda lat, edge, jump: sumo_lateral_move(reachable_lat(target, edge, jump), lat,
                                                  edge, jump), depart=15.0)  # fmt: skip
    assert landed - drift == pytest.approx(target, abs=0.05)


def _merger_in_the_taper_junction(conn: Any, zone_side: int) -> None:
    """A merger under the bridge's control, 1.1 m from its lane's centre toward the target
    lane, put by one step at 2 m/s 0.1 m into the 0.27 m junction lane before the taper."""
    v = conn.vehicle
    up = "e30021_30022_30039"
    conn.route.add("into_taper", [up, "e30028_30023_30029", "e30037_30042", "e30018_30019"])
    length = conn.lane.getLength(f"{up}_0")
    v.add("m", "into_taper", departLane="0", departPos=f"{length - 1.9:g}", departSpeed="2")
    conn.step()
    take_control(conn, Car("m", v.getLength("m"), v.getWidth("m")))
    v.setSpeed("m", 2.0)
    v.changeSublane("m", zone_side * 1.1)
    conn.step()
    assert v.getLaneID("m") == f"{up}_0" and abs(v.getLateralLanePosition("m") - 1.1) < 1e-6
    conn.step()
    assert v.getLaneID("m").startswith(":"), v.getLaneID("m")


def _lane_after_the_junction(conn: Any) -> str:
    """Step SUMO until the merger ``m`` has left the junction (at most 3 steps); its lane."""
    for _ in range(3):
        conn.step()
        if not conn.vehicle.getLaneID("m").startswith(":"):
            break
    return str(conn.vehicle.getLaneID("m"))


@pytest.mark.parametrize("past", [False, True])
def test_a_merger_inside_the_taper_junction_is_held_on_the_lane_it_leads_to(past: bool) -> None:
    """Against SUMO: inside the junction SUMO carries the merger's offset onto the 2.36 m
    taper lane; ``lane_hold`` keeps it there (it used to be ``inf`` inside a junction, and a
    held step put the merger onto the target lane). 0.3 m past the hold it is put there."""
    import sumo_scenarios
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._fast_frame import fast_frame
    from bridge.sim.engine._sublane import ending_lane, frame_sl, lane_hold
    from bridge.sim.jobs import scenario_sumo_args

    zone = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    frame = fast_frame(zone)
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        _merger_in_the_taper_junction(conn, zone.side)
        v = conn.vehicle
        lane = v.getLaneID("m")
        assert ending_lane(conn, frame, lane) == "e30028_30023_30029_0"
        ((_, lat),) = frame_sl(frame, [v.getPosition("m")])
        hold = lane_hold(conn, frame, "m", lane, lat)
        assert hold < lat + 1.18  # finite, and within the taper lane's half width
        v.changeSublane("m", zone.side * (hold - lat + (0.3 if past else 0.0)))
        landed = _lane_after_the_junction(conn)
    assert landed == ("e30028_30023_30029_1" if past else "e30028_30023_30029_0")


@pytest.mark.parametrize("cross", [False, True])
def test_a_merger_inside_the_taper_junction_that_keeps_its_cell_stays_on_its_lane(
    cross: bool,
) -> None:
    """Against SUMO: inside the junction, ``lane_crossing`` judges the taper lane the
    junction lane leads to (it used to give ``inf`` there, and a merger whose kept cell's
    centre lay 0.3 m further was put onto the target lane). A cell change still crosses."""
    import sumo_scenarios
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._fast_frame import fast_frame
    from bridge.sim.engine._sublane import frame_sl, lane_crossing, reachable_lat, sumo_lateral_move
    from bridge.sim.jobs import scenario_sumo_args

    zone = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    frame = fast_frame(zone)
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        _merger_in_the_taper_junction(conn, zone.side)
        v = conn.vehicle
        ((s, lat),) = frame_sl(frame, [v.getPosition("m")])
        edge, jump = lane_crossing(conn, frame, "m", v.getLaneID("m"), lat, s + 1.0)
        assert lat < edge < lat + 1.18 - 1.1 + 1e-6  # the taper lane's half width, offset 1.1
        target = lat + (CELL if cross else 0.3)
        applied = reachable_lat(target, edge, jump, cross=cross)
        v.changeSublane("m", zone.side * sumo_lateral_move(applied, lat, edge, jump))
        landed = _lane_after_the_junction(conn)
    assert landed == ("e30028_30023_30029_1" if cross else "e30028_30023_30029_0")


def _shipped() -> tuple[Any, Any]:
    """The shipped scenario's merge zone and its fast frame."""
    import sumo_scenarios
    from bridge.sim.engine._fast_frame import fast_frame

    zone = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    return zone, fast_frame(zone)


def _add_merger(conn: Any, edges: list[str], *, back: float, speed: float) -> float:
    """Merger ``m`` on lane 0 of ``edges[0]``, ``back`` [m] before its end at ``speed``
    [m/s], under the bridge's control; returns that lane's length."""
    v = conn.vehicle
    conn.route.add("m_route", edges)
    length = float(conn.lane.getLength(f"{edges[0]}_0"))
    v.add("m", "m_route", departLane="0", departPos=f"{length - back:g}",
          departSpeed=f"{speed:g}")  # fmt: skip
    conn.step()
    take_control(conn, Car("m", v.getLength("m"), v.getWidth("m")))
    return length


def _across_the_edge(request: Any) -> tuple[float, float]:
    """A merger 1 m before the end of the ending lane upstream of the taper, at 12 m/s, so
    that its step takes it onto the taper; ``request(lat, edge, jump, drift)`` gives the
    ``changeSublane`` distance toward one cell over. Returns the target and the landed lat."""
    import sumo_scenarios
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._fast_frame import fast_frame
    from bridge.sim.engine._sublane import frame_sl, lane_crossing, lane_drift
    from bridge.sim.jobs import scenario_sumo_args

    zone = sumo_scenarios.get("dr_chn_merging_zs").merge_zone()
    frame = fast_frame(zone)
    up = "e30021_30022_30039"
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        _add_merger(conn, [up, "e30028_30023_30029", "e30037_30042", "e30018_30019"],
                    back=1.0, speed=12.0)  # fmt: skip
        ((s, lat),) = frame_sl(frame, [v.getPosition("m")])
        s_next = s + 12.0 * 0.5
        edge, jump = lane_crossing(conn, frame, "m", f"{up}_0", lat, s_next)
        drift = lane_drift(frame, f"{up}_0", s, s_next)
        v.setSpeed("m", 12.0)
        v.changeSublane("m", zone.side * request(lat, edge, jump, drift))
        conn.step()
        assert v.getLaneID("m").startswith("e30028_30023_30029")  # it is on the taper now
        ((_, landed),) = frame_sl(frame, [v.getPosition("m")])
    return CELL, landed


def test_a_merger_moving_over_onto_the_taper_lands_in_its_cell_despite_the_drift() -> None:
    """The traced live case (DEVELOPERS.md): commanded one cell from its lane's centre while
    its step takes it onto the taper, a merger was carried 0.9 m further by the taper's
    drift, beside its partner; the moving request aims short by the drift."""
    from bridge.sim.engine._sublane import moving_request, reachable_lat, sumo_lateral_move

    target, landed = _across_the_edge(
        lambda lat, edge, jump, drift: sumo_lateral_move(reachable_lat(CELL, edge, jump), lat,
                                                         edge, jump))  # fmt: skip
    assert landed - target > 0.5  # without the drift: far beyond its cell
    target, landed = _across_the_edge(
        lambda lat, edge, jump, drift: moving_request(reachable_lat(CELL, edge, jump), lat,
                                                      edge, jump, drift))  # fmt: skip
    assert landed == pytest.approx(target, abs=0.1)


@pytest.mark.parametrize("judged_at", ["model", "commanded"])
def test_a_merger_kept_in_its_cell_is_judged_on_the_lane_its_commanded_speed_reaches(
    judged_at: str,
) -> None:
    """Against SUMO, the traced live case (DEVELOPERS.md): a merger standing 2.7 m before
    the end of the lane upstream of the taper, 1.47 m from its centre (the 2.36 m taper lane
    holds 1.18 m), keeping its cell. The model stands; the safety layer drives it on at
    5.8 m/s. Judged at the model's speed, the step stays on its own, wider lane and the kept
    cell's centre passes; SUMO carries the offset into the junction and onto the target
    lane. Judged at the commanded speed, the merger is brought back and stays on the taper."""
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._sublane import frame_sl, reachable_command, sumo_lateral_move
    from bridge.sim.jobs import scenario_sumo_args

    zone, frame = _shipped()
    up = "e30021_30022_30039"
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        _add_merger(conn, [up, "e30028_30023_30029", "e30037_30042", "e30018_30019"],
                    back=2.7, speed=0.0)  # fmt: skip
        v.setSpeed("m", 0.0)
        v.changeSublane("m", zone.side * 1.47)
        conn.step()
        assert v.getLaneID("m") == f"{up}_0" and abs(v.getLateralLanePosition("m") - 1.47) < 0.01
        ((s, lat),) = frame_sl(frame, [v.getPosition("m")])
        keep = lat + 0.01  # the centre of its lateral cell, just beyond where it is
        speed = 0.0 if judged_at == "model" else 5.8
        lat_cmd, edge, jump = reachable_command(conn, frame, "m", f"{up}_0", lat,
                                                s + speed * 0.5, keep, cross=False)  # fmt: skip
        assert (lat_cmd == keep) == (judged_at == "model")
        v.setSpeed("m", 5.8)
        v.changeSublane("m", zone.side * sumo_lateral_move(lat_cmd, lat, edge, jump))
        landed = _lane_after_the_junction(conn)
    assert landed == ("e30028_30023_30029_1" if judged_at == "model" else "e30028_30023_30029_0")


@pytest.mark.parametrize("put", [False, True])
def test_a_merger_moving_over_past_the_end_of_its_lane_is_put_on_the_target_lane(
    put: bool,
) -> None:
    """Against SUMO: a merger 1.5 m before the end of the taper lane at 12 m/s, 0.9 m from
    its centre toward the target lane, moving over. SUMO moves it along its lane first and
    halts it at the lane's end; put on the target lane by ``lane_end_crossing`` it drives
    its 6 m there. A step that ends on its lane is left alone."""
    from bridge.sim.engine import open_sumo
    from bridge.sim.engine._sublane import frame_sl, lane_end_crossing
    from bridge.sim.jobs import scenario_sumo_args

    zone, frame = _shipped()
    taper = "e30028_30023_30029"
    with open_sumo(scenario_sumo_args("dr_chn_merging_zs", seed=0)) as conn:
        v = conn.vehicle
        length = _add_merger(conn, [taper, "e30037_30042", "e30018_30019"], back=7.5, speed=0.0)
        v.setSpeed("m", 12.0)  # speed mode 32: 12 m/s in one step, 6 m on
        v.changeSublane("m", zone.side * 0.9)
        conn.step()
        assert v.getLaneID("m") == f"{taper}_0"
        assert length - v.getLanePosition("m") == pytest.approx(1.5, abs=0.01)
        assert lane_end_crossing(conn, frame, "m", f"{taper}_0", 1.0) is None  # ends on it
        onto = lane_end_crossing(conn, frame, "m", f"{taper}_0", 6.0)
        assert onto is not None and onto[0] == f"{taper}_1"
        ((s, _),) = frame_sl(frame, [v.getPosition("m")])
        if put:
            v.moveTo("m", *onto)
        else:
            v.changeSublane("m", zone.side * 2.0)
        conn.step()
        ((s_after, _),) = frame_sl(frame, [v.getPosition("m")])
        speed = v.getSpeed("m")
    if put:
        assert speed == pytest.approx(12.0) and s_after - s == pytest.approx(6.0, abs=0.3)
    else:  # halted at the end of its lane
        assert speed < 1.0 and s_after - s < 2.0
