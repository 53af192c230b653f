"""Test fixture of the safety layer: scripted pairs in lane-drop traffic, and its golden file.

:func:`scripted_traffic_run` replays three pairs with fixed (scripted) action sequences into
background traffic on both lanes of the lane-drop road: the cars accelerate toward slower
background cars and the mergers move over next to target-lane traffic, so that the safety
layer has something to override. The actions do not depend on the observed state, so the
trajectories depend only on the bridge's command path and on SUMO.

``safety_off_golden.csv`` holds the trajectories this run produced *before* the safety layer
existed (commit 670f7db, the pure-model command path). Regenerate it (from a checkout of
the code without the layer) only when the pure-model command path changes on
purpose::

    PYTHONPATH=. .venv/bin/python -m tests.bridge.sim.safety_fixture
"""

from __future__ import annotations

import csv
import io
from pathlib import Path
from typing import Any

import numpy as np

GOLDEN = Path(__file__).with_name("safety_off_golden.csv")
GOLDEN_COLUMNS = ("interaction_id", "time", "vehicle_id", "role", "x", "y", "speed", "lane",
                  "state", "action", "collision")  # fmt: skip
# merger a1 = lon * 2 + lat (lon: 0 = -6, 1 = 0, 2 = +6 m/s^2); target a2 = lon
MERGER_SCRIPT = (2, 2, 2, 2, 3, 3, 3, 4, 2, 2, 2, 2, 2, 2)
TARGET_SCRIPT = (2, 2, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1)


def scripted_traffic_run(lane_drop: Any, zone: Any, merge: Any, **settings: Any) -> Any:
    """Run the scripted pairs; ``settings`` go to :class:`bridge.sim.CoSimSettings`."""
    from bridge.sim.drivers import ScriptedController
    from bridge.sim.engine import CoSimSettings, PairControl
    from bridge.sim.engine._merge_pairs import pair_spec
    from bridge.sim.jobs import simulate

    specs = []
    for j, (s1, s2) in enumerate([(-21.0, -18.0), (-19.5, -21.0), (-18.0, -19.5)]):
        state, _ = merge.grid.encode(s1, 0.0, s2, 3.0, 3.0)
        x1, lat1, x2, v1, v2 = merge.grid.decode(np.array([int(state)]))
        lat2 = np.full(x2.shape, merge.config.lane_width)
        spec = pair_spec(f"g{j}", zone, s1=x1, lat1=lat1, v1=v1, s2=x2, lat2=lat2, v2=v2,
                         start_time=12.0 + 9.0 * j)  # fmt: skip
        specs.append(type(spec)(spec.interaction_id, spec.start_time, spec.merger, spec.target,
                                len(MERGER_SCRIPT) + 6))  # fmt: skip

    def factory(pid: str, spec: Any) -> PairControl:
        return PairControl(ScriptedController(MERGER_SCRIPT, 2),
                           ScriptedController(TARGET_SCRIPT, 1))  # fmt: skip

    return simulate(lane_drop.args(seed=7, both=True), frame=zone, merge=merge, factory=factory,
                    settings=CoSimSettings(replay_clearance=0.0, **settings), seed=7,
                    out_dir=None, pairs=specs)  # fmt: skip


def toy_conn(
    leaders: dict[str, tuple[str, float]] | None = None,
    sumo_driven: tuple[str, ...] = (),
    krauss: bool = False,
) -> Any:
    """A connection with SUMO's vType numbers and a toy car following, for layer unit tests.

    ``leaders``: what ``getLeader`` answers per car (default none); ``sumo_driven``: the
    cars SUMO drives (speed mode 31; every other car is under the bridge's control).
    ``getFollowSpeed`` is ``min(v + 1.3, gap)``, or with ``krauss`` Krauss' safe speed
    ``-b + sqrt(b**2 + v_leader**2 + 2 b gap)`` (``b`` = 4.5 m/s^2, reaction time 1 s),
    which slows for a slower leader.
    """
    import math
    from types import SimpleNamespace

    leaders = leaders or {}

    def min_gap(vid: str) -> float:
        if not vid:
            raise KeyError("Vehicle '' is not known.")  # as libsumo's TraCIException
        return 2.5

    def follow(vid: str, v: float, gap: float, vl: float, bl: float, lid: str = "") -> float:
        if not krauss:
            return min(v + 1.3, gap)
        b = 4.5
        return max(-b + math.sqrt(b * b + vl * vl + 2.0 * b * max(gap, 0.0)), 0.0)

    veh = SimpleNamespace(
        getLeader=lambda vid, dist: leaders.get(vid), getMinGap=min_gap,
        getEmergencyDecel=lambda vid: 9.0, getDecel=lambda vid: 4.5,
        getApparentDecel=lambda vid: 4.5, getAccel=lambda vid: 2.6,
        getSpeedMode=lambda vid: 31 if vid in sumo_driven else 32,
        getFollowSpeed=follow,
    )  # fmt: skip
    return SimpleNamespace(vehicle=veh)


def golden_rows(result: Any) -> list[tuple[str, ...]]:
    """The run's steps as text rows of :data:`GOLDEN_COLUMNS` (floats in ``repr``)."""
    from bridge.sim.engine import step_columns

    cols = step_columns(result.n_levels)
    idx = [cols.index(c) for c in GOLDEN_COLUMNS]
    return [tuple(repr(r[i]) if isinstance(r[i], float) else str(r[i]) for i in idx)
            for r in result.step_rows]  # fmt: skip


def read_golden() -> list[tuple[str, ...]]:
    """The rows of ``safety_off_golden.csv`` (header dropped)."""
    with GOLDEN.open(newline="") as fh:
        rows = [tuple(r) for r in csv.reader(fh)]
    assert rows[0] == GOLDEN_COLUMNS
    return rows[1:]


def _write_golden() -> None:  # pragma: no cover - maintenance entry point
    import tempfile

    import sumo_scenarios
    from qlk.games import make_game
    from tests.bridge.sim.conftest import game_config
    from tests.bridge.sim.lane_drop import build_lane_drop

    lane_drop = build_lane_drop(Path(tempfile.mkdtemp()))
    zone = sumo_scenarios.merge_zone(lane_drop.net)
    merge = make_game("merge-small", **game_config())
    try:
        result = scripted_traffic_run(lane_drop, zone, merge, safety=False)
    except TypeError:  # before the safety layer existed
        result = scripted_traffic_run(lane_drop, zone, merge)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(GOLDEN_COLUMNS)
    w.writerows(golden_rows(result))
    GOLDEN.write_text(buf.getvalue())
    print(f"{GOLDEN}: {len(result.step_rows)} rows, {len(result.interactions)} interactions")


if __name__ == "__main__":  # pragma: no cover
    _write_golden()
