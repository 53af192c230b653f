"""SUMO's SSM device: its options, the parser on real runs, and our TTC checked against it."""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Any

import pytest

from bridge.sim.drivers import LevelBelief, QlkController
from bridge.sim.engine import (
    PAIR_COLUMNS,
    SSM_COLUMNS,
    CarState,
    CoSimSettings,
    PairControl,
    merge_pet,
    open_sumo,
    read_ssm_log,
    ssm_args,
)
from bridge.sim.engine._merge_pairs import insert_car
from bridge.sim.engine._outlines import time_to_collision
from bridge.sim.jobs import simulate
from tests.bridge.sim.lane_drop import CAR_LENGTH, LaneDrop, StraightFrame


def _follow(lane_drop: LaneDrop, xml: Path) -> list[float]:
    """A car at 14 m/s closing on one at 8 m/s on the target lane for 6 s, then at 8 m/s.

    Returns:
        Our TTC at each step.
    """
    ours = []
    with open_sumo([*lane_drop.args(traffic=False), *ssm_args(xml)]) as conn:
        insert_car(conn, "lead", CarState(-150.0, -1.75, 8.0), type_id="qlk")
        insert_car(conn, "follow", CarState(-200.0, -1.75, 14.0), type_id="qlk")
        for k in range(24):
            if k == 12:
                conn.vehicle.setSpeed("follow", 8.0)
            conn.step()
            v = conn.vehicle
            (xl, _), (xf, _) = v.getPosition("lead"), v.getPosition("follow")
            ours.append(time_to_collision(xl, v.getSpeed("lead"), xf, v.getSpeed("follow"),
                                          CAR_LENGTH))  # fmt: skip
    return ours


def test_device_ttc_of_a_simple_following_equals_ours(lane_drop: LaneDrop, tmp_path: Path) -> None:
    """The device's minimum TTC of two cars on one lane is our constant-speed TTC's minimum.

    Both are the gap from the leader's rear to the follower's front over the closing speed;
    the device writes two decimals.
    """
    xml = tmp_path / "ssm.xml"
    ours = _follow(lane_drop, xml)
    conflicts = read_ssm_log(xml, StraightFrame())
    assert len(conflicts) == 1  # written once per ego, kept once
    c = conflicts[0]
    assert (c["ego"], c["foe"]) == ("follow", "lead")  # the follower, where the device says
    assert c["ttc_type"] == "2" and c["pet"] is None  # a following conflict has no PET
    assert min(ours) == pytest.approx((45.5 - 6 * 6.0) / 6.0)  # 9.5 m at 6 m/s after 6 s
    assert c["ttc_min"] == pytest.approx(min(ours), abs=0.006)
    # the device labels a state with the time its SUMO step began (ours: when it ended)
    assert c["ttc_time"] == pytest.approx(0.5 * ours.index(min(ours)))
    assert c["ttc_lat"] == pytest.approx(3.5)  # on the target lane's centre
    assert c["drac_max"] == pytest.approx(6.0**2 / (2 * 9.5), abs=0.006)  # v^2 / (2 gap)


def test_device_log_is_removed_and_ssm_tables_written_by_a_live_run(
    tmp_path: Path, lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    """A live run on the lane-drop fixture writes ssm.csv and ssm_pairs.csv from the device."""

    def factory(pid: str, spec: Any) -> PairControl:
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=1, levels="online"),
                           QlkController(hierarchy.pi[1], car=2, level=1, levels="online"),
                           beliefs, (None, None), "online")  # fmt: skip

    settings = CoSimSettings(mode="live", end_time=150.0, run_id="live")
    out = tmp_path / "run"
    res = simulate(lane_drop.args(seed=8, both=True), frame=zone, merge=merge, factory=factory,
                   settings=settings, seed=8, out_dir=out, n_levels=3, ssm=True)  # fmt: skip
    names = sorted(p.name for p in out.iterdir())
    assert names == sorted(["steps.csv", "interactions.csv", "ssm.csv", "ssm_pairs.csv",
                            "run.json"])  # the device's XML is gone
    with (out / "ssm.csv").open(newline="") as fh:
        conflicts = list(csv.DictReader(fh))
    with (out / "ssm_pairs.csv").open(newline="") as fh:
        pairs = list(csv.DictReader(fh))
    assert conflicts and list(conflicts[0]) == list(SSM_COLUMNS)
    assert list(pairs[0]) == list(PAIR_COLUMNS)
    assert [p["interaction_id"] for p in pairs] == [d["interaction_id"] for d in res.interactions]
    cars = {d[k] for d in res.interactions for k in ("merger_id", "target_id")}
    spans: dict[frozenset[str], list[tuple[float, float]]] = {}
    for c in conflicts:
        assert c["pair_car"] == str(int(c["ego"] in cars or c["foe"] in cars))
        spans.setdefault(frozenset((c["ego"], c["foe"])), []).append(
            (float(c["begin"]), float(c["end"])))
    for s in spans.values():  # one row per conflict, not one per ego: no two overlap
        assert all(a[1] < b[0] for a, b in zip(sorted(s), sorted(s)[1:], strict=False))
    for p in pairs:
        mine = [float(c["ttc_min"]) for c in conflicts
                if {c["ego"], c["foe"]} & {p["merger_id"], p["target_id"]} and c["ttc_min"]
                and float(p["start_time"]) <= float(c["ttc_time"]) + 0.5 <= float(p["end_time"])]
        assert float(p["ttc_min"]) == min(mine, default=math.inf)
    assert any(p["merge_pet"] for p in pairs)  # the mergers crossed the lane line


def test_merge_pet_of_a_merger_ahead_and_behind() -> None:
    """PET at the merge point: the first car's rear leaves it, the second's front reaches it."""
    merger = [(0.0, -20.0, 0.0, 10.0), (1.0, -10.0, 2.0, 10.0), (2.0, 0.0, 3.5, 10.0)]
    # the merger crosses lat 1.75 at t = 0.875, s = -11.25; its rear (5 m) leaves at 1.375
    behind = [(0.0, -40.0, 3.5, 10.0), (1.0, -30.0, 3.5, 10.0), (2.0, -20.0, 3.5, 10.0)]
    pet, s = merge_pet(merger, behind, lane_width=3.5, merger_length=5.0,
                       target_length=5.0) or (None, None)  # fmt: skip
    assert s == pytest.approx(-11.25)
    assert pet == pytest.approx(2.875 - 1.375)  # target's front at -11.25 after 2 s + 0.875
    ahead = [(0.0, 0.0, 3.5, 10.0), (1.0, 10.0, 3.5, 10.0), (2.0, 20.0, 3.5, 10.0)]
    pet, _ = merge_pet(merger, ahead, lane_width=3.5, merger_length=5.0,
                       target_length=5.0) or (None, None)  # fmt: skip
    # the target's rear passed -11.25 at t = -0.625 (before its first row, at 10 m/s)
    assert pet == pytest.approx(0.875 + 0.625)
    stays = [(t, s, 0.0, v) for t, s, _, v in merger]
    assert merge_pet(stays, ahead, lane_width=3.5, merger_length=5.0, target_length=5.0) is None
