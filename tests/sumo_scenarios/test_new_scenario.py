"""From a Lanelet2 map to a scenario of its own: ``net build``, ``scenario new``, SUMO runs it.

The map is the left-hand acceleration lane of :mod:`.merge_shapes` (a merge from the left).
"""

from __future__ import annotations

import json
import subprocess
import xml.etree.ElementTree as ET
from pathlib import Path

import pytest

import sumo_scenarios
from bridge.cli.main import main as cli_main
from sumo_scenarios.demand import scenario_streams, sumo_args
from tests.sumo_scenarios import merge_shapes
from tests.sumo_scenarios.conftest import write_lanelet_map

MERGE = "e12_13_1"


@pytest.fixture
def index(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    path = tmp_path / "index.json"
    monkeypatch.setenv("QLK_SUMO_SCENARIOS", str(path))
    return path


def _new_scenario(tmp_path: Path, capsys: pytest.CaptureFixture[str], *extra: str) -> Path:
    make = merge_shapes.LANELET_SHAPES["ll_accel_left"][0]
    ways, lls = make()
    mp = write_lanelet_map(tmp_path / "left_merge.osm", ways, lls)
    assert cli_main(["net", "build", "--map", str(mp), "--out", str(tmp_path / "net")]) == 0
    out = tmp_path / "left_merge"
    assert cli_main(["scenario", "new", "--net", str(tmp_path / "net" / "left_merge.net.xml"),
                     "--out", str(out), *extra]) == 0
    assert f"merges: {MERGE}" in capsys.readouterr().out
    return out


def test_scenario_new_writes_a_folder_get_accepts(tmp_path: Path, index: Path,
                                                  capsys: pytest.CaptureFixture[str]) -> None:
    out = _new_scenario(tmp_path, capsys, "--flow-scale", "0.5", "--seed", "3")
    info = json.loads((out / "scenario.json").read_text())
    assert info["merges"] == [MERGE] and info["flow_scale"] == 0.5
    assert {st["name"]: st["rate"] for st in info["streams"]} == {"m0_end": 300.0,
                                                                  "m0_target": 400.0}
    by_path, by_name = sumo_scenarios.get(str(out)), sumo_scenarios.get("left_merge")
    assert by_path == by_name and by_name.name == "left_merge"
    assert by_name.sumocfg.is_file() and by_name.merge_zone().merge_id == MERGE
    assert by_name.merge_zone().side == -1  # the target lies to the right: a left merge
    routes, streams = scenario_streams(str(out), {"m0_end": 100.0})
    assert routes["m0_end"] == ("e11", "e12_13", "e14") and streams[0].rate == 100.0
    veh = ET.parse(by_name.routes).getroot().findall("vehicle")
    assert {v.get("type") for v in veh} == {"human"}
    assert {(v.get("route"), v.get("departLane")) for v in veh} == {("m0_end", "0"),
                                                                   ("m0_target", "0")}
    toml = (out / "experiment.toml").read_text()
    assert 'names = ["left_merge"]' in toml and f'merge = "{MERGE}"' in toml
    assert "lane_width = 3.50" in toml
    # the same seed gives the same files; a shipped name or an unknown merge is refused
    first = by_name.routes.read_bytes()
    _new_scenario(tmp_path, capsys, "--flow-scale", "0.5", "--seed", "3")
    assert by_name.routes.read_bytes() == first
    net = str(tmp_path / "net" / "left_merge.net.xml")
    assert cli_main(["scenario", "new", "--net", net, "--merge", "nope", "--out",
                     str(tmp_path / "x")]) == 1
    assert "'nope' is not a merge" in capsys.readouterr().err
    assert cli_main(["scenario", "new", "--net", net, "--out",
                     str(tmp_path / "plain_onramp")]) == 1
    with pytest.raises(ValueError, match="unknown scenario"):
        sumo_scenarios.get(str(tmp_path / "nothing"))


def test_new_scenario_drives_cars_through_the_merge(tmp_path: Path, index: Path,
                                                     capsys: pytest.CaptureFixture[str]) -> None:
    out = _new_scenario(tmp_path, capsys)
    sc = sumo_scenarios.get("left_merge")
    fcd = tmp_path / "fcd.xml"
    args = sumo_args(sc, seed=1, extra=["--end", "180", "--fcd-output", str(fcd),
                                        "--fcd-output.attributes", "lane", "--no-warnings",
                                        "true"])
    subprocess.run(args, check=True, capture_output=True, cwd=out)
    lanes: dict[str, list[str]] = {}
    for step in ET.parse(fcd).getroot():
        for v in step:
            seen = lanes.setdefault(v.get("id", ""), [])
            if not seen or seen[-1] != v.get("lane"):
                seen.append(v.get("lane", ""))
    merged = [v for v, seq in lanes.items() if v.startswith("m0_end.") and MERGE in seq
              and any(lane.startswith("e14_") for lane in seq)]
    through = [v for v, seq in lanes.items() if v.startswith("m0_target.")
               and any(lane.startswith("e14_") for lane in seq)]
    assert len(merged) >= 10 and len(through) >= 10, (len(merged), len(through))


@pytest.mark.slow
def test_run_learns_drivers_in_the_new_scenario(tmp_path: Path, index: Path,
                                                capsys: pytest.CaptureFixture[str]) -> None:
    """``run`` on the written experiment, made tiny: recording, extraction, learning, replays
    in the scenario's traffic and Table I (about 45 s on 2 cores)."""
    out = _new_scenario(tmp_path, capsys)
    text = (out / "experiment.toml").read_text()
    for old, new in (("record_duration = 900", "record_duration = 300"),
                     ("n_train = 30", "n_train = 4"), ("n_test = 15", "n_test = 2"),
                     ("max_iter = 20", "max_iter = 3"), ("restarts = 3", "restarts = 1"),
                     ("seeds = [0, 1, 2]", "seeds = [0]")):
        assert old in text
        text = text.replace(old, new)
    tiny = out / "tiny.toml"
    tiny.write_text(text)
    assert cli_main(["run", str(tiny)]) == 0
    assert "Ours (ql-k)" in capsys.readouterr().out
    table = (out / "results" / "table1.csv").read_text()
    assert "ql-k" in table or "qlk" in table
    rec = json.loads(next((out / "results").rglob("recording.json")).read_text())
    assert rec["scenario"] == "left_merge" and rec["merge"] == MERGE
