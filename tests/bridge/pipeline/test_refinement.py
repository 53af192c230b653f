"""The grid-refinement study: its settings, the runs it derives, the figures it computes."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from bridge.pipeline.config import parse_config
from bridge.pipeline.refinement import (
    RefinementConfig,
    RefinementGrid,
    discretisation_error,
    sub_config,
)
from qlk.games import MergeConfig
from tests.faults.conftest import ROOT, TINY


def _study(**table: object) -> RefinementConfig:
    data = {"experiment": {"output": "o", "refinement": table}}
    return RefinementConfig.from_toml(data, "s.toml")


@pytest.mark.parametrize(("table", "message"), [
    ({"grids": [{"n_x": 1, "n_v": 3}]}, "s.toml: experiment.refinement.grids"),
    ({"grids": [{"n_x": 25}, {"n_x": 50, "speeds": 5}]}, "s.toml: experiment.refinement.grids"),
    ({"grids": []}, "s.toml: experiment.refinement.grids"),
    ({"experiments": []}, "s.toml: experiment.refinement.experiments"),
    ({"restarts": 0}, "s.toml: experiment.refinement.restarts"),
    ({"resolution": 2}, "s.toml: experiment.refinement: unknown key 'resolution'"),
])  # fmt: skip
def test_a_bad_study_is_one_line_naming_the_key(table: dict[str, object], message: str) -> None:
    with pytest.raises(ValueError, match=message) as err:
        _study(**table)
    assert "\n" not in str(err.value)


def test_each_grid_is_an_ordinary_run_of_the_same_road() -> None:
    study = _study(restarts=1, simulation_seeds=[3])
    base = parse_config({"experiment": {"name": "paper", "output": "x",
                                        "learner": {"restarts": 5}}})  # fmt: skip
    known = parse_config({"experiment": {"name": "k", "output": "x", "drivers": {
        "weights": [[10.0, -5.0, 30.0], [5.0, -10.0, 30.0]]}}})  # fmt: skip
    assert [a.value for a in sub_config(known, study, study.grids[0], Path("r")).learner
            .algorithms] == ["qlk"]  # known drivers: ours' recovery
    assert len(sub_config(base, study, study.grids[0], Path("r")).learner.algorithms) == 3
    spans = []
    for grid in study.grids:
        sub = sub_config(base, study, grid, Path("run"))
        assert sub.output == f"run/stages/paper_x{grid.n_x}"
        assert (sub.grid.n_x1, sub.grid.n_x2, sub.grid.n_v1, sub.grid.n_v2) == (
            grid.n_x, grid.n_x, grid.n_v, grid.n_v)
        assert sub.learner.restarts == 1 and sub.simulation.seeds == (3,)
        mc = MergeConfig(**sub.grid.merge_kwargs())
        spans.append(mc.x1_max - mc.x1_min)
    assert max(spans) - min(spans) <= 3.0  # the same 72-75 m of road, finer cells


def test_the_discretisation_error_is_the_mean_distance_to_the_cell() -> None:
    t = pd.DataFrame({"s": [0.4, -3.0], "lat": [0.3, 4.0], "v": [5.0, 2.5],
                      "grid_x": [0.0, -3.0], "grid_lat": [0.0, 4.0], "grid_v": [6.0, 3.0]})
    pos, speed = discretisation_error(t)
    assert pos == pytest.approx((0.5 + 0.0) / 2)  # a 0.3-0.4-0.5 triangle, and an exact one
    assert speed == pytest.approx((1.0 + 0.5) / 2)


@pytest.mark.slow
def test_a_study_of_two_grids_runs_measures_and_keeps_its_figures(tmp_path: Path) -> None:
    exp = tmp_path / "tiny.toml"
    exp.write_text(TINY.format(out=tmp_path / "unused", workers=2))
    study = tmp_path / "study.toml"
    study.write_text(f'[experiment]\noutput = "{tmp_path / "out"}"\n\n[experiment.refinement]\n'
                     f'experiments = ["{exp}"]\ngrids = [{{n_x = 25, n_v = 3}}, '
                     f'{{n_x = 49, n_v = 5}}]\nsimulation_seeds = [0]\n')  # fmt: skip
    cmd = [sys.executable, "-m", "bridge.cli", "run", str(study), "--quiet"]
    res = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    assert res.returncode == 0, res.stderr
    out = tmp_path / "out"
    table = pd.read_csv(out / "refinement.csv")
    assert list(table["n_x"]) == [25, 49] and list(table["cell_m"]) == [3.0, 1.5]
    assert list(table["n_states"]) == [25 * 4 * 25 * 9, 49 * 4 * 49 * 25]
    coarse, fine = table.iloc[0], table.iloc[1]
    assert 0 < fine["discretisation_m"] < coarse["discretisation_m"] < 3.0
    assert (table["learn_seconds"] > 0).all() and (table["learn_peak_gib"] > 0.05).all()
    assert fine["learn_peak_gib"] > coarse["learn_peak_gib"]  # 11x the states: the child's own
    assert (table["iterations"] >= 1).all()
    assert np.isfinite(table["qlk_traj_score"]).all()
    t1 = pd.read_csv(out / "table1.csv")
    assert set(t1["n_x"]) == {25, 49} and {"qlk", "majority"} <= set(t1["algorithm"])
    assert (out / "figures" / "refinement.png").stat().st_size > 10_000
    for n_x in (25, 49):
        assert (out / "stages" / f"tiny_x{n_x}" / "table1.csv").is_file()
    before = (out / "refinement.csv").read_bytes()
    again = subprocess.run(cmd, capture_output=True, text=True, cwd=ROOT, check=False)
    assert again.returncode == 0, again.stderr
    assert (out / "refinement.csv").read_bytes() == before  # up-to-date runs keep their cost


def test_the_accelerations_refine_with_the_speeds() -> None:
    got = [g.accelerations(12.0, 12.0) for g in RefinementConfig().grids]
    assert got == [(-12.0, 0.0, 12.0), (-12.0, -6.0, 0.0, 6.0, 12.0),
                   (-12.0, -8.0, -4.0, 0.0, 4.0, 8.0, 12.0)]  # demo's, paper's, finer
    assert RefinementGrid(n_x=10, n_v=4).accelerations(12.0, 12.0) == (-8.0, 0.0, 8.0)
    for grid, acc in zip(RefinementConfig().grids, got, strict=True):
        MergeConfig(n_x1=grid.n_x, n_x2=grid.n_x, n_v1=grid.n_v, n_v2=grid.n_v,
                    accelerations=acc)
