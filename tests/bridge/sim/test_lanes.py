"""Where SUMO puts a merger sideways (``bridge.sim.engine``)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from bridge.sim.engine._sublane import HOLD_MARGIN, lane_crossing, reachable_lat, sumo_lateral_move
from sumo_scenarios.merge_zone import LaneGeometry


def _lane(lid: str, lat: float, width: float, x0: float, x1: float) -> LaneGeometry:
    return LaneGeometry(lid, np.array([[x0, lat], [x1, lat]]), width)


FRAME = SimpleNamespace(  # s = x, lat = y; a_0 (0-20 m) then b_0 (20-40 m), lanes 1 beside
    project=lambda pts: pts, ending_lanes=("a_0", "b_0"), side=1,
    lanes=(_lane("a_0", 0.0, 2.36, 0.0, 20.0), _lane("a_1", 4.0, 3.65, 0.0, 20.0),
           _lane("b_0", 0.0, 4.0, 20.0, 40.0), _lane("b_1", 3.0, 2.0, 20.0, 40.0)),
)  # fmt: skip
CONN = SimpleNamespace(vehicle=SimpleNamespace(getLateralLanePosition=lambda vid: 0.13))


def test_the_crossing_is_the_lane_edge_and_the_drawn_spacing_minus_sumos() -> None:
    # on a_0, 0.13 m left of its centre: its edge 1.18 m from the centre; a_1 is drawn 4.0 m
    # from it at the front's next position, SUMO spaces them 3.005 m
    edge, jump = lane_crossing(CONN, FRAME, "m", "a_0", 0.06, 10.0)
    assert edge == pytest.approx(-0.07 + 1.18) and jump == pytest.approx(4.0 - 3.005)
    # its front passes onto b_0 in the step: b_0's edge and spacing (2.0 from centre, 0)
    edge, jump = lane_crossing(CONN, FRAME, "m", "a_0", 0.06, 21.0)
    assert edge == pytest.approx(-0.07 + 2.0) and jump == pytest.approx(0.0, abs=1e-12)
    assert lane_crossing(CONN, FRAME, "m", "a_1", 0.06, 10.0) == (np.inf, 0.0)


def test_a_target_sumo_cannot_reach_goes_to_the_nearer_reachable_offset() -> None:
    edge, jump = 1.11, 1.07  # beyond 1.11 SUMO puts the car at 2.18 or more
    assert reachable_lat(0.5, edge, jump) == 0.5
    assert reachable_lat(1.33, edge, jump) == pytest.approx(edge - HOLD_MARGIN)  # stays
    assert reachable_lat(2.0, edge, jump) == pytest.approx(edge + jump + 0.01)  # crosses
    assert reachable_lat(2.67, edge, jump) == 2.67
    assert reachable_lat(1.33, edge, 0.0) == 1.33  # lanes drawn at SUMO's spacing


def test_a_merger_that_keeps_its_cell_is_never_put_over_its_lane_line() -> None:
    """Where the taper narrows under it, the kept cell's centre can lie past the lane edge."""
    edge, jump = 1.20, 0.10  # the shipped taper 6 m before its end (a live trace)
    assert reachable_lat(1.33, edge, jump) == 1.33  # a move there crosses the line
    for j in (jump, 0.0, -0.9):  # keeping the cell: inside, whatever SUMO would add
        assert reachable_lat(1.33, edge, j, cross=False) == pytest.approx(edge - HOLD_MARGIN)
    assert reachable_lat(1.0, edge, jump, cross=False) == 1.0  # inside the edge: as asked
    assert reachable_lat(4.0, np.inf, 0.0, cross=False) == 4.0  # off the ending lanes


def test_the_command_takes_off_what_sumo_adds_when_the_merger_leaves_its_lane() -> None:
    """Commanded ``d``, SUMO lands it at ``lat + d + jump`` past the edge: the target."""
    edge, jump, lat = 1.11, 1.07, 0.06
    for target in (0.9, edge + jump + 0.01, 2.67, 4.0):
        d = sumo_lateral_move(target, lat, edge, jump)
        lands = lat + d + (jump if lat + d > edge else 0.0)
        assert lands == pytest.approx(target)
    assert sumo_lateral_move(2.67, lat, edge, 0.0) == pytest.approx(2.67 - lat)
    jump = -0.9  # drawn lanes closer than SUMO's spacing (the taper's end): every lat reachable
    for target in (0.9, 1.5, 2.67):
        assert reachable_lat(target, edge, jump) == target
        d = sumo_lateral_move(target, lat, edge, jump)
        lands = lat + d + (jump if lat + d > edge else 0.0)
        assert lands == pytest.approx(target)
