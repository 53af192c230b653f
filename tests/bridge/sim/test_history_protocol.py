"""The replay protocol: models see the history of an interaction, never its future."""

from __future__ import annotations

import csv
import math
import shutil
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.cli.main import main
from bridge.sim.drivers import (
    DriverModel,
    history_posterior,
    load_driver_model,
    make_factory,
)
from bridge.sim.engine import load_recorded_pairs
from bridge.sim.scoring import interaction_loglik
from qlk.inference import pair_level_posterior
from tests.bridge.sim.conftest import RATIONALITY, WEIGHTS, game_config
from tests.bridge.sim.lane_drop import LaneDrop
from tests.bridge.sim.recorded_fixture import write_recorded

HISTORY = 1.0  # [s]
H = 2  # [steps]


def _model(path: Path, algorithm: str, levels: tuple[int, ...], extra: Any = None) -> Path:
    from qlk.model import LearnedModel, save_model
    from qlk.smoothmax import SmoothMax

    model = LearnedModel(
        algorithm=algorithm, game_name="merge-small", game_config=game_config(),
        weights=(WEIGHTS[:3], WEIGHTS[3:]), rationality=(RATIONALITY, RATIONALITY),
        levels=levels, smooth=SmoothMax(), extra=extra or {},
    )  # fmt: skip
    return save_model(path, model)


def _read(path: Path) -> list[dict[str, str]]:
    with path.open() as fh:
        return list(csv.DictReader(fh))


def _garble_future(src: Path, dst: Path, h: int) -> None:
    """A copy of an extraction whose recorded steps after ``h`` are other, valid values."""
    shutil.copytree(src, dst)
    rows = _read(src / "trajectories.csv")
    rng = np.random.default_rng(0)
    state: dict[tuple[str, str], str] = {}  # one grid state per step, shared by both cars
    for r in rows:
        if int(r["step"]) > h:
            r["s"] = r["grid_x"] = str(float(r["s"]) + float(rng.uniform(-6, 6)))
            r["v"] = r["grid_v"] = str(float(rng.uniform(0, 6)))
            key = (r["interaction_id"], r["step"])
            state.setdefault(key, str(int(rng.integers(0, 9000))))
            r["state"] = r["observed_state"] = state[key]
        if int(r["step"]) >= h and r["action"] != "":  # the action at step h is the future's
            r["action"] = str(int(rng.integers(0, 3)))
    with (dst / "trajectories.csv").open("w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=list(rows[0]))
        w.writeheader()
        w.writerows(rows)


def _simulate(model: Path, interactions: Path, out: Path, lane_drop: LaneDrop,
              capsys: pytest.CaptureFixture[str], *flags: str) -> None:
    """``qlk-sumo simulate`` of the extraction ``interactions`` on the lane drop, seed 5."""
    code = main(["simulate", "--model", str(model), "--interactions", str(interactions),
                 "--out", str(out), "--seed", "5", "--net", str(lane_drop.net),
                 "--routes", str(lane_drop.routes), "--warmup", "5", *flags])  # fmt: skip
    assert code == 0, capsys.readouterr().err


@pytest.fixture(scope="module")
def extraction(tmp_path_factory: pytest.TempPathFactory, merge: Any, hierarchy: Any) -> Path:
    rec = tmp_path_factory.mktemp("history") / "extraction"
    write_recorded(rec, merge, hierarchy)
    return rec


def test_no_model_reads_the_future(
    tmp_path: Path, lane_drop: LaneDrop, extraction: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    garbled = tmp_path / "garbled"
    _garble_future(extraction, garbled, H)
    assert (extraction / "trajectories.csv").read_bytes() != (
        garbled / "trajectories.csv"
    ).read_bytes()
    models = [("qlk", (0, 1, 2)), ("pr2", (1,)), ("lf", (0,))]
    for alg, levels in models:
        model = _model(tmp_path / f"{alg}.json", alg, levels)
        logs = []
        for name, rec in (("real", extraction), ("garbled", garbled)):
            out = tmp_path / f"{alg}_{name}"
            _simulate(model, rec, out, lane_drop, capsys, "--history", str(HISTORY))
            logs.append(out)
        a, b = logs
        assert (a / "steps.csv").read_bytes() == (b / "steps.csv").read_bytes(), alg
        inter_a, inter_b = _read(a / "interactions.csv"), _read(b / "interactions.csv")
        assert len(inter_a) == 4
        drop = ("recorded_merger_decision", "recorded_target_decision")  # logged, never read
        assert [{k: v for k, v in r.items() if k not in drop} for r in inter_a] == [
            {k: v for k, v in r.items() if k not in drop} for r in inter_b
        ], alg
        if alg == "qlk":
            assert {r["level_source"] for r in inter_a} == {"history"}


def test_the_recorded_lf_follower_reads_the_future(
    tmp_path: Path, lane_drop: LaneDrop, extraction: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """The paper's LF variant is available, labelled, and does read what the others may not."""
    import json

    garbled = tmp_path / "garbled"
    _garble_future(extraction, garbled, H)
    model = _model(tmp_path / "lf.json", "lf", (0,))
    outs = []
    for name, rec in (("real", extraction), ("garbled", garbled)):
        out = tmp_path / f"run_{name}"
        _simulate(model, rec, out, lane_drop, capsys, "--lf-follower", "recorded")
        outs.append(out)
    proto = json.loads((outs[0] / "run.json").read_text())["protocol"]
    assert proto["uses_future"] == 1 and proto["history_s"] == 1.0
    assert (outs[0] / "steps.csv").read_bytes() != (outs[1] / "steps.csv").read_bytes()


def test_a_pair_starts_at_the_end_of_its_history(
    extraction: Path, merge: Any, lane_drop: LaneDrop
) -> None:
    import sumo_scenarios
    from bridge.sim.engine import recorded_tracks

    frame = sumo_scenarios.merge_zone(lane_drop.net)
    whole = load_recorded_pairs(extraction, frame, merge, history_steps=0)
    given = load_recorded_pairs(extraction, frame, merge, history_steps=H)
    seen = load_recorded_pairs(extraction, frame, merge, history_steps=H, future_visible=True)
    recs = recorded_tracks(extraction)
    for w, g, s in zip(whole, given, seen):
        rec = recs[g.interaction_id]
        n = len(rec["s1"]) - 1
        assert g.record is not None and g.record.n_steps == H  # the history only
        assert s.record is not None and s.record.n_steps == n  # the whole record
        assert w.record is not None and w.record.n_steps == 0
        x, y = frame.from_merge_frame(float(rec["s1"][H]), float(rec["lat1"][H]))[:2]
        assert (g.merger.x, g.merger.y) == pytest.approx((x, y))
        assert g.max_steps == w.max_steps - H
        assert g.prev_s == (rec["s1"][H - 1], rec["s2"][H - 1]) and w.prev_s is None
        np.testing.assert_array_equal(g.record.states, rec["states"][: H + 1])


def test_a_history_that_does_not_fit_is_one_clear_line(
    tmp_path: Path, extraction: Path, lane_drop: LaneDrop, capsys: pytest.CaptureFixture[str]
) -> None:
    model = _model(tmp_path / "qlk.json", "qlk", (0, 1, 2))
    base = ["simulate", "--model", str(model), "--interactions", str(extraction),
            "--net", str(lane_drop.net), "--routes", str(lane_drop.routes)]  # fmt: skip
    for value, message in (("0.3", "history: expected a non-negative multiple of the 0.5 s"),
                           ("-1", "history: expected a non-negative multiple"),
                           ("500", "history: 500 s is not shorter than interaction")):
        assert main([*base, "--out", str(tmp_path / f"r{value}"), "--history", value]) == 1
        err = capsys.readouterr().err
        assert message in err and len(err.strip().splitlines()) == 1, err
    assert main([*base, "--out", str(tmp_path / "live"), "--mode", "live", "--levels",
                 "history"]) == 1  # fmt: skip
    assert "levels: 'history' needs replay mode" in capsys.readouterr().err


def test_the_pair_posterior_is_eq5_with_a_joint_prior() -> None:
    ll = np.log(np.array([[0.2, 0.5, 0.3], [0.6, 0.1, 0.3]]))
    prior = np.array([[0, 1, 0], [0, 0, 1], [0, 1, 1]], dtype=float)
    post = pair_level_posterior(ll, prior)
    expected = prior * np.outer(np.exp(ll[0]), np.exp(ll[1]))
    np.testing.assert_allclose(post, expected / expected.sum(), rtol=1e-12)
    assert post[0, 0] == 0.0 and post.sum() == pytest.approx(1.0)
    with pytest.raises(ValueError, match="prior"):
        pair_level_posterior(ll, np.zeros((3, 3)))


def test_history_levels_come_from_the_history_and_the_population(
    tmp_path: Path, merge: Any, hierarchy: Any, extraction: Path, lane_drop: LaneDrop
) -> None:
    import sumo_scenarios
    from qlk.demonstration import Demonstration
    from qlk.inference import level_posterior

    pairs_known = [[0, 1], [1, 2], [2, 1]]
    dm = load_driver_model(_model(tmp_path / "t.json", "qlk", (0, 1, 2),
                                  extra={"level_pairs": pairs_known}))  # fmt: skip
    frame = sumo_scenarios.merge_zone(lane_drop.net)
    specs = load_recorded_pairs(extraction, frame, dm.merge, history_steps=H)
    factory = make_factory(dm, levels="history")
    for spec in specs:
        rec = spec.record
        assert rec is not None and rec.states is not None and rec.actions is not None
        demo = Demonstration(states=rec.states, actions=rec.actions)
        ll = level_posterior(dm.hierarchy, demo, levels=dm.levels, gradients=False).loglik
        brute = {(k1, k2): math.exp(ll[0, k1] + ll[1, k2]) for k1, k2 in pairs_known}
        best = max(brute, key=lambda k: brute[k])
        control = factory(spec.interaction_id, spec)
        assert control.levels == best and control.level_source == "history"
        post = history_posterior(dm, spec)
        assert control.beliefs is not None
        np.testing.assert_allclose(control.beliefs[0].probs,
                                   np.maximum(post.sum(axis=1), 1e-12) / np.maximum(
                                       post.sum(axis=1), 1e-12).sum())  # fmt: skip
    # without a history the pair drives at the population's mode
    bare = load_recorded_pairs(extraction, frame, dm.merge, history_steps=0)
    assert factory(bare[0].interaction_id, bare[0]).levels == (0, 1)  # ties: the lowest
    drawn = make_factory(dm, levels="history", history_levels="sample", seed=1)
    seen = {drawn(f"p{i}", bare[0]).levels for i in range(60)}
    assert seen == {tuple(p) for p in pairs_known}  # draws from the prior, never outside it


def test_the_loglik_of_the_future_is_conditioned_on_the_history(
    merge: Any, hierarchy: Any, extraction: Path
) -> None:
    from bridge.sim.engine import recorded_tracks

    dm = DriverModel(None, "qlk", merge, hierarchy, (0, 1, 2))
    rec = next(iter(recorded_tracks(extraction).values()))
    states, actions = rec["states"], rec["actions"]
    whole = interaction_loglik(dm, states, actions)
    per = np.array([[[math.log(hierarchy.pi[i][k][states[t], actions[t, i]])
                      for t in range(len(actions))] for k in (0, 1, 2)] for i in (0, 1)])
    assert whole == pytest.approx(sum(math.log(np.exp(per[i].sum(axis=1)).mean())
                                      for i in (0, 1)), rel=1e-12)  # fmt: skip
    fut = interaction_loglik(dm, states, actions, start=H)
    expected = 0.0
    for i in (0, 1):
        post = np.exp(per[i][:, :H].sum(axis=1))
        post /= post.sum()
        expected += math.log(float(post @ np.exp(per[i][:, H:].sum(axis=1))))
    assert fut == pytest.approx(expected, rel=1e-12)
    # chain rule: log p(all) = log p(history) + log p(future | history)
    hist = interaction_loglik(dm, states[: H + 1], actions[:H])
    assert whole == pytest.approx(hist + fut, rel=1e-12)


def test_the_rules_that_read_the_future_are_labelled(tmp_path: Path) -> None:
    from bridge.sim.jobs import SimulationJob

    job = SimulationJob(model="m.json", out=tmp_path, interactions=tmp_path)
    assert job.resolved_levels == "history" and job.history_steps == 2
    assert not any(job.uses_future(a) for a in ("qlk", "true", "pr2", "lf"))
    fixed = SimulationJob(model="m.json", out=tmp_path, interactions=tmp_path, levels="fixed")
    assert fixed.uses_future("qlk") and fixed.uses_future("true")
    assert not fixed.uses_future("pr2") and not fixed.uses_future("lf")
    lf = SimulationJob(model="m.json", out=tmp_path, interactions=tmp_path,
                       lf_follower="recorded")
    assert lf.uses_future("lf") and not lf.uses_future("qlk")
    live = SimulationJob(model="m.json", out=tmp_path, mode="live")
    assert live.resolved_levels == "online" and live.history_steps == 0
