import numpy as np
import pytest

from qlk.games import make_game
from qlk.synth import SynthConfig, random_initial_state, run_synth, summary

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""


def _cfg(**kw):
    base = dict(
        game="pacman", game_config={"layout": TINY, "gamma": 0.8, "name": "pacman"},
        n_interactions=4, n_trials=2, max_iter=3, max_steps=6, backend="reference",
        restarts=1,
    )
    base.update(kw)
    return SynthConfig(**base)


def test_run_synth_shapes_and_determinism():
    a = run_synth(_cfg(seed=7))
    b = run_synth(_cfg(seed=7))
    assert a.history == b.history and repr(a.recovery) == repr(b.recovery)  # nan-safe
    assert len(a.recovery) == 2 * 3
    assert {r["algorithm"] for r in a.history} == {"qlk", "pr2", "lf"}
    assert set(a.weight_names) <= set(a.history[0])
    assert a.true_levels.shape == (4, 2)
    assert np.all(np.isin(a.true_levels, [0, 1, 2]))
    assert a.gt_loglik < 0 and a.gt_loglik_true_levels < 0
    qlk = [r for r in a.recovery if r["algorithm"] == "qlk"]
    assert all(0.0 <= r["level_accuracy"] <= 1.0 for r in qlk)
    assert a.confusion.shape == (2, 3, 3) and a.confusion[0].sum() == 4 * 2
    assert a.gt_confusion.sum() == 4 * 2 and 0 <= a.gt_level_accuracy <= 1
    # each history ends at the model's final log-likelihood
    for r in a.recovery:
        last = [h for h in a.history if h["algorithm"] == r["algorithm"]
                and h["trial"] == r["trial"]][-1]
        assert last["loglik"] == r["final_loglik"]
    s = summary(a)
    assert [x["algorithm"] for x in s] == ["qlk", "pr2", "lf"]
    c = run_synth(_cfg(seed=8))
    assert c.history != a.history


def test_random_initial_states_are_valid():
    rng = np.random.default_rng(0)
    for name in ("pacman", "merge-small"):
        w = make_game(name)
        for _ in range(20):
            s = random_initial_state(w, rng)
            assert not w.game.terminal[s]
    mg = make_game("merge-small")
    s = random_initial_state(mg, rng)
    assert int(mg.grid.cells(s)[1]) == 0  # car 1 starts in the ending lane


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(game="tetris"), "game"),
        (dict(n_interactions=0), "n_interactions"),
        (dict(algorithms=("qlk", "bc")), "algorithms"),
        (dict(levels=(1, 1)), "levels"),
        (dict(method="adam"), "method"),
        (dict(restarts=-1), "restarts"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises(ValueError, match=match):
        _cfg(**kw)


def test_report_and_cli_roundtrip(tmp_path, capsys):
    import csv
    import json

    from bridge.cli.main import main
    from qlk.model import load_model
    from qlk.synth_report import write_report

    res = run_synth(_cfg(seed=3, n_trials=2, max_iter=2))
    paths = write_report(res, tmp_path / "out")
    names = {p.name for p in paths}
    assert {"history.csv", "recovery.csv", "summary.csv", "confusion.csv",
            "loglik_pacman.png", "correlation_pacman.png"} <= names
    with open(tmp_path / "out" / "history.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == len(res.history)
    assert {"algorithm", "trial", "iteration", "objective", "loglik"} <= set(rows[0])
    with open(tmp_path / "out" / "recovery.csv") as fh:
        rec = list(csv.DictReader(fh))
    assert {"pcc", "scc", "final_loglik", "gt_loglik", "level_accuracy"} <= set(rec[0])
    assert (tmp_path / "out" / "loglik_pacman.png").read_bytes()[:4] == b"\x89PNG"
    meta = json.loads((tmp_path / "out" / "demos" / "extract.json").read_text())
    assert meta["game"] == "pacman"

    # learn from the written demonstrations with every algorithm
    for alg in ("qlk", "pr2", "lf"):
        out = tmp_path / f"{alg}.json"
        rc = main(["learn", "--game", "pacman", "--demonstrations", str(tmp_path / "out" / "demos"),
                   "--algorithm", alg, "--out", str(out), "--iterations", "2", "--quiet",
                   "--backend", "reference"])
        assert rc == 0
        model = load_model(out)
        assert len(model.history["objective"]) >= 2
    # wrong game for the directory: clear error, exit code 1
    rc = main(["learn", "--game", "merge", "--demonstrations", str(tmp_path / "out" / "demos"),
               "--out", str(tmp_path / "x.json"), "--quiet"])
    assert rc == 1
    assert "holds 'pacman'" in capsys.readouterr().err


def test_cli_synth_small(tmp_path):
    import json

    from bridge.cli.main import main

    small = json.dumps({"n_x1": 8, "n_x2": 8, "n_v1": 3, "n_v2": 3, "x1_min": -9.0,
                        "x2_min": -9.0, "v_max": 6.0, "accelerations": [-6.0, 0.0, 6.0],
                        "gamma": 0.8, "name": "merge"})
    rc = main(["synth", "--game", "merge", "--out", str(tmp_path / "m"), "--interactions", "2",
               "--trials", "1", "--iterations", "1", "--quiet", "--algorithms", "qlk", "lf",
               "--restarts", "1",
               "--game-config", small, "--backend", "reference"])
    assert rc == 0
    assert (tmp_path / "m" / "correlation_merge.png").exists()


def test_cli_learn_merge_from_synth_demos(tmp_path):
    import json

    from bridge.cli.main import main
    from qlk.model import load_model

    small = json.dumps({"n_x1": 6, "n_x2": 6, "n_v1": 3, "n_v2": 3, "x1_min": -6.0,
                        "x2_min": -6.0, "v_max": 6.0, "accelerations": [-6.0, 0.0, 6.0],
                        "gamma": 0.8, "name": "merge"})
    assert main(["synth", "--game", "merge", "--out", str(tmp_path / "m"), "--interactions",
                 "3", "--trials", "1", "--iterations", "0", "--quiet", "--algorithms", "lf",
                 "--restarts", "1",
                 "--game-config", small, "--backend", "reference"]) == 0
    out = tmp_path / "model.json"
    assert main(["learn", "--game", "merge", "--demonstrations", str(tmp_path / "m" / "demos"),
                 "--algorithm", "lf", "--out", str(out), "--iterations", "2", "--quiet",
                 "--backend", "reference"]) == 0
    model = load_model(out)
    assert model.game_config["n_x1"] == 6 and model.extra["n_demonstrations"] == 3


def test_restarts_screening_is_deterministic():
    a = run_synth(_cfg(seed=5, n_trials=1, restarts=2, screen_iter=1, algorithms=("lf",)))
    b = run_synth(_cfg(seed=5, n_trials=1, restarts=2, screen_iter=1, algorithms=("lf",)))
    assert a.history == b.history
    assert a.history[0]["iteration"] == 0 and len(a.recovery) == 1
