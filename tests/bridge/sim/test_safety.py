"""The safety layer (bridge.sim.safety) in the lane-drop fixture."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from bridge.sim import ConstantController, CoSimSettings, PairControl
from bridge.sim.connection import open_sumo
from bridge.sim.cosim import run_cosim, step_columns
from bridge.sim.pairs import pair_spec
from tests.bridge.sim.lane_drop import X_END, LaneDrop
from tests.bridge.sim.safety_fixture import golden_rows, read_golden, scripted_traffic_run

BLOCKER = "blocker"


def _spec(zone: Any, merge: Any, s1: float, v1: float, s2: float, v2: float, steps: int) -> Any:
    one = np.ones(1)
    spec = pair_spec("p0", zone, s1=s1 * one, lat1=0.0 * one, v1=v1 * one, s2=s2 * one,
                     lat2=merge.config.lane_width * one, v2=v2 * one, start_time=2.0)  # fmt: skip
    return type(spec)(spec.interaction_id, spec.start_time, spec.merger, spec.target, steps)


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

        def factory(pid: str, _: Any) -> PairControl:
            return PairControl(ConstantController(merger_action), ConstantController(target_action))

        res = run_cosim(conn, zone, merge, pairs=[spec], factory=factory,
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
    merge_keep_speed = 2 * cfg.accelerations.index(0.0) + 1
    brake = cfg.accelerations.index(min(cfg.accelerations))
    kw = dict(lane="up_1", s_block=-15.0, spec=spec, merger_action=merge_keep_speed,
              target_action=brake)  # fmt: skip
    res, rows = _run_with_blocker(lane_drop, zone, merge, safety=True, **kw)
    (summary,) = res.interactions
    merger = [r for r in rows if r["role"] == "merger"]
    assert summary["collision"] == 0
    held = [r for r in merger if r["safety_override"].startswith("lane_gap")]
    assert held and all(r["safety_override"] == f"lane_gap:{BLOCKER}" for r in held)
    assert all(r["safety_lat_held"] == pytest.approx(cfg.dy1) for r in held)
    block_rear = -15.0 - 4.5
    for r in merger:  # beside the standing car, the merger stays clear of its lane band
        if r["s"] - cfg.car_length < -15.0 and r["s"] > block_rear:
            assert r["lat"] < cfg.lane_width - (1.8 + cfg.car_width) / 2
    assert summary["merge_order"] != "none"  # it merges once past the standing car
    first_move = next(r for r in merger if r["lat"] > 1.5 * cfg.dy1)
    assert first_move["s"] - cfg.car_length > -15.0  # not before its rear has passed
    res_off, _ = _run_with_blocker(lane_drop, zone, merge, safety=False, **kw)
    assert BLOCKER in res_off.interactions[0]["collided_with"]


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
