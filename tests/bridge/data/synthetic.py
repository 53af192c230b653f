"""A straight synthetic merge road and hand-made track files for the extraction tests.

Road: driving +x; the ending lane's centre line is ``y = 940`` (width 4.0 m) up to its
end at ``x = 1100``; the target lane's centre line is ``y = 944`` (width 3.5 m), left of it.
Merge frame: ``s = x - 1100``, ``lat = y - 940``.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from bridge.data.tracks import RAW_COLUMNS
from sumo_scenarios.merge_zone import LaneGeometry, MergeZone

LENGTH, WIDTH = 4.6, 1.8  # [m]
X_END, Y_END, Y_TARGET = 1100.0, 940.0, 944.0


def straight_zone() -> MergeZone:
    ref = np.array([[900.0, Y_TARGET], [1200.0, Y_TARGET]])
    return MergeZone(
        ending_lanes=("e_0",),
        target_lanes=("e_1",),
        lane_end=(X_END, Y_END),
        lane_offset=Y_TARGET - Y_END,
        reference=ref,
        s0=X_END - 900.0,
        lanes=(
            LaneGeometry("e_0", np.array([[900.0, Y_END], [X_END, Y_END]]), 4.0),
            LaneGeometry("e_1", ref.copy(), 3.5),
        ),
        s_range=(-200.0, 100.0),
        ending_start_s=-200.0,
    )


def track_rows(
    track_id: int | str,
    s_front: Callable[[np.ndarray], np.ndarray],
    lat: Callable[[np.ndarray], np.ndarray],
    *,
    frames: range = range(0, 81),
    agent_type: str = "car",
) -> list[str]:
    """10 Hz rows of a car whose front bumper is at ``s_front(t)`` and centre at ``lat(t)``."""
    f = np.asarray(list(frames))
    t = f * 0.1
    sf = s_front(t)
    la = lat(t)
    x = X_END + sf - LENGTH / 2.0
    y = Y_END + la
    vx = np.gradient(x, 0.1) if len(x) > 1 else np.zeros_like(x)
    vy = np.gradient(y, 0.1) if len(y) > 1 else np.zeros_like(y)
    psi = np.arctan2(vy, np.maximum(vx, 1e-9))
    return [
        f"{track_id},{fi},{100 * fi},{agent_type},{xi:.3f},{yi:.3f},{vxi:.3f},{vyi:.3f},"
        f"{pi:.3f},{LENGTH},{WIDTH}"
        for fi, xi, yi, vxi, vyi, pi in zip(f, x, y, vx, vy, psi)
    ]


def lat_ramp(
    t0: float, t1: float, total: float = Y_TARGET - Y_END
) -> Callable[[np.ndarray], np.ndarray]:
    """Lateral offset 0 before ``t0``, ``total`` after ``t1``, linear in between."""
    return lambda t: total * np.clip((t - t0) / (t1 - t0), 0.0, 1.0)


def const(value: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda t: np.full_like(t, value, dtype=float)


def uniform(s0: float, v: float) -> Callable[[np.ndarray], np.ndarray]:
    return lambda t: s0 + v * t


def write(path: Path, rows: list[str]) -> Path:
    path.write_text("\n".join([",".join(RAW_COLUMNS), *rows]) + "\n")
    return path


def merge_ahead_rows() -> list[str]:
    """Car 1 merges (lat 0 -> 4 m between 3 and 5 s) 20 m in front of car 2; plus distractors."""
    lat_t = Y_TARGET - Y_END
    rows = []
    rows += track_rows(1, uniform(-50.0, 9.0), lat_ramp(3.0, 5.0))  # merger
    rows += track_rows(2, uniform(-58.0, 6.0), const(lat_t))  # target-lane car behind
    rows += track_rows(3, uniform(40.0, 9.0), const(lat_t))  # far ahead: beyond max_gap
    rows += track_rows(4, uniform(-200.0, 9.0), const(0.0))  # ending lane, never merges
    # a pedestrian next to the merger at the merge, in the target lane: never a partner
    rows += track_rows(
        "P1", lambda t: -13.0 + 0.5 * t, const(lat_t), agent_type="pedestrian/bicycle"
    )
    return rows


def merge_behind_rows() -> list[str]:
    """Car 11 merges behind car 12 (12 is ahead and as fast)."""
    lat_t = Y_TARGET - Y_END
    rows = []
    rows += track_rows(11, uniform(-50.0, 8.0), lat_ramp(3.0, 5.0))
    rows += track_rows(12, uniform(-38.0, 8.0), const(lat_t))
    return rows
