from __future__ import annotations

import pytest

from bridge.sim.engine import SumoError, open_sumo
from bridge.sim.engine._sumo_connection import check_args
from tests.bridge.sim.lane_drop import LaneDrop


def test_check_args_rejects_duplicates_and_port() -> None:
    assert check_args(["-n", "a.net.xml", "--seed", "3"]) == ["-n", "a.net.xml", "--seed", "3"]
    with pytest.raises(ValueError, match="--seed given twice"):
        check_args(["--seed", "1", "--seed", "2"])
    with pytest.raises(ValueError, match="net-file given twice"):
        check_args(["-n", "a", "--net-file", "b"])
    with pytest.raises(ValueError, match="remote-port"):
        check_args(["--remote-port", "1234"])
    with pytest.raises(TypeError, match=r"args\[1\]"):
        check_args(["--seed", 3])  # type: ignore[list-item]


def test_bad_connection_name() -> None:
    with pytest.raises(ValueError, match="connection"):
        with open_sumo([], connection="tcp"):
            pass


@pytest.mark.parametrize("kind", ["libsumo", "traci"])
def test_open_step_close(lane_drop: LaneDrop, kind: str) -> None:
    with open_sumo(lane_drop.args(), connection=kind) as conn:
        assert conn.step_length() == 0.5
        assert conn.step() == 0.5
        assert conn.step() == 1.0
        assert conn.version().startswith("SUMO")
    with pytest.raises(SumoError, match="closed"):
        conn.step()


def test_one_libsumo_simulation_per_process_and_cleanup_on_error(lane_drop: LaneDrop) -> None:
    with open_sumo(lane_drop.args()) as conn:
        with pytest.raises(SumoError, match="already open"):
            with open_sumo(lane_drop.args()):
                pass
        conn.step()
    with pytest.raises(RuntimeError, match="boom"):
        with open_sumo(lane_drop.args()):
            raise RuntimeError("boom")
    with open_sumo(lane_drop.args()) as conn:  # closed properly: a new one starts
        assert conn.time() == 0.0


def test_load_restarts_in_place(lane_drop: LaneDrop) -> None:
    with open_sumo(lane_drop.args(seed=1)) as conn:
        for _ in range(4):
            conn.step()
        conn.load(lane_drop.args(seed=2))
        assert conn.time() == 0.0


def test_failed_start_is_clear(tmp_path) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(SumoError, match="failed to start"):
        with open_sumo(["-n", str(tmp_path / "missing.net.xml")]):
            pass
    with pytest.raises(SumoError, match="failed to start"):
        with open_sumo(["-n", str(tmp_path / "missing.net.xml")], connection="traci"):
            pass
