from __future__ import annotations

import contextlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.sim import DriverModel, make_factory
from bridge.sim.engine import RUN_FILES, CoSimSettings, step_columns
from bridge.sim.jobs import simulate
from tests.bridge.sim.lane_drop import LaneDrop


@pytest.fixture(scope="module")
def driver(merge: Any, hierarchy: Any) -> DriverModel:
    """A ql-k driver model on the fixture's grid (levels 0..2; training levels 1 and 2)."""
    from qlk.model import LearnedModel
    from qlk.smoothmax import SmoothMax
    from tests.bridge.sim.conftest import RATIONALITY, WEIGHTS, game_config

    post = np.array([[[0.1, 0.8, 0.1], [0.1, 0.1, 0.8]]])
    model = LearnedModel(
        algorithm="qlk", game_name="merge-small", game_config=game_config(),
        weights=(WEIGHTS[:3], WEIGHTS[3:]), rationality=(RATIONALITY,) * 2,
        levels=(0, 1, 2), smooth=SmoothMax(), posteriors=post,
    )  # fmt: skip
    return DriverModel(model, "qlk", merge, hierarchy, (0, 1, 2))


@contextlib.contextmanager
def user_sumo(kind: str, args: list[str]) -> Iterator[Any]:
    """The user's own simulation, started and closed by the user's own calls."""
    import sumolib

    if kind == "libsumo":
        import libsumo as api

        api.start(["sumo", *args])
    else:
        import traci as api

        api.start([sumolib.checkBinary("sumo"), *args], label="listener-test")
    try:
        yield api
    finally:
        api.close()


def test_explicit_steps_reproduce_the_cosim_loop(
    lane_drop: LaneDrop, zone: Any, merge: Any, driver: DriverModel
) -> None:
    """Same engine, same order (control, then SUMO's step): the same logs as ``simulate``.

    (A released car gets its own lateral dynamics back where ``simulate`` leaves the
    controlled ones; on this fixture's one-lane exit that changes no trajectory.)
    """
    from bridge import LearnedDrivers

    settings = CoSimSettings(mode="live", end_time=150.0, run_id="learned")
    ref = simulate(
        lane_drop.args(seed=8, both=True), frame=zone, merge=merge,
        factory=make_factory(driver, levels="prior", seed=8), settings=settings, seed=8,
        out_dir=None, n_levels=3,
    )  # fmt: skip
    with user_sumo("libsumo", lane_drop.args(seed=8, both=True)) as api:
        drivers = LearnedDrivers(driver, zone, api, seed=8, levels="prior")
        while api.simulation.getTime() < 150.0:
            drivers.step()
            drivers.step()  # a second call at the same time does nothing
            api.simulationStep()
        drivers.close()
    res = drivers.result
    assert res.n_steps == ref.n_steps == 300
    assert len(ref.interactions) >= 3
    assert res.step_rows == ref.step_rows
    assert res.interactions == ref.interactions
    assert [d["merger_id"] for d in ref.interactions][:2] == ["bge.0", "bge.1"]


def test_traci_step_listener_leaves_the_users_cars_and_subscriptions_alone(
    tmp_path: Path, lane_drop: LaneDrop, zone: Any, driver: DriverModel
) -> None:
    import traci
    import traci.constants as tc

    from bridge import LearnedDrivers

    logs = {}
    for kind in ("traci", "libsumo"):
        with user_sumo(kind, lane_drop.args(seed=8, both=True)) as api:
            api.simulation.subscribe([tc.VAR_DEPARTED_VEHICLES_IDS])
            drivers = LearnedDrivers(driver, zone, api, seed=3, exclude=lambda v: v == "bge.1")
            api.addStepListener(drivers)
            subscribed: set[str] = set()
            released_ok = 0
            while api.simulation.getTime() < 150.0:
                api.simulationStep()
                for vid in api.simulation.getSubscriptionResults()[tc.VAR_DEPARTED_VEHICLES_IDS]:
                    api.vehicle.subscribe(vid, [tc.VAR_SPEED])
                    subscribed.add(vid)
                present = set(api.vehicle.getIDList())
                for vid in sorted(subscribed & present):  # the user's subscription still works
                    speed = api.vehicle.getSubscriptionResults(vid)[tc.VAR_SPEED]
                    assert speed == pytest.approx(api.vehicle.getSpeed(vid), abs=1e-9)
                driven = {v for pair in drivers.controlled.values() for v in pair}
                for d in drivers.interactions:
                    for vid in (d["merger_id"], d["target_id"]):
                        if d["end_reason"] == "end_of_run" or vid not in present or vid in driven:
                            continue
                        # released: its own modes and lateral dynamics again (vType 'late'/'car')
                        assert api.vehicle.getSpeedMode(vid) == 31
                        assert api.vehicle.getLaneChangeMode(vid) == 1621
                        assert api.vehicle.getMaxSpeedLat(vid) == 1.0
                        released_ok += 1
                if "bge.1" in present:  # the user's car: taken over without the exclusion
                    assert api.vehicle.getSpeedMode("bge.1") == 31
            if kind == "libsumo":  # libsumo.close() does not clean up listeners; traci's does
                drivers.close()
        ids = {v for d in drivers.interactions for v in (d["merger_id"], d["target_id"])}
        assert "bge.0" in ids and "bge.1" not in ids  # excluded: never taken over
        assert len(drivers.interactions) >= 3 and released_ok > 0, drivers.interactions
        assert drivers.n_steps == 300  # once per SUMO step
        assert not drivers.controlled  # close() (traci.close) gave every car back
        drivers.write(tmp_path / kind)
        logs[kind] = {n: (tmp_path / kind / n).read_bytes() for n in RUN_FILES[:2]}
    assert logs["traci"] == logs["libsumo"]
    cols = step_columns(3)
    head = logs["traci"]["steps.csv"].decode().splitlines()[0]
    assert head == ",".join(cols)
    assert traci.isLibsumo() is False


@pytest.mark.parametrize(("change", "match"), [
    (("--step-length", "1.0"), r"step length: the simulation runs 1\.0 s steps.*0\.5"),
    (("--lateral-resolution", "-1"), r"lateral-resolution: .*sublane"),
])
def test_listener_refuses_a_simulation_it_cannot_drive(
    lane_drop: LaneDrop, zone: Any, driver: DriverModel, change: tuple[str, str], match: str
) -> None:
    from bridge import LearnedDrivers

    args = lane_drop.args(seed=1)
    i = args.index(change[0])
    args[i + 1] = change[1]
    with user_sumo("libsumo", args) as api:
        with pytest.raises(ValueError, match=match):
            LearnedDrivers(driver, zone, api)


def test_attach_without_a_simulation_is_a_clear_error() -> None:
    from bridge.sim.engine import SumoError, attach

    with pytest.raises(TypeError, match="expected the libsumo module"):
        attach(object())
    import traci

    with pytest.raises(SumoError, match="no simulation is running"):
        attach(traci)
