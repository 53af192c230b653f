"""The clearance around an inserted pair: background cars too close to it are removed.

A replayed pair is placed into other background traffic than it was recorded in
(:attr:`bridge.sim.runinfo.CoSimSettings.replay_clearance`); this module owns the rule for
which background cars are too close to the just-inserted pair cars.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from bridge.sim.engine._merge_pairs import CarState, MergeFrame
from bridge.sim.engine._sublane import frame_sl
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.engine._takeover import Car

__all__ = ["CLEAR_LAT_MARGIN", "CLEAR_MIN_GAP", "clear_around"]

CLEAR_MIN_GAP = 2.5  # [m] SUMO's default minGap: the standstill part of the clearance
CLEAR_LAT_MARGIN = 0.3  # [m] lateral margin of a pair car's lane band


def clear_around(
    conn: SumoConnection,
    frame: MergeFrame,
    cars: Sequence[tuple[Car, CarState]],
    exclude: set[str],
    headway: float,
) -> tuple[str, ...]:
    """Remove the background cars too close to just-inserted pair cars; return their ids.

    A background car ``B`` conflicts with a pair car ``C`` when their lateral distance in
    the merge frame is below half their widths plus :data:`CLEAR_LAT_MARGIN` and the
    bumper-to-bumper gap is below ``CLEAR_MIN_GAP + headway * v_rear`` (``v_rear`` the speed
    of the car behind).
    """
    if headway <= 0.0:
        return ()
    veh = conn.vehicle
    others = [vid for vid in sorted(veh.getIDList()) if vid not in exclude]
    if not others:
        return ()
    pos = {vid: veh.getPosition(vid) for vid in others}
    reach = 100.0  # [m] nothing farther can conflict at the grid's speeds
    near = [
        vid for vid in others
        if min(math.hypot(pos[vid][0] - st.x, pos[vid][1] - st.y) for _, st in cars) <= reach
    ]  # fmt: skip
    sl = frame_sl(frame, [(st.x, st.y) for _, st in cars] + [pos[v] for v in near])
    removed = []
    for vid, (sb, lb) in zip(near, sl[len(cars):], strict=True):
        length, width, vb = veh.getLength(vid), veh.getWidth(vid), veh.getSpeed(vid)
        for (car, st), (sc, lc) in zip(cars, sl, strict=False):
            if abs(lb - lc) >= (width + car.width) / 2 + CLEAR_LAT_MARGIN:
                continue
            gap, v_rear = (sb - length - sc, st.speed) if sb >= sc else (sc - car.length - sb, vb)
            if gap < CLEAR_MIN_GAP + headway * v_rear:
                removed.append(vid)
                break
    for vid in removed:
        veh.remove(vid)
    return tuple(removed)
