"""``--gui``: the traci path with the GUI binary replaced by headless ``sumo`` (no display)."""

from __future__ import annotations

import os
import stat
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import LevelBelief, QlkController
from bridge.sim.engine import CoSimSettings, PairControl, open_sumo, paint, run_cosim
from bridge.sim.engine._gui_paint import RELEASED_COLOUR, colour_of
from bridge.sim.engine._sumo_connection import GUI_BINARY_ENV
from tests.bridge.sim.lane_drop import LaneDrop


@pytest.fixture()
def fake_gui(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A 'GUI binary' that logs its command line and runs headless sumo."""
    import sumolib

    log = tmp_path / "gui.log"
    script = tmp_path / "sumo-gui"
    script.write_text(f'#!/bin/sh\necho "$@" >> {log}\nexec {sumolib.checkBinary("sumo")} "$@"\n')
    script.chmod(script.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv(GUI_BINARY_ENV, str(script))
    return log


def _live(lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any, *, gui: bool,
          seen: list[dict[str, Any]]) -> Any:
    def factory(pid: str, spec: Any) -> PairControl:
        beliefs = (LevelBelief(hierarchy.pi[0]), LevelBelief(hierarchy.pi[1]))
        return PairControl(QlkController(hierarchy.pi[0], car=1, level=1),
                           QlkController(hierarchy.pi[1], car=2, level=2), beliefs, (1, 2))

    def on_step(engine: Any) -> None:
        before = set(getattr(engine, "_painted", set()))
        paint(engine)
        veh = engine.conn.vehicle
        driven = {c.vid for ap in engine.active.values() for c in (ap.merger, ap.target)}
        for vid in (before - driven) & set(veh.getIDList()):
            seen.append({"released": tuple(veh.getColor(vid))})
        for ap in engine.active.values():
            for role, car in (("merger", ap.merger), ("target", ap.target)):
                seen.append({"role": veh.getParameter(car.vid, "qlk.role"), "expect": role,
                             "colour": tuple(veh.getColor(car.vid)),
                             "level": veh.getParameter(car.vid, "qlk.level")})  # fmt: skip

    settings = CoSimSettings(mode="live", end_time=100.0, run_id="gui")
    with open_sumo(lane_drop.args(seed=8, both=True), connection="traci", gui=gui) as conn:
        return run_cosim(conn, zone, merge, factory=factory, settings=settings,
                         rng=np.random.default_rng(8), n_levels=3,
                         on_step=on_step if gui else None)  # fmt: skip


def test_gui_run_colours_controlled_cars_and_changes_nothing_else(
    fake_gui: Path, lane_drop: LaneDrop, zone: Any, merge: Any, hierarchy: Any
) -> None:
    seen: list[dict[str, Any]] = []
    plain = _live(lane_drop, zone, merge, hierarchy, gui=False, seen=seen)
    assert not fake_gui.exists() and not seen
    watched = _live(lane_drop, zone, merge, hierarchy, gui=True, seen=seen)
    assert "--start true --quit-on-end true" in fake_gui.read_text()  # the GUI binary ran
    assert watched.step_rows == plain.step_rows and watched.interactions == plain.interactions
    cars = [s for s in seen if "role" in s]
    assert cars and all(s["role"] == s["expect"] for s in cars)
    assert {s["level"] for s in cars if s["role"] == "target"} == {"2"}
    for s in cars:  # role colour, darker for a higher inferred level
        assert s["colour"] in {colour_of(s["role"], k) for k in (0, 1, 2)}
    assert any(s.get("released") == RELEASED_COLOUR for s in seen)


def test_gui_needs_traci() -> None:
    with pytest.raises(ValueError, match="gui: sumo-gui runs over traci"):
        with open_sumo(["-n", "x.net.xml"], connection="libsumo", gui=True):
            pass


def test_cli_simulate_and_net_run_with_gui(
    fake_gui: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from bridge.cli.main import main
    from bridge.sim.engine import read_run_json

    model = Path(__file__).resolve().parents[3] / "results/paper/stages/learn/models/qlk.json"
    out = tmp_path / "run"
    assert main(["simulate", "--model", str(model), "--mode", "live", "--duration", "40",
                 "--out", str(out), "--gui"]) == 0  # fmt: skip
    meta = read_run_json(out)
    assert meta["connection"] == "traci" and meta["job"]["gui"] is True
    assert main(["net", "run", "--gui", "--end", "5"]) == 0
    assert fake_gui.read_text().count("--quit-on-end") == 2
    assert os.environ[GUI_BINARY_ENV].endswith("sumo-gui")
