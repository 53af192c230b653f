"""Live co-simulation on networks of every merge class (``tests.sumo_scenarios.merge_nets``).

Learned drivers (a ql-k hierarchy on a 36 x 4 x 36 x 3 x 3 grid from 39 m upstream of the
lane end, 3.5 m lanes) take over pairs that form in SUMO's traffic at the network's merge:
the merger on an ending lane, its partner on a target lane (SUMO's own lane ids, logged at
the first controlled step), and drive them until the merge is done.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest

from bridge.sim.drivers import LevelBelief, QlkController
from bridge.sim.engine import CoSimSettings, PairControl, step_columns
from bridge.sim.jobs import simulate
from sumo_scenarios import merge_zone
from tests.bridge.sim.conftest import RATIONALITY, WEIGHTS
from tests.sumo_scenarios.merge_nets import LANE, build

CLASSES = ("lane_drop", "on_ramp", "on_ramp_accel", "zipper", "netgenerate", "ll_taper",
           "ll_zipper")
END_REASONS = ("merged", "terminal", "left_network", "max_steps", "end_of_run")


@pytest.fixture(scope="module")
def game() -> Any:
    from qlk.games import make_game

    return make_game("merge-small", n_x1=36, n_x2=36, x1_min=-39.0, x2_min=-39.0,
                     lane_width=LANE)


@pytest.fixture(scope="module")
def solved(game: Any) -> Any:
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    return solve_hierarchy(game.game, WEIGHTS,
                           QLKSettings(levels=(0, 1, 2), rationality=RATIONALITY),
                           gradients=False)


def _factory(hierarchy: Any) -> Any:
    def factory(pid: str, spec: Any) -> PairControl:
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=1, levels="online"),
                           QlkController(hierarchy.pi[1], car=2, level=1, levels="online"),
                           beliefs, (None, None), "online")

    return factory


@pytest.mark.parametrize("name", CLASSES)
def test_live_takeover_at_every_merge_class(name: str, tmp_path: Path, game: Any,
                                            solved: Any) -> None:
    c = build(name, tmp_path / "net")
    zone = merge_zone(c.net, merge_id=c.merge_id)
    # a zipper junction spaces the cars of its two roads about 19 m apart (12 m/s, 1 s
    # headway, 4.5 m cars) before they join, more than the default 15 m pairing gap
    settings = CoSimSettings(mode="live", end_time=300.0, run_id=name, live_max_gap=25.0)
    res = simulate(c.sumo_args(seed=2), frame=zone, merge=game, factory=_factory(solved),
                   settings=settings, seed=2, out_dir=None, n_levels=3)
    assert res.n_steps == 600
    assert len(res.interactions) >= 2, name
    rows = [dict(zip(step_columns(3), r)) for r in res.step_rows]
    for d in res.interactions:
        assert d["end_reason"] in END_REASONS
        mine = [r for r in rows if r["interaction_id"] == d["interaction_id"]]
        m0 = next(r for r in mine if r["role"] == "merger")
        t0 = next(r for r in mine if r["role"] == "target")
        assert m0["lane"] in zone.ending_lanes and t0["lane"] in zone.target_lanes
        cfg = game.config  # not yet merged: below the target lane's lateral cell
        assert m0["s"] < 0.0 and m0["lat"] < zone.lane_offset - cfg.dy1 / 2
    assert any(d["end_reason"] in ("merged", "terminal") for d in res.interactions)
