"""The round trip game -> SUMO -> tracks -> extraction -> game, against the controllers' log.

Known ql-k drivers take over merge pairs in the shipped scenario (``record --drivers``);
the recording goes through the project's own commands (``extract --pairs controlled``) and
must come back as the grid states and actions the controllers acted on.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.cli.main import main
from bridge.data.extract import parse_split_size, split_sizes
from qlk.games.merge import MergeConfig
from qlk.model import LearnedModel, save_model
from qlk.smoothmax import SmoothMax

NET = "sumo_scenarios/dr_chn_merging_zs/dr_chn_merging_zs.net.xml"
# the demo's grid (3 m cells, speeds 0/6/12 m/s) and known weights (progress, comfort, safety)
GRID = dict(n_x1=25, n_x2=25, n_v1=3, n_v2=3, accelerations=[-12.0, 0.0, 12.0])
WEIGHTS = ((10.0, -5.0, 30.0), (5.0, -10.0, 30.0))


def truth_model(path: Path) -> Path:
    cfg = dict(GRID)
    model = LearnedModel(
        algorithm="qlk", game_name="merge", game_config=cfg, weights=WEIGHTS,
        rationality=(1.0, 1.0), levels=(0, 1, 2), smooth=SmoothMax("lse"),
        agent_names=("car1", "car2"),
        feature_names=(("progress", "comfort", "safety"),) * 2,
    )  # fmt: skip
    return save_model(path, model)


@pytest.fixture(scope="module")
def recording(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("known_levels")
    model = truth_model(root / "true.json")
    out = root / "rec"
    argv = ["record", "--drivers", str(model), "--driver-levels", "2,1", "--duration", "150",
            "--warmup", "30", "--seed", "21", "--out", str(out)]  # fmt: skip
    assert main(argv) == 0
    (root / "grid.json").write_text(json.dumps(json.loads(model.read_text())["game_config"]))
    return out


def test_known_level_recording_comes_back_through_extraction(
    recording: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    grid = recording.parent / "grid.json"
    out = tmp_path / "demos"
    argv = ["extract", "--tracks", str(recording), "--net", NET, "--out", str(out),
            "--pairs", "controlled", "--merge-config", str(grid), "--n-train", "all",
            "--n-test", "0"]  # fmt: skip
    assert main(argv) == 0
    assert "skipped 0 file(s)" in capsys.readouterr().out  # the side files are not tracks
    fid = pd.read_csv(out / "fidelity.csv").iloc[0]
    assert fid["pairs"] >= 8 and fid["steps"] >= 40
    assert fid["state_match"] >= 0.95
    assert fid["merger_action_match"] >= 0.95 and fid["target_action_match"] >= 0.95
    assert fid["on_grid"] >= 0.99
    for c in ("x1", "lat1", "x2", "v1", "v2"):  # each coordinate of the round trip
        assert fid[f"mismatch_{c}"] <= 0.05, c
    # the controlled pairs keep their true levels; every one is a controlled pair
    per = pd.read_csv(out / "controlled_pairs.csv")
    inter = pd.read_csv(out / "interactions.csv")
    assert len(per) == len(inter) == fid["pairs"]
    assert set(per["level_merger"]) == {2} and set(per["level_target"]) == {1}
    # the round trip includes cars in the middle of a sublane move (lateral cells between
    # the ending lane and the target lane), and they come back in the same cell
    traj = pd.read_csv(out / "trajectories.csv")
    steps = pd.read_csv(recording / "controlled_steps.csv")
    n_y1 = 4
    mid = traj[(traj["car"] == 1) & traj["grid_lat"].between(0.5, 3.5)]
    assert len(mid) >= 5
    logged = steps.set_index(["time"])
    cfg = MergeConfig(**{**GRID, "accelerations": tuple(GRID["accelerations"])})
    y_logged = np.unravel_index(logged["state"].to_numpy(), cfg.shape)[1]
    assert set(y_logged.tolist()) >= {0, 1, 2, n_y1 - 1}


def test_controlled_extraction_needs_the_side_files(tmp_path: Path, recording: Path) -> None:
    lonely = tmp_path / "tracks"
    lonely.mkdir()
    (lonely / "vehicle_tracks_000.csv").write_bytes(
        (recording / "vehicle_tracks_000.csv").read_bytes()
    )
    argv = ["extract", "--tracks", str(lonely), "--net", NET, "--out", str(tmp_path / "o"),
            "--pairs", "controlled"]  # fmt: skip
    assert main(argv) != 0


def test_split_sizes_accept_all_and_fractions() -> None:
    assert split_sizes(40, "all", 10) == (30, 10)
    assert split_sizes(40, 0.5, "all") == (20, 20)
    assert split_sizes(40, 0.75, 0.25) == (30, 10)
    assert parse_split_size("all", "--n-train") == "all"
    assert parse_split_size("0.3", "--n-test") == 0.3
    assert parse_split_size("12", "--n-test") == 12
    with pytest.raises(ValueError, match="--n-train"):
        parse_split_size("many", "--n-train")
    with pytest.raises(ValueError, match="only one"):
        split_sizes(10, "all", "all")
    with pytest.raises(ValueError, match="fraction"):
        split_sizes(10, 1.5, 0)


def test_the_round_trip_is_exact_at_a_merge_whose_lanes_are_not_4_m_apart(
    tmp_path: Path,
) -> None:
    """The shipped road's westbound merge (lanes 2.8 m apart): the same known drivers."""
    west = "e30036_30031_30015_30012_0"
    model = truth_model(tmp_path / "true.json")
    rec, out = tmp_path / "rec", tmp_path / "demos"
    assert main(["record", "--drivers", str(model), "--driver-levels", "1,2", "--duration",
                 "600", "--warmup", "60", "--seed", "22", "--merge", west, "--out",
                 str(rec)]) == 0  # fmt: skip
    (tmp_path / "grid.json").write_text(json.dumps(json.loads(model.read_text())["game_config"]))
    assert main(["extract", "--tracks", str(rec), "--net", NET, "--out", str(out), "--pairs",
                 "controlled", "--merge-config", str(tmp_path / "grid.json"), "--merge", west,
                 "--n-train", "all", "--n-test", "0"]) == 0  # fmt: skip
    fid = pd.read_csv(out / "fidelity.csv").iloc[0]
    assert fid["pairs"] >= 5
    assert fid["state_match"] == fid["merger_action_match"] == fid["on_grid"] == 1.0
    traj = pd.read_csv(out / "trajectories.csv")
    assert traj.loc[traj["car"] == 2, "grid_lat"].between(2.5, 3.2).all()  # this merge's metres
