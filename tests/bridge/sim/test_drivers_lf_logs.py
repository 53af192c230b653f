from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import DriverModel, LfController, Observation, make_factory
from bridge.sim.drivers._driver_models import normalise_algorithm
from bridge.sim.drivers._level_sources import training_map_levels
from bridge.sim.drivers._lf_closed_loop import lf_policies, own_transitions
from bridge.sim.engine import (
    RUN_FILES,
    CoSimResult,
    log_csv,
    read_run_json,
    write_run,
)
from qlk.atomic import write_atomic_files


def test_normalise_algorithm() -> None:
    assert normalise_algorithm("PR2-MaxEnt") == "pr2"
    assert normalise_algorithm("lf") == "lf"
    with pytest.raises(ValueError, match="algorithm"):
        normalise_algorithm("gail")


class _Model:
    def __init__(self, posteriors: np.ndarray, levels: tuple[int, ...]) -> None:
        self.posteriors = posteriors
        self.levels = levels


def test_training_map_levels_and_fixed_level_check(merge: Any, hierarchy: Any) -> None:
    post = np.array([[[0.1, 0.8, 0.1], [0.7, 0.2, 0.1]],
                     [[0.1, 0.1, 0.8], [0.6, 0.3, 0.1]],
                     [[0.2, 0.7, 0.1], [0.1, 0.1, 0.8]]])
    dm = DriverModel(_Model(post, (0, 1, 2)), "qlk", merge, hierarchy, (0, 1, 2))
    assert training_map_levels(dm) == (1, 0)
    with pytest.raises(ValueError, match=r"fixed_levels\[1\]"):
        make_factory(dm, fixed_levels=(1, 4))
    with pytest.raises(ValueError, match="levels"):
        make_factory(dm, levels="adaptive")
    ctrl = make_factory(dm, fixed_levels=(2, 0), levels="fixed")("x", None)
    assert ctrl.levels == (2, 0) and ctrl.beliefs is not None


def test_own_transitions_follow_the_game(merge: Any) -> None:
    cfg = merge.config
    for car in (1, 2):
        cells, nxt = own_transitions(cfg, car)
        # compare with the game's table from a state where the other car sits still far away
        for o in range(0, cells.shape[0], 7):
            c = cells[o]
            full = (c[0], c[1], 0, c[2], 0) if car == 1 else (0, 0, c[0], 0, c[1])
            s = int(merge.grid.cell_index(*full))
            if merge.game.terminal[s]:
                continue
            for a in range(nxt.shape[1]):
                joint = (a, 1) if car == 1 else (0, a)
                got = merge.grid.cells(int(merge.game.next_state[(s, *joint)]))
                want = cells[nxt[o, a]]
                axes = (0, 1, 3) if car == 1 else (2, 4)
                assert tuple(int(got[ax]) for ax in axes) == tuple(int(w) for w in want)


def test_lf_best_response_brakes_for_a_car_cutting_in(merge: Any) -> None:
    cfg = merge.config
    w2 = np.array([1.0, -1.0, 2.0])
    # car 1 (recorded) cuts in 6 m in front of car 2 and drives on at half car 2's speed
    start, _ = merge.grid.encode(-15.0, 0.0, -21.0, 3.0, 6.0)
    c = merge.grid.cells(int(start))
    other_cut = np.array([[min(c[0] + t, cfg.n_x1 - 1), min(t, cfg.n_y1 - 1), 1]
                          for t in range(12)])
    other_gone = np.array([[cfg.n_x1 - 1, cfg.n_y1 - 1, 0]] * 12)  # car 1 exited
    pis_cut = lf_policies(merge, w2, 5.0, 2, other_cut)
    pis_gone = lf_policies(merge, w2, 5.0, 2, other_gone)
    assert len(pis_cut) == 11
    np.testing.assert_allclose(pis_cut[0].sum(axis=1), 1.0)
    own = int(np.ravel_multi_index((c[2], c[4]), (cfg.n_x2, cfg.n_v2)))
    acc = np.asarray(cfg.accelerations)
    mean_cut = float(pis_cut[0][own] @ acc)
    mean_gone = float(pis_gone[0][own] @ acc)
    assert mean_cut < -5.0 < 0.0 < mean_gone  # brakes hard for it; drives on without it
    ctrl = LfController(merge, w2, 5.0, 2, recorded_other=other_cut, action="argmax")
    obs = Observation(0, int(start), (-15.0, 0.0, -21.0, 3.0, 6.0), (0, 0))
    assert ctrl.choose(obs, np.random.default_rng(0)) == int(np.argmax(pis_cut[0][own]))
    # later steps, also from an own state the plan does not reach (SUMO's snapping): the
    # restricted plans give the full time-indexed policy of the record
    full = lf_policies(merge, w2, 5.0, 2, np.concatenate([other_cut, other_cut[-1:].repeat(20, 0)]))
    for step, (s2, v2) in ((1, (-18.0, 6.0)), (3, (-21.0, 0.0)), (5, (-9.0, 3.0))):
        st, _ = merge.grid.encode(-15.0, 0.0, s2, 3.0, v2)
        cc = merge.grid.cells(int(st))
        own_k = int(np.ravel_multi_index((cc[2], cc[4]), (cfg.n_x2, cfg.n_v2)))
        got = ctrl.choose(Observation(step, int(st), (-15.0, 0.0, s2, 3.0, v2), (0, 0)),
                          np.random.default_rng(0))
        assert got == int(np.argmax(full[step][own_k]))
    live = LfController(merge, w2, 5.0, 2, horizon=8, action="argmax")
    assert 0 <= live.choose(obs, np.random.default_rng(0)) < len(acc)


def test_csv_and_atomic_writes(tmp_path: Path) -> None:
    assert log_csv(("a", "b"), [(1, 0.1), (True, float("inf"))]) == "a,b\n1,0.1\n1,inf\n"
    assert log_csv(("a",), [{"a": False, "not_logged": 1}]) == "a\n0\n"
    with pytest.raises(ValueError, match="row 0"):
        log_csv(("a", "b"), [(1,)])
    with pytest.raises(TypeError):
        write_atomic_files(tmp_path / "d", {"x.csv": "ok", "y.csv": 3})  # type: ignore[dict-item]
    assert list((tmp_path / "d").iterdir()) == []  # neither file nor temp file left
    res = CoSimResult([], [], 2, 10, "SUMO 1.28.0")
    paths = write_run(tmp_path / "r", res, {"seed": 1})
    assert [p.name for p in paths] == list(RUN_FILES)
    meta = read_run_json(tmp_path / "r")
    assert meta["versions"]["sumo"] == "SUMO 1.28.0" and meta["seed"] == 1
    assert (tmp_path / "r" / "steps.csv").read_text().startswith("run_id,interaction_id,time")
    with pytest.raises(FileNotFoundError, match="run.json"):
        read_run_json(tmp_path)


def test_lf_driver_likelihood_matches_the_lf_baseline(merge: Any, hierarchy: Any) -> None:
    """Leader and follower policies of the bridge give the LF baseline's log-likelihood."""
    from bridge.sim.drivers._lf_closed_loop import leader_policy
    from bridge.sim.scoring import interaction_loglik
    from qlk.baselines.lf import lf_objective
    from qlk.demonstration import sample_demonstration
    from qlk.fit import default_leaders
    from qlk.hierarchy import QLKSettings
    from qlk.smoothmax import SmoothMax
    from tests.bridge.sim.conftest import WEIGHTS

    rng = np.random.default_rng(4)
    demos = []
    for s1, s2 in ((-21.0, -18.0), (-16.5, -21.0)):
        start, _ = merge.grid.encode(s1, 0.0, s2, 3.0, 3.0)
        demos.append(sample_demonstration(merge.game, hierarchy, (1, 2), start=int(start),
                                          max_steps=12, rng=rng))
    lam = 2.0
    leaders = default_leaders(merge, demos)
    assert sorted(leaders) == [0, 1]  # both roles occur
    ref = lf_objective(merge.game, WEIGHTS, demos, leaders,
                       QLKSettings(rationality=lam, tol=1e-12), gradients=False)

    class _M:
        weights = (WEIGHTS[:3], WEIGHTS[3:])
        rationality = (lam, lam)
        smooth = SmoothMax()

    lp = tuple(leader_policy(merge, np.asarray(_M.weights[i]), lam, i + 1) for i in range(2))
    dm = DriverModel(_M(), "lf", merge, None, (0,), lp)
    for d, demo in enumerate(demos):
        got = interaction_loglik(dm, demo.states, demo.actions)
        assert got == pytest.approx(float(ref.loglik[d].sum()), rel=1e-6, abs=1e-6)
    # in closed loop the car ahead leads
    state = int(demos[1].states[0])
    ctrl1 = LfController(merge, np.asarray(_M.weights[0]), lam, 1, leader_pi=lp[0])
    ctrl1.choose(Observation(0, state, (0.0,) * 5, (0, 0)), np.random.default_rng(0))
    assert ctrl1.role == ("leader" if leaders[1] == 0 else "follower")


def test_logged_transitions_need_a_next_state() -> None:
    import pandas as pd

    from bridge.sim.scoring._run_scores import _logged

    rows = []
    for t, (a1, a2) in enumerate([(1, 0), (3, 2), (1, 1)]):  # no closing row with -1
        for role, a in (("merger", a1), ("target", a2)):
            rows.append({"interaction_id": "7", "time": 0.5 * t, "role": role, "s": 0.0,
                         "lat": 0.0, "state": 10 + t, "action": a})
    got = _logged(pd.DataFrame(rows))["7"]
    assert got["states"].tolist() == [10, 11, 12]
    assert got["actions"].tolist() == [[1, 0], [3, 2]]


def test_portable_path_is_relative_inside_the_working_folder(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from bridge.sim.engine import portable_path

    (tmp_path / "clone" / "results").mkdir(parents=True)
    monkeypatch.chdir(tmp_path / "clone")
    assert portable_path(tmp_path / "clone" / "results" / "m.json") == "results/m.json"
    assert portable_path("results/../results/m.json") == "results/m.json"
    outside = tmp_path / "elsewhere" / "m.json"
    assert portable_path(outside) == str(outside.resolve())


def test_atomic_files_get_the_umask_mode_not_mkstemp_s(tmp_path: Path) -> None:
    import os
    import stat

    old = os.umask(0o022)
    try:
        (p,) = write_atomic_files(tmp_path, {"a.csv": "x\n"})
        assert stat.S_IMODE(p.stat().st_mode) == 0o644
    finally:
        os.umask(old)


def test_lf_follower_in_live_traffic_answers_the_leaders_policy(merge: Any) -> None:
    """Live (no record), the follower best-responds to the leader's policy, not to a
    constant-speed prediction that keeps the merger in its lane."""
    from bridge.sim.drivers._lf_closed_loop import follower_policy

    n_s, acc = merge.game.n_states, np.asarray(merge.config.accelerations)

    def always(a1: int) -> np.ndarray:
        p = np.zeros((n_s, merge.game.n_actions[0]))
        p[:, a1] = 1.0
        return p

    w2 = np.array([1.0, -1.0, 2.0])
    stat = 2 * merge.game.stationary_actions[1]  # car 1 keeps its speed ...
    cut_in = follower_policy(merge, w2, 5.0, 2, always(stat + 1))  # ... and moves a cell over
    stay = follower_policy(merge, w2, 5.0, 2, always(stat))  # ... in its lateral cell
    np.testing.assert_allclose(cut_in.sum(axis=1), 1.0)
    cont = (-12.0, 1.33, -18.0, 3.0, 6.0)  # the merger 6 m ahead, one cell from the line
    start = int(merge.grid.encode(*cont)[0])
    assert float(cut_in[start] @ acc) == pytest.approx(-6.0, abs=1e-3)  # brakes for it
    assert float(stay[start] @ acc) > 0.0  # drives on behind a car that stays in its lane
    obs = Observation(0, start, cont, (0, 0))
    rng = np.random.default_rng(0)
    live = LfController(merge, w2, 5.0, 2, action="argmax", follower_pi=cut_in, role="follower")
    assert acc[live.choose(obs, rng)] == -6.0
    # the constant-speed prediction keeps the merger's lateral cell: it does not brake
    blind = LfController(merge, w2, 5.0, 2, action="argmax", role="follower")
    assert acc[blind.choose(obs, rng)] > -6.0
    # with a record (replay) the follower answers the recorded trajectory, as in training
    c = merge.grid.cells(start)
    rec = np.array([[c[0], c[1], c[3]]] * 4)
    replay = LfController(merge, w2, 5.0, 2, recorded_other=rec, action="argmax",
                          follower_pi=cut_in, role="follower")  # fmt: skip
    own = int(np.ravel_multi_index((c[2], c[4]), (merge.config.n_x2, merge.config.n_v2)))
    want = int(np.argmax(lf_policies(merge, w2, 5.0, 2, np.concatenate([rec, rec[-1:]]))[0][own]))
    assert replay.choose(obs, rng) == want
