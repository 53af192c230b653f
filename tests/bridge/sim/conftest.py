from __future__ import annotations

import dataclasses
import json
from pathlib import Path
from typing import Any

import pytest

from tests.bridge.sim.lane_drop import LANE_WIDTH, LaneDrop, build_lane_drop

N_CELLS = 16
WEIGHTS = (1.0, -1.0, 2.0, 1.0, -1.0, 2.0)  # progress, comfort, safety per car
RATIONALITY = 5.0


def game_config() -> dict[str, Any]:
    """A 16 x 4 x 16 x 3 x 3 merge grid (9216 states) on the fixture's 3.5 m lanes."""
    x_min = -1.5 * (N_CELLS - 2)
    return dict(n_x1=N_CELLS, n_x2=N_CELLS, x1_min=x_min, x2_min=x_min, lane_width=LANE_WIDTH)


def write_model(
    path: Path, *, crash_feature: bool, weights: Any, algorithm: str = "qlk",
    drop_key: bool = False,
) -> Path:  # fmt: skip
    """A model file of the small merge game (``drop_key``: as written before the crash key)."""
    from qlk.games.merge import small_merge_config

    cfg = dataclasses.asdict(small_merge_config(crash_feature=crash_feature))
    cfg["accelerations"] = list(cfg["accelerations"])
    if drop_key:  # a file written before the crash feature existed
        del cfg["crash_feature"], cfg["crash_weight"]
    path.write_text(json.dumps({
        "schema_version": 1, "algorithm": algorithm, "game_name": "merge-small",
        "game_config": cfg, "weights": weights, "rationality": [1.0, 1.0], "levels": [0, 1, 2],
        "smooth": {"kind": "lse", "temperature": None, "kappa": 100.0},
    }))  # fmt: skip
    return path


@pytest.fixture(scope="session")
def lane_drop(tmp_path_factory: pytest.TempPathFactory) -> LaneDrop:
    return build_lane_drop(tmp_path_factory.mktemp("lane_drop"))


@pytest.fixture(scope="session")
def merge() -> Any:
    from qlk.games import make_game

    return make_game("merge-small", **game_config())


@pytest.fixture(scope="session")
def hierarchy(merge: Any) -> Any:
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    return solve_hierarchy(
        merge.game, WEIGHTS, QLKSettings(levels=(0, 1, 2), rationality=RATIONALITY),
        gradients=False,
    )


@pytest.fixture(scope="session")
def zone(lane_drop: LaneDrop) -> Any:
    import sumo_scenarios

    return sumo_scenarios.merge_zone(lane_drop.net)
