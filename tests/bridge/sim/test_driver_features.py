"""Driver models and the merge game's features: 3-feature files, the crash feature, mismatches."""

from __future__ import annotations

import numpy as np
import pytest

from bridge.sim.drivers import load_driver_model
from tests.bridge.sim.conftest import write_model as _write


@pytest.mark.parametrize("algorithm", ["qlk", "lf-maxent"])
def test_an_old_three_feature_model_drives_the_three_feature_game(tmp_path, algorithm):
    w3 = [[0.8, -0.5, -0.7], [0.6, 0.1, -0.2]]
    old = load_driver_model(_write(tmp_path / "old.json", crash_feature=False, weights=w3,
                                   algorithm=algorithm, drop_key=True))  # fmt: skip
    assert old.merge.game.n_features == (3, 3) and old.merge.config.crash_feature is False
    # the same drivers on the crash grid with a zero crash weight
    zero = load_driver_model(_write(tmp_path / "zero.json", crash_feature=True,
                                    weights=[w + [0.0] for w in w3], algorithm=algorithm))
    assert zero.merge.game.n_features == (4, 4)
    if algorithm == "qlk":
        for i in range(2):
            for k in range(3):
                np.testing.assert_allclose(old.hierarchy.pi[i][k], zero.hierarchy.pi[i][k],
                                           atol=1e-9)  # fmt: skip


def test_weights_that_do_not_match_the_games_features_are_refused(tmp_path):
    path = _write(tmp_path / "bad.json", crash_feature=True, weights=[[0.8, -0.5, -0.7]] * 2)
    with pytest.raises(ValueError, match=r"bad\.json: weights of car1: expected the features "
                                         r"progress, comfort, safety, crash"):
        load_driver_model(path)
