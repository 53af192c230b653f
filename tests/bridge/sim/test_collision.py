from __future__ import annotations

import math

import pytest

from bridge.mapping import heading_from_sumo_angle
from bridge.sim.engine import Outline, colliding_pairs, outlines_overlap
from bridge.sim.engine._outlines import outline_corners, time_to_collision


def test_corners_are_behind_the_front_bumper() -> None:
    c = outline_corners(10.0, 0.0, 0.0, 4.0, 2.0)
    assert c[:, 0].max() == pytest.approx(10.0)
    assert c[:, 0].min() == pytest.approx(6.0)
    assert sorted(c[:, 1].round(9).tolist()) == [-1.0, -1.0, 1.0, 1.0]


def test_heading_conversion() -> None:
    assert heading_from_sumo_angle(90.0) == pytest.approx(0.0)  # east
    assert heading_from_sumo_angle(0.0) == pytest.approx(math.pi / 2)  # north


def test_overlap_and_separation_axis_aligned() -> None:
    a = Outline(0.0, 0.0, 0.0, 5.0, 1.8)
    assert outlines_overlap(a, Outline(3.0, 1.0, 0.0, 5.0, 1.8))
    assert not outlines_overlap(a, Outline(3.0, 2.0, 0.0, 5.0, 1.8))  # 0.2 m lateral gap
    assert not outlines_overlap(a, Outline(5.0, 0.0, 0.0, 5.0, 1.8))  # touching bumpers
    assert outlines_overlap(a, Outline(4.9, 0.0, 0.0, 5.0, 1.8))


def test_rotated_rectangles_need_the_separating_axis_test() -> None:
    a = Outline(0.0, 0.0, 0.0, 4.0, 2.0)
    # a car rotated 45 deg whose bounding box overlaps a's but whose outline does not
    # (centre (1.2, 2.2), heading -45 deg: 1.7 m from a's front-left corner)
    r = math.sqrt(0.5)
    b = Outline(1.2 + 2 * r, 2.2 - 2 * r, math.radians(-45.0), 4.0, 1.0)
    cb, ca = b.corners(), a.corners()
    assert cb[:, 0].min() < ca[:, 0].max() and cb[:, 1].min() < ca[:, 1].max()  # boxes overlap
    assert not outlines_overlap(a, b)
    b2 = Outline(0.3 + 2 * r, 1.3 - 2 * r, math.radians(-45.0), 4.0, 1.0)  # 0.42 m < 0.5 m
    assert outlines_overlap(a, b2)


def test_straddling_merger_overlaps_target_lane_car() -> None:
    # merger half-way between lanes (lat 1.75 m of a 3.5 m lane offset), target car beside
    merger = Outline(-50.0, -5.25 + 1.75, 0.0, 5.0, 1.8)
    target = Outline(-48.0, -1.75, 0.0, 5.0, 1.8)
    far = Outline(-20.0, -1.75, 0.0, 5.0, 1.8)
    assert colliding_pairs({"m": merger, "t": target, "f": far}) == [("m", "t")]


def test_outline_validation() -> None:
    with pytest.raises(ValueError, match="length"):
        Outline(0.0, 0.0, 0.0, 0.0, 1.8)
    with pytest.raises(ValueError, match="x"):
        Outline(float("nan"), 0.0, 0.0, 4.0, 1.8)


def test_time_to_collision() -> None:
    assert time_to_collision(20.0, 5.0, 5.0, 10.0, 5.0) == pytest.approx(2.0)
    assert time_to_collision(20.0, 10.0, 5.0, 5.0, 5.0) == math.inf
    assert time_to_collision(8.0, 5.0, 5.0, 10.0, 5.0) == 0.0
