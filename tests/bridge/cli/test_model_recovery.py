from __future__ import annotations

import csv
import json
from pathlib import Path
from typing import Any

import pytest

from bridge.cli.main import main

SMALL = {"n_x1": 8, "n_x2": 8, "n_v1": 3, "n_v2": 3, "x1_min": -9.0, "x2_min": -9.0,
         "v_max": 6.0, "accelerations": [-6.0, 0.0, 6.0], "gamma": 0.8, "name": "merge"}


@pytest.fixture(scope="module")
def synth(tmp_path_factory: pytest.TempPathFactory) -> tuple[Any, Path]:
    """Synthetic merge demonstrations with known weights and levels (qlk.synth)."""
    from qlk.synth import SynthConfig, run_synth
    from qlk.synth_report import write_report

    res = run_synth(SynthConfig(game="merge", game_config=dict(SMALL), n_interactions=12,
                                n_trials=1, max_iter=0, algorithms=("qlk",), restarts=1,
                                backend="reference", seed=2))  # fmt: skip
    out = tmp_path_factory.mktemp("synth")
    write_report(res, out)
    return res, out / "demos"


def _truth(tmp: Path, res: Any, demos: Path) -> Path:
    w = ";".join(",".join(repr(x) for x in wi) for wi in res.config.true_weights)
    path = tmp / "truth.json"
    assert main(["model", "new", "--weights", w, "--levels", "0,1,2", "--rationality",
                 str(res.config.rationality), "--merge-config", str(demos / "extract.json"),
                 "--out", str(path)]) == 0  # fmt: skip
    return path


def test_model_new_writes_a_true_model_that_drives_as_qlk(tmp_path: Path, synth: Any) -> None:
    from bridge.sim.drivers import load_driver_model

    res, demos = synth
    dm = load_driver_model(_truth(tmp_path, res, demos), backend="reference")
    assert dm.model.algorithm == "true" and dm.algorithm == "true" and dm.label == "true"
    assert dm.levels == (0, 1, 2) and dm.hierarchy is not None
    assert [list(w) for w in dm.model.weights] == [list(w) for w in res.config.true_weights]


def test_model_new_errors_are_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["model", "new", "--weights", "1,2;1,2,3", "--out", str(tmp_path / "m.json")]) == 1
    assert "car 1 needs 3 weights" in capsys.readouterr().err
    assert main(["model", "new", "--weights", "1,2,3", "--out", str(tmp_path / "m.json")]) == 1
    assert "separated by ';'" in capsys.readouterr().err


def test_recovery_of_the_truth_is_exact_and_matches_the_synthetic_experiment(
    tmp_path: Path, synth: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    """The true model against itself: PCC = SCC = 1, zero log-likelihood gap, and the MAP
    level accuracy the synthetic experiment measured at the true weights."""
    res, demos = synth
    truth = _truth(tmp_path, res, demos)
    out = tmp_path / "recovery.csv"
    assert main(["recovery", "--model", str(truth), "--truth", str(truth), "--demonstrations",
                 str(demos), "--out", str(out), "--backend", "reference"]) == 0  # fmt: skip
    (row,) = list(csv.DictReader(out.open()))
    assert float(row["pcc"]) == pytest.approx(1.0) and float(row["scc"]) == pytest.approx(1.0)
    assert float(row["loglik_gap"]) == 0.0
    assert int(row["n_labelled"]) == int(row["n_demonstrations"]) == 12
    assert float(row["level_accuracy"]) == pytest.approx(res.gt_level_accuracy)
    assert "recovery:" in capsys.readouterr().out


def test_recovery_of_a_learned_model(tmp_path: Path, synth: Any) -> None:
    from bridge.recovery import recovery
    from qlk.metrics import weight_recovery
    from qlk.model import load_model

    res, demos = synth
    truth = _truth(tmp_path, res, demos)
    learned = tmp_path / "learned.json"
    assert main(["learn", "--demonstrations", str(demos), "--split", "all", "--out", str(learned),
                 "--iterations", "3", "--quiet", "--backend", "reference", "--rationality",
                 str(res.config.rationality)]) == 0  # fmt: skip
    row = recovery(learned, truth, demos, backend="reference")
    expect = weight_recovery(load_model(learned).weights, res.config.true_weights)
    assert row["pcc"] == expect["pcc"] and row["scc_agent1"] == expect["scc_agent1"]
    assert 0.0 <= row["level_accuracy"] <= 1.0 and row["loglik"] <= 0.0


def test_learn_merge_config_and_restarts(
    tmp_path: Path, synth: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    from qlk.model import load_model

    _, demos = synth
    base = ["learn", "--demonstrations", str(demos), "--split", "all", "--iterations", "1",
            "--quiet", "--backend", "reference", "--algorithm", "lf"]  # fmt: skip
    other = tmp_path / "grid.json"
    other.write_text(json.dumps({**SMALL, "n_x1": 9}))
    assert main([*base, "--out", str(tmp_path / "a.json"), "--merge-config", str(other)]) == 1
    err = capsys.readouterr().err
    assert "its merge grid differs from the demonstrations' grid" in err and "n_x1: 8 vs 9" in err
    reward = tmp_path / "reward.json"
    reward.write_text(json.dumps({"gamma": 0.7, "d_safe": 4.0}))
    out = tmp_path / "b.json"
    assert main([*base, "--out", str(out), "--merge-config", str(reward), "--restarts", "2"]) == 0
    text = capsys.readouterr().out
    assert "restart 1/2" in text and "restart 2/2" in text and "best of 2 restarts" in text
    model = load_model(out)
    assert model.game_config["gamma"] == 0.7 and model.game_config["n_x1"] == SMALL["n_x1"]
    assert model.extra["restart"] in (0, 1)
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps({"gama": 0.7}))
    assert main([*base, "--out", str(out), "--merge-config", str(bad)]) == 1
    assert "unknown field(s) gama" in capsys.readouterr().err


def test_record_and_extract_refuse_a_grid_other_than_the_drivers(
    tmp_path: Path, synth: Any, capsys: pytest.CaptureFixture[str]
) -> None:
    res, demos = synth
    truth = _truth(tmp_path, res, demos)
    paper = tmp_path / "paper_grid.json"
    paper.write_text("{}")  # MergeConfig() defaults: the paper grid
    assert main(["record", "--duration", "1", "--seed", "1", "--out", str(tmp_path / "rec"),
                 "--drivers", str(truth), "--merge-config", str(paper),
                 "--driver-backend", "reference"]) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert f"--drivers {truth}: its merge grid differs from --merge-config {paper}" in err
    rec = tmp_path / "rec2"
    rec.mkdir()
    (rec / "recording.json").write_text(json.dumps({"drivers": {"merge_config": SMALL}}))
    (rec / "vehicle_tracks_000.csv").write_text("track_id\n")
    assert main(["extract", "--tracks", str(rec), "--net", "x.net.xml",
                 "--out", str(tmp_path / "ex")]) == 1  # fmt: skip
    err = capsys.readouterr().err
    assert "--merge-config: its merge grid differs from the grid of the drivers" in err
    assert "n_x1: 8 vs 50" in err
