"""A small end-to-end run of the real stages on a tiny experiment (the shipped recording)."""

import json
from pathlib import Path

import pandas as pd
import pytest

from bridge.pipeline.config import parse_config
from bridge.pipeline.stages import run_experiment, stage_available

pytest.importorskip("libsumo")

TINY = {
    "name": "tiny",
    "data": {"n_train": 4, "n_test": 2},
    "grid": {"n_x1": 25, "n_x2": 25, "n_v1": 3, "n_v2": 3, "accelerations": [-12.0, 0.0, 12.0]},
    "learner": {"algorithms": ["qlk"], "max_iter": 1, "restarts": 1},
    "simulation": {"seeds": [0]},
    "batch": {"workers": 2},
}


def _cfg(out: Path, **learner) -> object:
    doc = json.loads(json.dumps(TINY))
    doc["output"] = str(out)
    doc["learner"].update(learner)
    return parse_config({"experiment": doc})


@pytest.fixture(scope="module")
def tiny_run(tmp_path_factory):
    for stage in ("network", "recording", "extract", "learn", "simulate"):
        why = stage_available(stage)
        if why:
            pytest.skip(f"stage {stage} not available: {why}")
    out = tmp_path_factory.mktemp("e2e") / "run"
    log: list[str] = []
    run_experiment(_cfg(out), stage="simulate", upstream=True, progress=False, log=log.append)
    return out, log


def test_stages_produce_models_and_simulation_tables(tiny_run):
    out, log = tiny_run
    st = out / "stages"
    for name in ("network", "recording", "extract", "learn", "simulate"):
        assert (st / name / "manifest.json").exists(), name
    inter = pd.read_csv(st / "extract" / "interactions.csv")
    assert (inter["split"] == "train").sum() == 4 and (inter["split"] == "test").sum() == 2
    hist = pd.read_csv(st / "learn" / "history.csv")
    assert set(hist["algorithm"]) == {"qlk"} and list(hist["iteration"]) == [0, 1]
    assert {c for c in hist.columns if c.startswith("w:")}
    assert (st / "learn" / "models" / "qlk.json").exists()
    runs = pd.read_csv(st / "simulate" / "runs.csv")
    assert list(runs["status"]) == ["done"], runs["error"].tolist()
    sim = pd.read_csv(st / "simulate" / "tables" / "interactions.csv")
    assert len(sim) == 2  # one model x two test interactions
    assert set(sim["model"]) == {"qlk"}


def test_analyse_and_report(tiny_run):
    why = stage_available("analyse")
    if why:
        pytest.skip(f"analyse not available: {why}")
    out, _ = tiny_run
    run_experiment(_cfg(out), progress=False, log=lambda m: None)
    t1 = pd.read_csv(out / "table1.csv")
    assert list(t1["algorithm"]) == ["qlk", "majority"]
    assert t1["traj_score"].iloc[0] == t1["traj_score"].iloc[0]  # finite for the model
    assert 0.5 <= t1["deci_score"].iloc[1] <= 1.0 and t1["deci_balanced"].iloc[1] == 0.5
    assert (out / "figures" / "example_interaction.png").exists()


def test_rerun_skips_and_changed_learner_reruns_only_dependents(tiny_run):
    out, _ = tiny_run
    log: list[str] = []
    run_experiment(_cfg(out), stage="simulate", upstream=True, progress=False, log=log.append)
    assert [m for m in log if m.endswith("up to date, skipped")] == [
        f"stage {s}: up to date, skipped"
        for s in ("network", "recording", "extract", "learn", "simulate")]
    log.clear()
    run_experiment(_cfg(out, max_iter=2), stage="learn", upstream=True, progress=False,
                   log=log.append)
    ran = [m.split()[1].rstrip(":") for m in log if m.endswith(": running")]
    assert ran == ["learn"]


def test_forced_simulate_reruns_every_run(tiny_run):
    out, _ = tiny_run
    log: list[str] = []
    run_experiment(_cfg(out), stage="simulate", force=True, progress=False, log=log.append)
    assert ("simulate: 1/1 runs done (0 kept from before); tables: interactions, ssm, "
            "ssm_pairs, steps") in log
    log.clear()
    run_experiment(_cfg(out), stage="simulate", progress=False, log=log.append)
    assert log[-1] == "stage simulate: up to date, skipped"


def test_the_information_curve_replays_every_variant(tiny_run):
    from bridge.pipeline.curve import curve_variants, information_curve

    out, _ = tiny_run
    run_experiment(_cfg(out), progress=False, log=lambda m: None)
    path = information_curve(_cfg(out), histories=(0.0, 1.0), progress=False,
                             log=lambda m: None)
    curve = pd.read_csv(path)
    # ours under each protocol variant (no LF model, no true model here), the majority rule
    assert list(zip(curve["variant"], curve["algorithm"], curve["history_s"])) == [
        ("history", "qlk", 0.0), ("history", "majority", 0.0), ("history_sample", "qlk", 0.0),
        ("history", "qlk", 1.0), ("history", "majority", 1.0), ("history_sample", "qlk", 1.0),
        ("oracle", "qlk", 0.0),
    ]
    assert list(curve["uses_future"]) == [0, 0, 0, 0, 0, 0, 1]
    assert (out / "figures" / "history_curve.png").exists()
    # the default protocol's row is the run's own Table I
    t1 = pd.read_csv(out / "table1.csv")
    row = curve[(curve["variant"] == "history") & (curve["history_s"] == 1.0)].iloc[0]
    assert row["traj_score"] == pytest.approx(t1["traj_score"].iloc[0], rel=1e-12)
    assert [v.name for v in curve_variants((1.0,))] == [
        "history", "history_sample", "lf_recorded", "oracle"]
    with pytest.raises(ValueError, match="history: 60 s is not shorter than test interaction"):
        information_curve(_cfg(out), histories=(60.0,), progress=False, log=lambda m: None)
