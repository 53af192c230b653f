"""The safety layer (bridge.sim.safety) in the lane-drop fixture."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import ConstantController
from bridge.sim.engine import CoSimSettings, PairControl, open_sumo, run_cosim, step_columns
from bridge.sim.engine._merge_pairs import pair_spec
from tests.bridge.sim.lane_drop import X_END, LaneDrop
from tests.bridge.sim.safety_fixture import (
    golden_rows,
    read_golden,
    scripted_traffic_run,
    toy_conn,
)

BLOCKER = "blocker"


def _spec(zone: Any, merge: Any, s1: float, v1: float, s2: float, v2: float, steps: int,
          lat1: float = 0.0) -> Any:
    one = np.ones(1)
    spec = pair_spec("p0", zone, s1=s1 * one, lat1=lat1 * one, v1=v1 * one, s2=s2 * one,
                     lat2=merge.config.lane_width * one, v2=v2 * one, start_time=2.0)  # fmt: skip
    return type(spec)(spec.interaction_id, spec.start_time, spec.merger, spec.target, steps)


def _always_merging(merge: Any, spec: Any, *, s_block: float) -> dict[str, Any]:
    """``_run_with_blocker`` options: the merger keeps its speed and always moves over, the
    target brakes, a car stands in the target lane at ``s_block``."""
    acc = merge.config.accelerations
    move_keep_speed, brake = 2 * acc.index(0.0) + 1, acc.index(min(acc))
    return dict(lane="up_1", s_block=s_block, spec=spec, merger_action=move_keep_speed,
                target_action=brake)  # fmt: skip


def _run_with_blocker(lane_drop: LaneDrop, zone: Any, merge: Any, *, lane: str, s_block: float,
                      spec: Any, merger_action: int, target_action: int, safety: bool) -> Any:
    """One pair in an empty road next to a standing background car (front bumper ``s``)."""
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        veh = conn.vehicle
        veh.add(BLOCKER, "main", typeID="car")
        start_x = conn.lane.getShape(lane)[0][0]
        veh.moveTo(BLOCKER, lane, s_block + X_END - start_x)
        veh.setSpeed(BLOCKER, 0.0)
        veh.setLaneChangeMode(BLOCKER, 0)
        conn.step()
        return _cosim(conn, zone, merge, spec, ConstantController(merger_action),
                      ConstantController(target_action), safety=safety)  # fmt: skip


def _cosim(conn: Any, zone: Any, merge: Any, spec: Any, merger: Any, target: Any, *,
           safety: bool) -> tuple[Any, list[dict[str, Any]]]:  # fmt: skip
    """Run one pair with the given controllers; the result and its step rows as dicts."""
    res = run_cosim(conn, zone, merge, pairs=[spec],
                    factory=lambda pid, _: PairControl(merger, target),
                    settings=CoSimSettings(replay_clearance=0.0, safety=safety),
                    rng=np.random.default_rng(0))  # fmt: skip
    cols = step_columns(res.n_levels)
    return res, [dict(zip(cols, r)) for r in res.step_rows]


def test_a_standing_car_ahead_stops_the_controlled_car(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The target-lane car keeps 6 m/s toward a car standing 36 m ahead: the layer stops it."""
    spec = _spec(zone, merge, s1=-21.0, v1=3.0, s2=-20.0, v2=6.0, steps=40)
    keep = merge.config.accelerations.index(0.0)
    kw = dict(lane="down_0", s_block=16.0, spec=spec, merger_action=0, target_action=keep)
    res, rows = _run_with_blocker(lane_drop, zone, merge, safety=True, **kw)
    (summary,) = res.interactions
    target = [r for r in rows if r["role"] == "target"]
    blocker = [r for r in rows if r["vehicle_id"] == BLOCKER]
    assert summary["collision"] == 0 and summary["collided_with"] == ""
    block_s = {b["time"]: b["s"] for b in blocker}
    gaps = [block_s[r["time"]] - 4.5 - r["s"] for r in target if r["time"] in block_s]
    assert len(gaps) > 5 and min(gaps) > 0.0  # bumper to bumper (the fixture's cars: 4.5 m)
    assert target[-1]["speed"] == 0.0  # standing behind it
    flagged = [r for r in target if r["safety_override"]]
    assert flagged and all(r["safety_override"] == f"follow:{BLOCKER}" for r in flagged)
    assert all(r["safety_speed_cut"] > 0 for r in flagged)
    assert summary["safety_overrides"] == len(flagged)
    assert 0 < summary["override_share"] < 1
    assert all(r["action"] in (keep, -1) for r in target)  # the model's choice is logged
    # without the layer the same pair drives into the standing car
    res_off, _ = _run_with_blocker(lane_drop, zone, merge, safety=False, **kw)
    assert BLOCKER in res_off.interactions[0]["collided_with"]
    assert res_off.interactions[0]["safety_overrides"] == 0


def test_the_lateral_move_waits_for_a_safe_gap_on_the_target_lane(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The merger always wants to merge, next to a car standing in the target lane."""
    cfg = merge.config
    spec = _spec(zone, merge, s1=-20.0, v1=3.0, s2=-21.0, v2=0.0, steps=30)
    summary, merger, held = _held_beside_the_blocker(lane_drop, zone, merge, spec, "lane_gap")
    assert all(r["safety_lat_held"] == pytest.approx(cfg.dy1) for r in held)
    block_rear = -15.0 - 4.5
    for r in merger:  # beside the standing car, the merger stays clear of its lane band
        if r["s"] - cfg.car_length < -15.0 and r["s"] > block_rear:
            assert r["lat"] < cfg.lane_width - (1.8 + cfg.car_width) / 2
    assert summary["merge_order"] != "none"  # it merges once past the standing car
    first_move = next(r for r in merger if r["lat"] > 1.5 * cfg.dy1)
    assert first_move["s"] - cfg.car_length > -15.0  # not before its rear has passed


def _held_beside_the_blocker(lane_drop: LaneDrop, zone: Any, merge: Any, spec: Any, rule: str
                             ) -> tuple[dict[str, Any], list[dict[str, Any]], list[dict[str, Any]]]:
    """Held by ``rule`` beside the blocker, no collision; without the layer, into it."""
    kw = _always_merging(merge, spec, s_block=-15.0)
    res, rows = _run_with_blocker(lane_drop, zone, merge, safety=True, **kw)
    (summary,) = res.interactions
    merger = [r for r in rows if r["role"] == "merger"]
    assert summary["collision"] == 0
    held = [r for r in merger if r["safety_override"].startswith(rule)]
    assert held and all(r["safety_override"] == f"{rule}:{BLOCKER}" for r in held)
    res_off, _ = _run_with_blocker(lane_drop, zone, merge, safety=False, **kw)
    assert BLOCKER in res_off.interactions[0]["collided_with"]
    return summary, merger, held


def test_safety_off_reproduces_the_trajectories_from_before_the_layer(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    off = scripted_traffic_run(lane_drop, zone, merge, safety=False)
    assert golden_rows(off) == read_golden()
    assert all(r[step_columns(0).index("safety_override")] == "" for r in off.step_rows)
    on = scripted_traffic_run(lane_drop, zone, merge)  # the default: on
    assert golden_rows(on) != read_golden()  # the layer does act in this fixture
    assert sum(d["safety_overrides"] for d in on.interactions) > 0
    bg_off = sum(bool(d["collided_with"]) for d in off.interactions)
    bg_on = sum(bool(d["collided_with"]) for d in on.interactions)
    assert bg_on <= bg_off


FOLLOWER = "follower"


def _hard_merge() -> Any:
    """The fixture's grid with the paper's speeds: braking at 12 m/s^2 (SUMO cars: 9)."""
    from qlk.games import make_game
    from tests.bridge.sim.conftest import game_config

    return make_game("merge-small", **game_config(), accelerations=(-12.0, 0.0, 12.0),
                     v_max=12.0)  # fmt: skip


def _run_with_follower(lane_drop: LaneDrop, zone: Any, merge: Any, *, safety: bool) -> Any:
    """The target-lane car brakes as hard as the game lets it, a SUMO car close behind."""
    spec = _spec(zone, merge, s1=-30.0, v1=0.0, s2=-18.0, v2=12.0, steps=16)
    brake = merge.config.accelerations.index(min(merge.config.accelerations))
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        veh = conn.vehicle
        veh.add(FOLLOWER, "main", typeID="car", departSpeed="14")
        start_x = conn.lane.getShape("up_1")[0][0]
        # its front 3 m behind the target car's rear bumper when the pair starts (t = 2 s)
        veh.moveTo(FOLLOWER, "up_1", (-18.0 + X_END - 4.5 - 3.0) - 14.0 * 2.0 - start_x)
        veh.setLaneChangeMode(FOLLOWER, 0)
        conn.step()

        def factory(pid: str, _: Any) -> PairControl:
            return PairControl(ConstantController(0), ConstantController(brake))

        res = run_cosim(conn, zone, merge, pairs=[spec], factory=factory,
                        settings=CoSimSettings(replay_clearance=0.0, safety=safety),
                        rng=np.random.default_rng(0))  # fmt: skip
    cols = step_columns(res.n_levels)
    return res, [dict(zip(cols, r)) for r in res.step_rows]


def test_a_hard_braking_car_leaves_its_follower_room_to_stop(
    lane_drop: LaneDrop, zone: Any
) -> None:
    """The target-lane car wants to stop at once; the SUMO car 3 m behind it cannot follow."""
    merge = _hard_merge()
    res_off, _ = _run_with_follower(lane_drop, zone, merge, safety=False)
    assert FOLLOWER in res_off.interactions[0]["collided_with"]  # it rear-ends the pair car
    res, rows = _run_with_follower(lane_drop, zone, merge, safety=True)
    (summary,) = res.interactions
    assert FOLLOWER not in summary["collided_with"]
    target = [r for r in rows if r["role"] == "target"]
    raised = [r for r in target if r["safety_override"] == f"rear:{FOLLOWER}"]
    assert raised and all(r["safety_speed_cut"] < 0 for r in raised)  # speed added
    speeds = [r["speed"] for r in target]
    assert speeds[-1] < speeds[0]  # it still brakes, as hard as the follower can answer
    brake = -min(merge.config.accelerations) * 0.5
    assert any(a - b < brake - 1e-6 for a, b in zip(speeds, speeds[1:]) if a > 0)


def test_min_future_gap_follows_the_euler_update() -> None:
    from bridge.sim.safety._frame_cars import min_future_gap

    # both stand: the gap stays
    assert min_future_gap(3.0, 0.0, 9.0, 0.0, 9.0, 0.5) == 3.0
    # follower at 9 m/s behind a standing car, braking 9 m/s^2: 4.5 + 0 = 2.25 m driven
    assert min_future_gap(3.0, 0.0, 9.0, 9.0, 9.0, 0.5) == pytest.approx(3.0 - 2.25)
    # equal speeds and braking: the gap never shrinks
    assert min_future_gap(1.0, 10.0, 6.0, 10.0, 6.0, 0.5) == pytest.approx(1.0)
    # the leader brakes harder than the follower can: the gap closes
    assert min_future_gap(5.0, 10.0, 12.0, 10.0, 4.5, 0.5) < 0.0


def test_a_move_under_way_waits_beside_a_car_in_the_target_lane(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The merger is half-way over (lateral cell 1) beside a car standing in the target lane.

    It keeps asking to move on; the side guard holds it clear of the car's band until the
    gap behind the car is safe, then lets it merge. Without the layer it moves into the car.
    """
    cfg = merge.config
    spec = _spec(zone, merge, s1=-17.0, v1=3.0, s2=-40.0, v2=0.0, steps=30, lat1=cfg.dy1)
    summary, merger, held = _held_beside_the_blocker(lane_drop, zone, merge, spec, "side")
    assert all(r["safety_lat_held"] > 0 for r in held)
    band_lo = cfg.lane_width - 1.8 / 2  # the standing car's band (fixture car: 1.8 m wide)
    for r in merger:  # alongside the standing car the merger's footprint stays out of it
        if r["s"] > -15.0 - 4.5 and r["s"] - cfg.car_length < -15.0:
            assert r["lat"] + cfg.car_width / 2 < band_lo
    assert summary["merge_order"] != "none"  # it merges once past the standing car


def test_lane_hold_keeps_a_held_merger_on_the_narrower_of_its_lane_and_the_next() -> None:
    from types import SimpleNamespace

    from bridge.sim.engine._sublane import HOLD_MARGIN, lane_hold
    from sumo_scenarios.merge_zone import LaneGeometry

    shape = np.array([[0.0, 0.0], [10.0, 0.0]])
    zone = SimpleNamespace(ending_lanes=("a_0", "b_0"), side=1,
                           lanes=(LaneGeometry("a_0", shape, 4.0), LaneGeometry("b_0", shape, 2.0),
                                  LaneGeometry("b_1", shape, 3.5)))  # fmt: skip
    widths = {"a_0": 4.0, "b_0": 2.0, "b_1": 3.5}
    conn = SimpleNamespace(lane=SimpleNamespace(getWidth=widths.__getitem__),
                           vehicle=SimpleNamespace(getLateralLanePosition=lambda vid: 0.5))
    # on a_0 (4 m) before the 2 m wide b_0: the centre may go 1 m - margin from b_0's centre
    assert lane_hold(conn, zone, "m", "a_0", 0.7) == pytest.approx(0.7 + 1.0 - HOLD_MARGIN - 0.5)
    assert lane_hold(conn, zone, "m", "b_0", 0.7) == pytest.approx(0.7 + 1.0 - HOLD_MARGIN - 0.5)
    assert lane_hold(conn, zone, "m", "b_1", 0.7) == np.inf  # changed lanes: no limit


def test_a_merger_that_stays_in_its_lane_stops_before_its_end(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The model keeps the merger in the ending lane at 6 m/s: the layer stops it at the end.

    (A merger the side guard holds is in the same place; SUMO's own drivers stop there too.)
    Without the layer SUMO halts the car at the lane end from 6 m/s within one step (12 m/s^2,
    more than a follower can answer).
    """
    cfg = merge.config
    spec = _spec(zone, merge, s1=-30.0, v1=6.0, s2=-60.0, v2=0.0, steps=30)
    keep_lane_and_speed = 2 * cfg.accelerations.index(0.0)
    brake = cfg.accelerations.index(min(cfg.accelerations))
    kw = dict(lane="up_1", s_block=-150.0, spec=spec, merger_action=keep_lane_and_speed,
              target_action=brake)  # fmt: skip
    res, rows = _run_with_blocker(lane_drop, zone, merge, safety=True, **kw)
    merger = [r for r in rows if r["role"] == "merger"]
    ended = [r for r in merger if r["safety_override"] == "lane_end:"]
    assert ended and all(r["safety_speed_cut"] > 0 for r in ended)
    assert max(r["s"] for r in merger) < 0.0  # never past the end of its lane
    assert merger[-1]["speed"] == 0.0 and merger[-1]["lane"] == "up_0"
    _, rows_off = _run_with_blocker(lane_drop, zone, merge, safety=False, **kw)
    off = [r for r in rows_off if r["role"] == "merger"]

    def hardest(rs: list[dict[str, Any]]) -> float:  # [m/s^2]
        return max((a["speed"] - b["speed"]) / 0.5 for a, b in zip(rs, rs[1:]))

    emergency = 9.0  # [m/s^2] SUMO's default emergencyDecel (the fixture's vTypes)
    assert hardest(merger) <= emergency  # a stop the cars behind can follow
    assert hardest(off) > emergency  # SUMO halts it at the lane end within one step


def test_the_lane_end_stop_is_only_for_a_merger_still_on_its_ending_lane() -> None:
    """``lat1_hold`` finite: on an ending lane (stop); ``inf``: changed lanes (no stop)."""
    from types import SimpleNamespace

    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    veh = SimpleNamespace(
        getLeader=lambda vid, dist: None, getMinGap=lambda vid: 2.5,
        getEmergencyDecel=lambda vid: 9.0, getDecel=lambda vid: 4.5,
        getAccel=lambda vid: 2.6, getSpeedMode=lambda vid: 32,
        getFollowSpeed=lambda vid, v, gap, vl, bl, lid="": min(v + 1.3, gap),  # toy Krauss
    )  # fmt: skip
    conn = SimpleNamespace(vehicle=veh)
    m = FrameCar("m", s=-3.0, lat=1.0, speed=6.0, length=4.5, width=1.8)
    g = FrameCar("g", s=-20.0, lat=4.0, speed=6.0, length=4.5, width=1.8)
    for hold, stops in ((2.0, True), (math.inf, False)):
        cmd = PairCommand(6.0, 6.0, 1.0, 1.0, lat1_hold=hold)
        out, overrides = bound_pair(conn, m, g, cmd, [], dt=0.5, target_lat=4.0, brake=12.0)
        assert any(o.bound == "lane_end" for o in overrides) is stops
        assert (out.speed1 < 6.0) is stops


def test_a_partner_slowed_by_the_layer_is_followed_and_otherwise_left_to_the_model() -> None:
    """The partner bound: the target brakes for a standing car, the merger behind it too."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    m = FrameCar("m", s=-17.0, lat=4.0, speed=10.0, length=4.5, width=1.8)  # merged, behind
    g = FrameCar("g", s=-10.0, lat=4.0, speed=10.0, length=4.5, width=1.8)
    standing = FrameCar("b", s=-3.0, lat=4.0, speed=0.0, length=4.5, width=1.8)
    cmd = PairCommand(10.0, 10.0, 4.0, 4.0)
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [standing], dt=0.5, target_lat=4.0,
                                brake=12.0)  # fmt: skip
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [
        ("merger", "partner", "g"), ("target", "follow", "b")]
    assert out.speed2 == pytest.approx(10.0 - 12.0 * 0.5)  # the hardest braking it has
    assert out.speed1 == pytest.approx(10.0 - 12.0 * 0.5)  # 2.5 m behind it: the same
    # nothing ahead of the target: the merger closing in on its partner is the model's
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], dt=0.5, target_lat=4.0, brake=12.0)
    assert overrides == () and out == cmd


def test_a_follower_that_sumo_does_not_let_see_the_car_is_kept_out_of_reach() -> None:
    """The rear bound with a blind follower: the car keeps its speed instead of stopping.

    A merged merger SUMO turned while it moved sideways reaches back into the lane beside
    (footprint ``lo`` 1.5 m), where a SUMO car comes up at 10.8 m/s without having it as
    its leader (the traced live case, DEVELOPERS.md): it will not brake for the merger.
    """
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    m = FrameCar("m", s=-27.0, lat=4.0, speed=6.6, length=4.5, width=1.8, lo=1.5)
    g = FrameCar("g", s=-60.0, lat=4.0, speed=5.0, length=4.5, width=1.8)  # far behind
    f = FrameCar("f", s=-47.8, lat=1.5, speed=10.8, length=4.5, width=1.8)
    stop = PairCommand(0.0, 5.0, 4.0, 4.0)
    kw: dict[str, Any] = dict(dt=0.5, target_lat=4.0, brake=12.0)
    out, overrides = bound_pair(toy_conn(sumo_driven=("f",)), m, g, stop, [f], **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "rear", "f")]
    assert out.speed1 == pytest.approx(6.6)  # it would catch the car within 3.5 s anyway
    # SUMO names the merger as its leader, but their upright extents do not meet (SUMO's
    # sublane car following ignores the merger's angle): blind all the same
    named = toy_conn({"f": ("m", 14.1)}, sumo_driven=("f",))
    out, overrides = bound_pair(named, m, g, stop, [f], **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "rear", "f")]
    # a follower behind the merger's upright extent, braking for it: the merger may stop
    behind = FrameCar("f", s=-47.8, lat=3.0, speed=10.8, length=4.5, width=1.8)
    out, overrides = bound_pair(named, m, g, stop, [behind], **kw)
    assert overrides == () and out == stop
    # a follower with a leader of its own before the merger brakes for that one
    shielded = toy_conn({"f": ("x", 5.0)}, sumo_driven=("f",))
    out, overrides = bound_pair(shielded, m, g, stop, [f], **kw)
    assert overrides == () and out == stop
    # far enough behind, a blind follower does not hold the merger
    far = FrameCar("f", s=-80.0, lat=1.5, speed=10.8, length=4.5, width=1.8)
    out, overrides = bound_pair(toy_conn(sumo_driven=("f",)), m, g, stop, [far], **kw)
    assert overrides == () and out == stop


def test_a_speed_the_rear_bound_adds_never_takes_the_car_into_its_partner() -> None:
    """The blind follower of the previous test, with the target car standing 3 m ahead."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    m = FrameCar("m", s=-27.0, lat=4.0, speed=6.6, length=4.5, width=1.8, lo=1.5)
    f = FrameCar("f", s=-47.8, lat=1.5, speed=10.8, length=4.5, width=1.8)
    conn = toy_conn(sumo_driven=("f",))
    stop = PairCommand(0.0, 0.0, 4.0, 4.0)
    kw: dict[str, Any] = dict(dt=0.5, target_lat=4.0, brake=12.0)
    close = FrameCar("g", s=-19.5, lat=4.0, speed=0.0, length=4.5, width=1.8)
    out, overrides = bound_pair(conn, m, close, stop, [f], **kw)
    # following its partner 3 m ahead allows no more than braking as hard as it can
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "rear", "f")]
    assert out.speed1 == pytest.approx(6.6 - 12.0 * 0.5)
    far = FrameCar("g", s=20.0, lat=4.0, speed=0.0, length=4.5, width=1.8)
    out_far, _ = bound_pair(conn, m, far, stop, [f], **kw)
    assert out_far.speed1 == pytest.approx(6.6)  # nothing ahead: out of the follower's reach


def test_a_merger_keeping_its_lane_is_not_carried_into_a_car_beside_by_the_taper() -> None:
    """The drift bound: the ending lane's centre runs 0.3 m sideways per metre toward the
    target lane, the merger keeps its lane beside a target-lane car; it may drive on only
    as far as keeps its footprint out of that car's band (with the margin)."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair
    from bridge.sim.safety._frame_cars import LAT_MARGIN

    m = FrameCar("m", s=-10.0, lat=1.0, speed=8.0, length=4.5, width=1.8)
    g = FrameCar("g", s=-40.0, lat=4.0, speed=8.0, length=4.5, width=1.8)  # far behind
    n = FrameCar("n", s=-8.0, lat=4.0, speed=8.0, length=4.5, width=1.8)  # beside it
    keep = PairCommand(8.0, 8.0, 1.0, 1.0, lat1_hold=1.2)
    conn = toy_conn(sumo_driven=("n",))
    kw: dict[str, Any] = dict(dt=0.5, target_lat=4.0, brake=12.0)

    def taper(s_next: float) -> float:
        return 0.3 * (s_next - m.s)

    out, overrides = bound_pair(conn, m, g, keep, [n], drift=taper, **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "drift", "n")]
    room = n.lo - LAT_MARGIN - m.hi  # 0.9 m of drift: 3 m along the lane
    assert out.speed1 == pytest.approx(room / 0.3 / 0.5, abs=1e-6)
    assert out.speed2 == keep.speed2 and out.lat1 == keep.lat1
    # a straight lane, or no lane drift known: the model's command
    assert bound_pair(conn, m, g, keep, [n], drift=lambda s: 0.0, **kw) == (keep, ())
    assert bound_pair(conn, m, g, keep, [n], **kw) == (keep, ())
    # a car far ahead of the merger leaves it room: no bound
    ahead = FrameCar("n", s=40.0, lat=4.0, speed=8.0, length=4.5, width=1.8)
    assert bound_pair(conn, m, g, keep, [ahead], drift=taper, **kw) == (keep, ())


def test_a_merger_the_taper_carried_past_its_hold_is_still_bounded_by_the_drift() -> None:
    """Traced (PR2, seed 22): the taper had carried the merger past its hold; the game kept
    its cell, a small step back, so neither the side guard (no step toward the target lane)
    nor the drift bound (judged by the hold alone) looked, and the lane's drift carried it
    0.98 m into the car beside. It is still on its lane: the drift bound and the lane end
    apply."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    m = FrameCar("m", s=-21.0, lat=1.4, speed=12.0, length=4.6, width=1.8)
    g = FrameCar("g", s=-60.0, lat=4.0, speed=8.0, length=4.6, width=1.8)  # far behind
    n = FrameCar("n", s=-17.5, lat=4.0, speed=9.5, length=4.6, width=1.8)  # ahead, beside
    keep = PairCommand(12.0, 8.0, 4.0 / 3.0, 4.0 / 3.0, lat1_hold=1.06)
    conn = toy_conn(sumo_driven=("n",))
    kw: dict[str, Any] = dict(dt=0.5, target_lat=4.0, brake=12.0)

    def taper(s_next: float) -> float:
        return 0.16 * (s_next - m.s)  # 0.96 m over the 6 m the step drives

    out, overrides = bound_pair(conn, m, g, keep, [n], drift=taper, **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "drift", "n")]
    assert out.speed1 < keep.speed1 and out.lat1 == keep.lat1
    # a step on toward the target lane leaves its lane: the side guard's, not the drift's
    over = PairCommand(12.0, 8.0, 8.0 / 3.0, 4.0 / 3.0, lat1_hold=1.06)
    _, moved = bound_pair(conn, m, g, over, [n], drift=taper, **kw)
    assert [o.bound for o in moved if o.role == "merger"][0] == "side"
    # near the lane's end the merger that stays on its lane stops before it
    end = FrameCar("m", s=-4.0, lat=1.4, speed=12.0, length=4.6, width=1.8)
    out_end, at_end = bound_pair(conn, end, g, keep, [], drift=taper, **kw)
    assert [o.bound for o in at_end] == ["lane_end"] and out_end.speed1 < keep.speed1


def test_a_car_changing_lanes_toward_the_pair_is_judged_where_its_move_takes_it() -> None:
    """A SUMO car in the lane beyond the target lane, 8 m ahead of the target car, moves
    toward it at 1.5 m/s: at the start of the step its footprint is clear of the target
    car's band, swept over the step (``neighbours.swept``) it is not, and the target car
    brakes for it as for a leader."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair, swept
    from bridge.sim.safety._frame_cars import LAT_MARGIN

    m = FrameCar("m", s=-40.0, lat=0.0, speed=8.0, length=4.5, width=1.8)  # far behind
    g = FrameCar("g", s=-10.0, lat=3.5, speed=8.0, length=4.5, width=1.8)
    beyond = FrameCar("n", s=2.5, lat=6.2, speed=2.0, length=4.5, width=1.8)
    assert beyond.lo > g.hi + LAT_MARGIN  # clear at the start of the step
    moving = swept(beyond, -1.5 * 0.5)
    assert (moving.lo, moving.hi) == (beyond.lo - 0.75, beyond.hi)  # only toward the pair
    assert (moving.s, moving.lat, moving.front, moving.rear) == (
        beyond.s, beyond.lat, beyond.front, beyond.rear)  # fmt: skip
    assert swept(beyond, 0.6).hi == pytest.approx(beyond.hi + 0.6)  # the other way
    cmd = PairCommand(8.0, 8.0, 0.0, 0.0)
    kw: dict[str, Any] = dict(dt=0.5, target_lat=3.5, brake=12.0)
    conn = toy_conn(sumo_driven=("n",))
    assert bound_pair(conn, m, g, cmd, [beyond], **kw) == (cmd, ())
    out, overrides = bound_pair(conn, m, g, cmd, [moving], **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("target", "follow", "n")]
    assert out.speed2 < cmd.speed2 and out.speed1 == cmd.speed1


def _run_pair(lane_drop: LaneDrop, zone: Any, merge: Any, spec: Any, merger: Any, target: Any,
              *, safety: bool) -> tuple[Any, list[dict[str, Any]]]:
    """One pair on the empty fixture road, driven by the given controllers."""
    with open_sumo(lane_drop.args(traffic=False)) as conn:
        return _cosim(conn, zone, merge, spec, merger, target, safety=safety)


def test_a_merger_follows_a_partner_that_has_left_the_game_and_stops_there(
    lane_drop: LaneDrop, zone: Any, merge: Any
) -> None:
    """The target car drives into its exit cell and brakes to a stop there; the merged
    merger behind it keeps its speed. The game no longer sees the target (an exited car is
    no obstacle), so only the layer's exited-partner rule keeps the merger off it."""
    from bridge.sim.drivers import ScriptedController

    cfg = merge.config
    acc = cfg.accelerations
    keep, brake = acc.index(0.0), acc.index(min(acc))
    exit_s = cfg.x2_min + (cfg.n_x2 - 1) * cfg.dx2
    spec = _spec(zone, merge, s1=exit_s - 9.0, v1=6.0, s2=exit_s - 1.5, v2=3.0, steps=12,
                 lat1=cfg.lane_width)  # fmt: skip
    kw = dict(merger=ConstantController(2 * keep), target=ScriptedController((keep,), brake))
    res_off, rows_off = _run_pair(lane_drop, zone, merge, spec, safety=False, **kw)
    assert res_off.interactions[0]["pair_collision"] == 1  # the case is real without the layer
    # ... and the game saw none: the target was in its exit cell from the first step on
    grid = merge.grid
    states = [int(r["state"]) for r in rows_off if r["role"] == "target"]
    assert all(grid.cells(s)[2] == cfg.n_x2 - 1 for s in states[1:])
    res, rows = _run_pair(lane_drop, zone, merge, spec, safety=True, **kw)
    (summary,) = res.interactions
    assert summary["collision"] == 0 and summary["pair_collision"] == 0
    merger = [r for r in rows if r["role"] == "merger"]
    flagged = [r for r in merger if r["safety_override"]]
    assert flagged and all(r["safety_override"] == f"exited:{spec.interaction_id}.target"
                           for r in flagged)  # fmt: skip
    assert all(r["safety_speed_cut"] > 0 for r in flagged)
    assert all(r["safety_override"] == "" for r in rows if r["role"] == "target")


def test_an_exited_partner_is_followed_and_a_partner_in_the_game_is_not() -> None:
    """Rule 6 of the layer on the toy connection: the same standing target car ahead of the
    merger is the model's business while the game sees it, an obstacle once it has left."""
    from bridge.sim.safety import FrameCar, PairCommand, bound_pair

    m = FrameCar("m", s=4.0, lat=4.0, speed=6.0, length=4.5, width=1.8)  # merged, behind
    g = FrameCar("g", s=13.5, lat=4.0, speed=0.0, length=4.5, width=1.8)
    cmd = PairCommand(6.0, 0.0, 4.0, 4.0)
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], dt=0.5, target_lat=4.0, brake=12.0)
    assert overrides == () and out == cmd
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], dt=0.5, target_lat=4.0, brake=12.0,
                                exited=(False, True))  # fmt: skip
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "exited", "g")]
    # the toy follow speed at the net gap: 5 m bumper to bumper less the minGap of 2.5 m
    assert out.speed1 == pytest.approx(13.5 - 4.5 - 4.0 - 2.5)
    assert out.speed2 == 0.0
    # the exited car itself has nothing of its partner ahead of it: its command stands
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], dt=0.5, target_lat=4.0, brake=12.0,
                                exited=(True, False))  # fmt: skip
    assert overrides == () and out == cmd


def test_the_lanes_drift_does_not_carry_a_merger_keeping_its_cell_into_its_partner() -> None:
    """The traced kind (PR2 seed 97, LF seed 117): a merger keeping its cell behind its
    partner's rear, carried sideways by its taper lane, which the game does not know."""
    from bridge.sim.safety import FrameCar, PairCommand, SumoNumbers, bound_pair
    from bridge.sim.safety._partner_rules import step_gap

    m = FrameCar("m", s=-19.9, lat=1.49, speed=12.0, length=4.5, width=1.8)
    g = FrameCar("g", s=-13.5, lat=4.0, speed=12.0, length=4.5, width=1.8)
    cmd = PairCommand(9.6, 6.0, 4.0 / 3.0, 4.0 / 3.0, lat1_hold=1.6)  # keeps its cell

    def drift(s_next: float) -> float:
        return 0.15 * (s_next - m.s)  # the taper: 0.15 m toward the target lane per m

    kw: dict[str, Any] = dict(dt=0.5, target_lat=4.0, brake=12.0)
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], drift=lambda s: 0.0, **kw)
    assert overrides == () and out == cmd  # no drift: the pair is the model's
    out, overrides = bound_pair(toy_conn(), m, g, cmd, [], drift=drift, **kw)
    assert [(o.role, o.bound, o.obstacle) for o in overrides] == [("merger", "drift", "g")]
    assert 12.0 - 12.0 * 0.5 < out.speed1 < cmd.speed1 and out.speed2 == cmd.speed2
    sumo = SumoNumbers(toy_conn(), 12.0, 0.5)
    for v, ok in ((cmd.speed1, False), (out.speed1, True)):  # the gap at the step's end (inf:
        # the drift no longer brings it into the partner's band)
        gap, _ = step_gap(sumo, m, g, v, cmd.speed2, cmd.lat1 + drift(m.s + v * 0.5))
        assert (gap >= 2.5) == ok
    # ahead of its partner the merger is not slowed (that would close the gap behind it)
    ahead = FrameCar("m", s=-10.0, lat=1.49, speed=12.0, length=4.5, width=1.8)
    behind = FrameCar("g", s=-13.5, lat=4.0, speed=12.0, length=4.5, width=1.8)
    out, overrides = bound_pair(toy_conn(), ahead, behind, cmd, [], drift=drift, **kw)
    assert all(o.bound != "drift" for o in overrides)

