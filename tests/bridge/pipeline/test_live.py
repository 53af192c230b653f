"""The live experiment (bridge.pipeline.live): its TOML, its row, one short run."""

from __future__ import annotations

import csv
from pathlib import Path

import pytest

from bridge.pipeline.live import (
    LIVE_COLUMNS,
    LiveConfig,
    emergency_braking_events,
    has_live_section,
    live_row,
    run_live,
)

REPO = Path(__file__).resolve().parents[3]
MODELS = REPO / "results" / "paper" / "stages" / "learn" / "models"


def test_the_shipped_live_toml_parses_to_the_issue_s_experiment() -> None:
    import tomllib

    path = REPO / "experiments" / "live.toml"
    assert has_live_section(path)
    cfg = LiveConfig.from_toml(tomllib.loads(path.read_text()), str(path))
    assert cfg.algorithms == ("qlk", "pr2", "lf", "sumo")
    assert cfg.seeds == (0, 1, 2, 3, 4) and cfg.duration == 600.0 and cfg.safety == "on"
    assert cfg.levels == "belief"  # ours in traffic: the answer to the whole posterior
    assert cfg.level_switch == 0.24  # of a level that may change between steps
    assert not has_live_section(REPO / "experiments" / "paper.toml")


@pytest.mark.parametrize(("live", "match"), [
    ({"algorithms": ["qlk", "human"]}, "experiment.live.algorithms"),
    ({"duration": -1}, "experiment.live.duration"),
    ({"safety": "maybe"}, "experiment.live.safety"),
    ({"seeds": [-1]}, "experiment.live.seeds"),
    ({"speed": 3}, "unknown key 'speed'"),
    ({"level_switch": 1.0}, "experiment.live.level_switch"),
    ({"level_switch": "high"}, "experiment.live.level_switch"),
])
def test_bad_live_keys_are_named(live: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        LiveConfig.from_toml({"experiment": {"live": live}}, "x.toml")


def test_live_row_from_summaries_and_sumo_output(tmp_path: Path) -> None:
    stats = tmp_path / "s.xml"
    stats.write_text('<statistics><safety collisions="0" emergencyStops="0" '
                     'emergencyBraking="3"/></statistics>')
    warnings = tmp_path / "w.txt"
    warnings.write_text(  # SUMO 1.28's lines; the collision warning is not a braking
        "Warning: Vehicle 'm1' performs emergency braking on lane 'e_0' with decel=12.22, "
        "wished=4.50, severity=1.71, time=5.00.\n"
        "Warning: Vehicle 'a' performs emergency braking on lane 'e_1' with decel=9.10, "
        "wished=4.50, severity=1.02, time=7.50.\n"
        "Warning: Vehicle 'a'; collision with vehicle 'b', lane='e_1', gap=-0.1, time=8.00.\n"
        "Warning: Vehicle 'x.1' performs emergency braking on lane 'e_1' with decel=9.00, "
        "wished=4.50, severity=1.00, time=9.50.\n")
    trips = tmp_path / "t.xml"
    trips.write_text('<tripinfos><tripinfo id="a" duration="10" routeLength="100"/>'
                     '<tripinfo id="m1" duration="10" routeLength="50"/>'
                     '<tripinfo id="b" duration="20" routeLength="100"/></tripinfos>')
    inter = [{"merger_id": "m1", "target_id": "t1", "pair_collision": 1,
              "collided_with": "a;b", "safety_overrides": 3, "commanded_car_steps": 12},
             {"merger_id": "m2", "target_id": "t2", "pair_collision": 0,
              "collided_with": "", "safety_overrides": 0, "commanded_car_steps": 8}]
    routes = tmp_path / "r.xml"
    routes.write_text(
        '<routes><vehicle id="a"><route edges="up x down" exitTimes="5 9 12"/></vehicle>'
        '<vehicle id="b"><route edges="up x down" exitTimes="50 61"/></vehicle>'  # left x late
        '<vehicle id="c"><route edges="up x" exitTimes="30"/></vehicle>'  # still on x
        '<vehicle id="d"><route edges="w1 w2" exitTimes="1 2"/></vehicle>'  # other road
        '<vehicle id="e"><route edges="up x down" exitTimes="20 40"/></vehicle></routes>')
    row = live_row("qlk", 4, inter, stats, trips, 60.0, vehroutes=routes, exit_edge="x",
                   warnings=warnings)  # fmt: skip
    assert list(row) == list(LIVE_COLUMNS)
    assert row["interactions"] == 2 and row["pair_collisions"] == 1
    assert row["background_collisions"] == 2
    assert row["override_share"] == pytest.approx(3 / 20)
    assert row["background_mean_speed"] == pytest.approx((10.0 + 5.0) / 2)  # m1 excluded
    assert row["throughput"] == pytest.approx(2 / 60 * 3600)  # a and e left x within 60 s
    assert row["emergency_braking"] == 3
    assert row["background_emergency_braking"] == 2  # a and x.1; m1 was a pair car
    assert emergency_braking_events(warnings) == [("m1", 5.0), ("a", 7.5), ("x.1", 9.5)]
    warnings.write_text(warnings.read_text().replace("performs emergency braking", "brakes"))
    with pytest.raises(ValueError, match="0 emergency braking warnings, but .*s.xml counts 3"):
        live_row("qlk", 4, inter, stats, trips, 60.0, vehroutes=routes, exit_edge="x",
                 warnings=warnings)  # fmt: skip


def test_a_short_live_run_of_the_sumo_baseline(tmp_path: Path) -> None:
    toml = tmp_path / "live.toml"
    toml.write_text(f'[experiment]\nname = "t"\noutput = "{tmp_path / "out"}"\n'
                    f'[experiment.live]\nmodels = "{MODELS}"\nalgorithms = ["sumo"]\n'
                    f'seeds = [0]\nduration = 30.0\nworkers = 1\n')
    out = run_live(toml, progress=False)
    with (out / "live.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    assert [r["algorithm"] for r in rows] == ["sumo"]
    assert float(rows[0]["throughput"]) > 0 and float(rows[0]["override_share"]) == 0.0
    # SUMO's warnings and its statistics agree (live_row checks it); seed 0 brakes at 6.5 s
    assert int(rows[0]["background_emergency_braking"]) == int(rows[0]["emergency_braking"]) >= 1
    with (out / "summary.csv").open() as fh:
        (summary,) = list(csv.DictReader(fh))
    assert summary["algorithm"] == "sumo" and summary["runs"] == "1"
    assert summary["interactions"] == rows[0]["interactions"] and summary["pair_excess_p"] == ""
    (run,) = (out / "runs").iterdir()
    marker = run / "interactions.csv"
    marker.write_text("stale\n")  # a finished run is kept ...
    run_live(toml, progress=False)
    assert marker.read_text() == "stale\n"
    run_live(toml, progress=False, force=True)  # ... unless forced (after a code change)
    assert marker.read_text().startswith("run_id,")
