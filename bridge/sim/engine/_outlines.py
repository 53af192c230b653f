"""Collision check from car outlines (oriented rectangles), independent of SUMO.

SUMO's own check misses a car that straddles two lanes while it is still on its old
lane (see DEVELOPERS.md), so the bridge checks the pair and their neighbours itself.

A car's outline is the rectangle of its ``length`` [m] and ``width`` [m] behind its
*front-bumper centre* ``(x, y)`` [m] (what SUMO's ``getPosition`` returns), oriented by
its ``heading`` [rad] (mathematical convention: 0 = +x, counter-clockwise positive).
SUMO's ``getAngle`` is in navigation degrees (0 = north, clockwise):
:func:`bridge.mapping.heading_from_sumo_angle` converts.

Overlap is decided by the separating-axis theorem on the two rectangles' four edge
normals; touching edges (zero-area contact) do not count as a collision.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "Outline",
    "outline_corners",
    "outlines_overlap",
    "colliding_pairs",
    "time_to_collision",
]


@dataclass(frozen=True)
class Outline:
    """One car's footprint."""

    x: float
    """Front-bumper centre x [m]."""
    y: float
    """Front-bumper centre y [m]."""
    heading: float
    """Heading [rad], 0 = +x, counter-clockwise positive."""
    length: float
    """Length [m] > 0."""
    width: float
    """Width [m] > 0."""

    def __post_init__(self) -> None:
        for name in ("x", "y", "heading", "length", "width"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"Outline.{name}: expected a finite number, got {v!r}")
        if self.length <= 0:
            raise ValueError(f"Outline.length: expected > 0, got {self.length}")
        if self.width <= 0:
            raise ValueError(f"Outline.width: expected > 0, got {self.width}")

    def corners(self) -> np.ndarray:
        """Corners ``[4, 2]`` (x, y) [m], counter-clockwise from the front-right corner."""
        return outline_corners(self.x, self.y, self.heading, self.length, self.width)


def outline_corners(
    x: float, y: float, heading: float, length: float, width: float
) -> np.ndarray:
    """Corners ``[4, 2]`` of a car whose front-bumper centre is ``(x, y)``.

    Order: front-right, front-left, rear-left, rear-right (counter-clockwise).
    """
    c, s = math.cos(heading), math.sin(heading)
    fx, fy = c, s  # forward unit vector
    lx, ly = -s, c  # left unit vector
    hw = width / 2.0
    return np.array(
        [
            [x - lx * hw, y - ly * hw],
            [x + lx * hw, y + ly * hw],
            [x - fx * length + lx * hw, y - fy * length + ly * hw],
            [x - fx * length - lx * hw, y - fy * length - ly * hw],
        ]
    )


def outlines_overlap(a: Outline, b: Outline, *, tol: float = 1e-9) -> bool:
    """True if the two outlines overlap with positive area (separating-axis theorem).

    The candidate axes are the two edge directions of each rectangle; on each, a
    rectangle projects to ``centre . u +- (L/2 |f . u| + W/2 |l . u|)`` (``f`` forward,
    ``l`` left unit vectors).

    Args:
        a: first car.
        b: second car.
        tol: overlap depth [m] below which touching is not a collision.
    """
    fa = (math.cos(a.heading), math.sin(a.heading))
    fb = (math.cos(b.heading), math.sin(b.heading))
    la, lb = (-fa[1], fa[0]), (-fb[1], fb[0])
    ca = (a.x - fa[0] * a.length / 2, a.y - fa[1] * a.length / 2)
    cb = (b.x - fb[0] * b.length / 2, b.y - fb[1] * b.length / 2)
    dx, dy = cb[0] - ca[0], cb[1] - ca[1]
    for u in (fa, la, fb, lb):
        ra = a.length / 2 * abs(fa[0] * u[0] + fa[1] * u[1]) + a.width / 2 * abs(
            la[0] * u[0] + la[1] * u[1]
        )
        rb = b.length / 2 * abs(fb[0] * u[0] + fb[1] * u[1]) + b.width / 2 * abs(
            lb[0] * u[0] + lb[1] * u[1]
        )
        if ra + rb - abs(dx * u[0] + dy * u[1]) <= tol:
            return False
    return True


def colliding_pairs(outlines: dict[str, Outline]) -> list[tuple[str, str]]:
    """All pairs of ids (sorted, each pair sorted) whose outlines overlap.

    A bounding-circle test skips pairs that are obviously apart.
    """
    ids = sorted(outlines)
    out: list[tuple[str, str]] = []
    for j, ia in enumerate(ids):
        a = outlines[ia]
        for ib in ids[j + 1 :]:
            b = outlines[ib]
            reach = math.hypot(a.length, a.width / 2) + math.hypot(b.length, b.width / 2)
            if math.hypot(a.x - b.x, a.y - b.y) > reach:
                continue
            if outlines_overlap(a, b):
                out.append((ia, ib))
    return out


def time_to_collision(
    s_lead: float, v_lead: float, s_follow: float, v_follow: float, length_lead: float
) -> float:
    """Constant-speed time to collision [s] along the carriageway (inf if not closing).

    ``s_*`` are front-bumper positions [m] along the carriageway and ``v_*`` speeds [m/s];
    the bumper-to-bumper gap is ``s_lead - length_lead - s_follow``. A gap <= 0 gives 0.
    """
    gap = s_lead - length_lead - s_follow
    if gap <= 0:
        return 0.0
    closing = v_follow - v_lead
    if closing <= 0:
        return math.inf
    return gap / closing
