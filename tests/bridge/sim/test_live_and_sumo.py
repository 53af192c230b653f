from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bridge.mapping import heading_from_sumo_angle
from bridge.sim.drivers import LevelBelief, QlkController
from bridge.sim.engine import (
    CarState,
    CoSimSettings,
    Outline,
    PairControl,
    colliding_pairs,
    open_sumo,
    step_columns,
)
from bridge.sim.engine._merge_pairs import insert_car
from bridge.sim.jobs import simulate
from tests.bridge.sim.lane_drop import LaneDrop


@pytest.mark.parametrize(("lat", "t_x", "overlap"), [
    (1.5, -79.0, True),  # side by side, the merger over the lane line
    (1.5, -77.0, True),  # the merger's front corner in the target car's flank
    (1.0, -79.0, False),  # still clear of the target lane's car
])
def test_collision_check_on_a_straddling_car_in_sumo(
    lane_drop: LaneDrop, lat: float, t_x: float, overlap: bool
) -> None:
    """A merger straddling the lane line (still on its old lane) next to a target-lane car.

    Outlines use SUMO's heading (a car moving sideways is turned, here by about 20 deg).
    (In this fixture SUMO 1.28 lists these collisions too; our check does not depend on it.)
    """
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        v = conn.vehicle
        insert_car(conn, "m", CarState(-80.0, -5.25, 5.0), type_id="qlk")
        insert_car(conn, "t", CarState(t_x, -1.75, 5.0), type_id="qlk")
        v.setWidth("m", 2.5)
        v.setParameter("m", "laneChangeModel.lcAccelLat", "50")
        v.setMaxSpeedLat("m", 5.0)
        v.changeSublane("m", lat)
        conn.step()
        assert v.getLaneID("m") == "up_0" and v.getLaneID("t") == "up_1"  # still straddling
        assert abs(v.getLateralLanePosition("m") - lat) < 1e-6
        outlines = {
            vid: Outline(*v.getPosition(vid), heading_from_sumo_angle(v.getAngle(vid)),
                         v.getLength(vid), v.getWidth(vid))
            for vid in ("m", "t")
        }
        assert colliding_pairs(outlines) == ([("m", "t")] if overlap else [])


def _live(lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any, seed: int,
          out: Path | None) -> Any:
    def factory(pid: str, spec: Any) -> PairControl:
        assert spec is None
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=1, levels="online"),
                           QlkController(hierarchy.pi[1], car=2, level=1, levels="online"),
                           beliefs, (None, None), "online")

    settings = CoSimSettings(mode="live", end_time=150.0, run_id="live")
    return simulate(lane_drop.args(seed=seed, both=True), frame=zone, merge=merge,
                    factory=factory, settings=settings, seed=seed, out_dir=out, n_levels=3)


def test_live_mode_takes_over_pairs_in_traffic_and_releases_them(
    tmp_path: Path, lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    res = _live(lane_drop, zone, merge, hierarchy, 8, tmp_path / "a")
    assert res.n_steps == 300
    assert len(res.interactions) >= 3
    cols = step_columns(3)
    rows = [dict(zip(cols, r)) for r in res.step_rows]
    taken = set()
    for d in res.interactions:
        assert d["mode"] == "live" and d["level_source"] == "online"
        assert d["merger_id"].startswith("bge.") and d["target_id"].startswith("bg")
        assert d["end_reason"] in ("merged", "terminal", "left_network", "max_steps",
                                   "end_of_run")
        taken |= {d["merger_id"], d["target_id"]}
        mine = [r for r in rows if r["interaction_id"] == d["interaction_id"]]
        m0 = next(r for r in mine if r["role"] == "merger")
        assert m0["lane"] == "up_0" and m0["controlled"] == 1
    assert len(taken) == 2 * len(res.interactions)  # every car is taken over at most once
    merged = [d for d in res.interactions if d["end_reason"] == "merged"]
    assert merged and all(d["merge_order"] != "none" for d in merged)
    again = _live(lane_drop, zone, merge, hierarchy, 8, tmp_path / "b")
    assert len(again.interactions) == len(res.interactions)
    first = (tmp_path / "a" / "steps.csv").read_bytes()
    assert first == (tmp_path / "b" / "steps.csv").read_bytes()


def test_insert_car_on_a_junction_moves_to_the_next_lane(lane_drop: LaneDrop) -> None:
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        insert_car(conn, "a", CarState(-100.0, -5.25, 4.0), type_id="qlk")
        insert_car(conn, "j", CarState(1.0, -1.75, 4.0), type_id="qlk")  # inside junction B
        v = conn.vehicle
        assert v.getLaneID("a") == "up_0" and abs(v.getPosition("a")[0] + 100.0) < 1e-6
        assert v.getLaneID("j") == "down_0" and abs(v.getLanePosition("j")) < 1e-9
        assert v.getSpeedMode("a") == 32 and v.getSpeed("a") == 4.0  # at once, before a step
        conn.step()
        assert abs(v.getSpeed("a") - 4.0) < 1e-9  # the commanded speed, exactly
        assert abs(v.getPosition("a")[0] - (-100.0 + 4.0 * 0.5)) < 1e-9


def test_find_live_pairs_from_the_merge_frame() -> None:
    from bridge.sim.engine._merge_pairs import find_live_pairs
    from tests.bridge.sim.lane_drop import X_END, Y_ENDING, Y_TARGET, StraightFrame

    pos = {
        "m1": (X_END - 10.0, Y_ENDING), "m2": (X_END - 30.0, Y_ENDING + 0.5),
        "far": (X_END - 100.0, Y_ENDING), "t1": (X_END - 12.0, Y_TARGET),
        "t2": (X_END - 25.0, Y_TARGET), "t3": (X_END - 9.0, Y_TARGET), "other": (0.0, 10.0),
    }
    kw = dict(lane_width=3.5, merger_range=(-40.0, 0.0), target_range=(-40.0, 10.0),
              max_gap=15.0)
    got = find_live_pairs(pos, StraightFrame(), exclude=set(), **kw)  # type: ignore[arg-type]
    assert got == [("m1", "t3"), ("m2", "t2")]
    got = find_live_pairs(pos, StraightFrame(), exclude={"t3"}, **kw)  # type: ignore[arg-type]
    assert got == [("m1", "t1"), ("m2", "t2")]


def test_sumo_baseline_detects_pairs_and_leaves_them_to_sumo(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """``drivers = sumo``: the same live pair rule, but SUMO keeps driving every car."""
    from bridge.sim.drivers import sumo_factory

    settings = CoSimSettings(mode="live", end_time=80.0, run_id="sumo", algorithm="sumo")
    res = simulate(lane_drop.args(seed=5, both=True), frame=zone, merge=merge,
                   factory=sumo_factory(), settings=settings, seed=5, out_dir=None)
    assert len(res.interactions) >= 2
    assert all(d["commanded_car_steps"] == 0 and d["safety_overrides"] == 0
               for d in res.interactions)  # fmt: skip
    cols = step_columns(0)
    rows = [dict(zip(cols, r)) for r in res.step_rows if r[4] in ("merger", "target")]
    assert rows and all(r["action"] == -1 for r in rows)
    # the same SUMO run without the bridge: every observed car is where the bridge logged it
    logged = {(r["time"], r["vehicle_id"]): (r["x"], r["y"], r["speed"]) for r in rows}
    seen = 0
    with open_sumo(lane_drop.args(seed=5, both=True)) as conn:
        while conn.time() < 80.0 - 1e-9:
            t = conn.time()
            for vid in conn.vehicle.getIDList():
                if (t, vid) in logged:
                    x, y = conn.vehicle.getPosition(vid)
                    assert (x, y, conn.vehicle.getSpeed(vid)) == logged[(t, vid)]
                    seen += 1
            conn.step()
    assert seen == len(rows)


@pytest.mark.parametrize("cancel", [False, True])
def test_a_released_merger_is_not_held_by_the_bridges_last_lateral_request(
    lane_drop: LaneDrop, cancel: bool
) -> None:
    """A lateral request SUMO cannot finish outlives the release unless it is cancelled.

    The bridge asks a SUMO car on the ending lane to move toward the road edge (as a hold
    against a tapering lane can), then gives it back. Left alone, SUMO keeps the request and
    the car stands at the end of the ending lane for good; with the request cancelled
    (:func:`~bridge.sim.engine._takeover.end_lateral_request`, as every release does) it merges.
    """
    from bridge.sim.engine._takeover import (
        Car,
        end_lateral_request,
        restore_control,
        save_control,
        take_control,
    )

    with open_sumo(lane_drop.args(traffic=False)) as conn:
        v = conn.vehicle
        v.add("m", "main", typeID="late", departLane="0", departPos="200", departSpeed="6")
        conn.step()
        car = Car("m", 4.5, 1.8)
        saved = save_control(conn, car)
        take_control(conn, car)
        for _ in range(4):
            v.setSpeed("m", 6.0)
            v.changeSublane("m", -1.0)
            conn.step()
        restore_control(conn, car, saved)
        if cancel:
            end_lateral_request(conn, car, {"m"})
        lanes = []
        for _ in range(60):
            conn.step()
            lanes.append(v.getLaneID("m") if "m" in v.getIDList() else "gone")
        if cancel:
            assert lanes[-1] in ("down_0", "gone")
        else:
            assert lanes[-1] == "up_0" and v.getSpeed("m") == 0.0  # stuck at the lane end


def test_a_pair_whose_car_touches_another_car_is_taken_over_only_once_apart(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """A contact that began under SUMO's drivers is not handed to the learned drivers."""
    import numpy as np

    from bridge.sim.drivers import ConstantController
    from bridge.sim.engine import CoSimEngine
    from bridge.sim.engine._pair_observation import touching
    from tests.bridge.sim.lane_drop import X_END, Y_ENDING, Y_TARGET

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(ConstantController(4), ConstantController(2))

    with open_sumo(lane_drop.args(traffic=False)) as conn:
        cars = {"m": (X_END - 15.0, Y_ENDING), "t": (X_END - 14.0, Y_TARGET),
                "x": (X_END - 16.0, Y_TARGET)}  # x's front 2 m behind t's: 2.5 m overlap
        for vid, (x, y) in cars.items():
            insert_car(conn, vid, CarState(x, y, 0.0), type_id="car", exact=True)
        positions = {vid: conn.vehicle.getPosition(vid) for vid in cars}
        assert touching(conn, ("m", "t"), positions)
        assert not touching(conn, ("m",), positions)  # the contact is t's and x's only
        settings = CoSimSettings(mode="live", end_time=60.0, run_id="touch")
        engine = CoSimEngine(conn, zone, merge, factory=factory, settings=settings,
                             rng=np.random.default_rng(0))  # fmt: skip
        engine.step(conn.time())
        assert engine.active == {}  # neither (m, t) nor (m, x)
        conn.vehicle.remove("x")
        conn.step()
        engine.step(conn.time())
        assert [(a.merger.vid, a.target.vid) for a in engine.active.values()] == [("m", "t")]


def test_a_target_car_off_its_lane_centre_toward_the_merger_is_taken_over_once_on_it(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The game puts car 2 on the target-lane centre: a target-lane car 1 m off it toward
    the ending lane (SUMO's lane change not finished) is not taken over; back on it, it is."""
    import numpy as np

    from bridge.sim.drivers import ConstantController
    from bridge.sim.engine import CoSimEngine
    from bridge.sim.engine._merge_pairs import TARGET_CENTRE_TOLERANCE, target_on_centre
    from bridge.sim.engine._sublane import frame_sl
    from tests.bridge.sim.lane_drop import X_END, Y_ENDING, Y_TARGET

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(ConstantController(4), ConstantController(2))

    width, tol = merge.config.lane_width, TARGET_CENTRE_TOLERANCE
    assert target_on_centre(width - 0.9, width + 0.9, 1.8, width)  # upright on the centre
    assert target_on_centre(width + 0.1, width + 1.9, 1.8, width)  # off it, away from the merger
    assert not target_on_centre(width - 0.9 - tol - 0.01, width + 0.9 - tol, 1.8, width)
    assert not target_on_centre(width - 0.9, width + 0.9 + tol + 0.01, 1.8, width)  # turned
    toward = 1.0 if Y_ENDING > Y_TARGET else -1.0  # network y toward the ending lane
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        insert_car(conn, "m", CarState(X_END - 15.0, Y_ENDING, 0.0), type_id="car", exact=True)
        insert_car(conn, "t", CarState(X_END - 14.0, Y_TARGET + toward, 0.0), type_id="car",
                   exact=True)  # fmt: skip
        conn.step()  # moveToXY takes effect in the next step
        (_, lat), = frame_sl(zone, [conn.vehicle.getPosition("t")])
        assert lat == pytest.approx(width - 1.0, abs=0.05)
        settings = CoSimSettings(mode="live", end_time=60.0, run_id="centre")
        engine = CoSimEngine(conn, zone, merge, factory=factory, settings=settings,
                             rng=np.random.default_rng(0))  # fmt: skip
        engine.step(conn.time())
        assert engine.active == {}
        edge, lane = conn.vehicle.getRoadID("t"), conn.vehicle.getLaneIndex("t")
        conn.vehicle.moveToXY("t", edge, lane, X_END - 14.0, Y_TARGET, keepRoute=1)
        conn.step()
        (_, lat), = frame_sl(zone, [conn.vehicle.getPosition("t")])
        assert lat == pytest.approx(width, abs=0.05)
        engine.step(conn.time())
        assert [(a.merger.vid, a.target.vid) for a in engine.active.values()] == [("m", "t")]
