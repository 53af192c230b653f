import json

import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.learner import fit_qlk
from qlk.model import SCHEMA_VERSION, LearnedModel, load_model, model_from_fit, save_model
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import random_game


def _model():
    rng = np.random.default_rng(0)
    game = random_game(rng, n_states=6, n_actions=(2, 2), n_terminal=1)
    settings = QLKSettings(levels=(0, 1), rationality=(1.5, 2.0), smooth=SmoothMax(temperature=0.5))
    h = solve_hierarchy(game, rng.normal(size=game.n_weights), settings, gradients=False)
    start = int(np.flatnonzero(~game.terminal)[0])
    demos = [sample_demonstration(game, h, (0, 1), start=start, max_steps=8, rng=rng)]
    fit = fit_qlk(game, demos, settings, rng=rng, max_iter=3)
    return model_from_fit(fit, game, settings, game_config={"n_states": 6}, extra={"seed": 0})


def test_round_trip(tmp_path):
    model = _model()
    path = save_model(tmp_path / "sub" / "model.json", model)
    back = load_model(path)
    assert back.to_dict() == model.to_dict()
    np.testing.assert_array_equal(back.theta, model.theta)
    assert back.settings() == QLKSettings(
        levels=(0, 1), rationality=(1.5, 2.0), smooth=SmoothMax(temperature=0.5)
    )
    assert back.settings(backend="reference").backend == "reference"
    assert len(back.history["objective"]) == 4
    assert back.posteriors.shape == (1, 2, 2)
    assert [p.name for p in path.parent.iterdir()] == ["model.json"]  # no temp files left


def test_bad_files(tmp_path):
    model = _model()
    good = model.to_dict()
    p = tmp_path / "m.json"
    p.write_text('{"schema_version": 1, "weights": [')
    with pytest.raises(ValueError, match=r"m\.json: corrupt JSON at line 1"):
        load_model(p)
    p.write_text(json.dumps({**good, "schema_version": 99}))
    with pytest.raises(ValueError, match=r"m\.json: key 'schema_version': expected 1, got 99"):
        load_model(p)
    missing = dict(good)
    del missing["weights"]
    p.write_text(json.dumps(missing))
    with pytest.raises(ValueError, match=r"m\.json: missing key 'weights'"):
        load_model(p)
    p.write_text(json.dumps({**good, "rationality": [1.0]}))
    with pytest.raises(ValueError, match=r"m\.json: rationality: expected 2"):
        load_model(p)
    p.write_text(json.dumps({**good, "smooth": {"kind": "max"}}))
    with pytest.raises(ValueError, match=r"m\.json: key 'smooth'"):
        load_model(p)
    p.write_text("[1, 2]")
    with pytest.raises(ValueError, match="expected a JSON object"):
        load_model(p)
    with pytest.raises(FileNotFoundError):
        load_model(tmp_path / "absent.json")


def test_model_validation():
    kw = dict(
        algorithm="qlk", game_name="g", game_config={}, weights=((1.0,), (2.0,)),
        rationality=(1.0, 1.0), levels=(0, 1), smooth=SmoothMax(),
    )  # fmt: skip
    LearnedModel(**kw)
    with pytest.raises(ValueError, match="weights: non-finite"):
        LearnedModel(**{**kw, "weights": ((np.nan,), (1.0,))})
    with pytest.raises(ValueError, match="levels"):
        LearnedModel(**{**kw, "levels": (1, 1)})
    with pytest.raises(ValueError, match="posteriors: expected shape"):
        LearnedModel(**{**kw, "posteriors": np.ones((1, 3, 2))})
    with pytest.raises(TypeError, match="game_config: not JSON-serialisable"):
        LearnedModel(**{**kw, "game_config": {"x": object()}})
    with pytest.raises(ValueError, match="schema_version"):
        LearnedModel(**{**kw, "schema_version": SCHEMA_VERSION + 1})
    with pytest.raises(TypeError, match="algorithm"):
        LearnedModel(**{**kw, "algorithm": ""})


def _merge_model_dict(crash_feature):
    """A merge model file's dictionary as :func:`qlk.fit.fit` writes it."""
    import dataclasses

    from qlk.games.merge import small_merge_config

    cfg = dataclasses.asdict(small_merge_config(crash_feature=crash_feature))
    cfg["accelerations"] = list(cfg["accelerations"])
    n_f = 4 if crash_feature else 3
    names = ["progress", "comfort", "safety", "crash"][:n_f]
    return {
        "schema_version": SCHEMA_VERSION, "algorithm": "qlk", "game_name": "merge-small",
        "game_config": cfg,
        "weights": [[0.8, -0.5, -0.7, -9.0][:n_f], [0.6, 0.1, -0.2, -8.0][:n_f]],
        "rationality": [1.0, 1.0], "levels": [0, 1, 2],
        "smooth": {"kind": "lse", "temperature": None, "kappa": 100.0},
        "agent_names": ["car1", "car2"], "feature_names": [names, names],
    }  # fmt: skip


def test_an_old_merge_model_file_without_the_crash_key_means_three_features(tmp_path):
    """Files written before ``crash_feature`` existed have no such key: the 3-feature game."""
    from qlk.games import make_game, make_merge_game
    from qlk.games.merge import small_merge_config

    data = _merge_model_dict(crash_feature=False)
    del data["game_config"]["crash_feature"]  # as written before the option existed
    path = tmp_path / "old.json"
    path.write_text(json.dumps(data))
    model = load_model(path)
    game = make_game(model.game_name, **model.game_config).game
    assert game.n_features == (3, 3)
    old = make_merge_game(small_merge_config()).game
    for a, b in zip(game.features, old.features):
        np.testing.assert_array_equal(a, b)
    h = solve_hierarchy(game, model.theta, model.settings(tol=1e-10), gradients=False)
    assert h.pi[0][1].shape == (game.n_states, game.n_actions[0])


def test_a_crash_model_file_round_trips_with_four_features(tmp_path):
    from qlk.games import make_game

    path = tmp_path / "crash.json"
    path.write_text(json.dumps(_merge_model_dict(crash_feature=True)))
    model = load_model(path)
    assert model.game_config["crash_feature"] is True
    game = make_game(model.game_name, **model.game_config).game
    assert game.n_features == (4, 4)
    assert game.feature_names == tuple(tuple(f) for f in model.feature_names)
    assert save_model(tmp_path / "again.json", model).read_text() == (
        save_model(tmp_path / "twice.json", load_model(tmp_path / "again.json")).read_text()
    )
