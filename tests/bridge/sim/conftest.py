from __future__ import annotations

import pytest

from tests.bridge.sim.lane_drop import LaneDrop, build_lane_drop


@pytest.fixture(scope="session")
def lane_drop(tmp_path_factory: pytest.TempPathFactory) -> LaneDrop:
    return build_lane_drop(tmp_path_factory.mktemp("lane_drop"))
