import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.fit import ALGORITHMS, default_leaders, fit, game_config
from qlk.games import make_game
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.model import load_model, save_model

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""


@pytest.fixture(scope="module")
def setup():
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    settings = QLKSettings(levels=(0, 1, 2), rationality=2.0, tol=1e-9)
    theta = np.array([1.0, 2.0, 3.0, 3.0, -1.0, 1.0])
    h = solve_hierarchy(pg.game, theta, settings, gradients=False)
    rng = np.random.default_rng(0)
    demos = [
        sample_demonstration(pg.game, h, (k % 3, (k + 1) % 3), start=pg.initial_state,
                             max_steps=10, rng=rng)
        for k in range(6)
    ]
    return pg, settings, demos


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_fit_improves_objective_and_records_history(setup, algorithm, tmp_path):
    pg, settings, demos = setup
    seen = []
    model = fit(algorithm, pg, demos, rng=np.random.default_rng(1), settings=settings,
                max_iter=5, callback=seen.append)
    hist = model.history
    assert set(hist) == {"objective", "regularised", "marginal_loglik", "grad_norm", "weights"}
    assert len(hist["objective"]) == len(seen) >= 2
    assert hist["regularised"][-1] > hist["regularised"][0]
    assert np.allclose(hist["weights"][-1], model.theta)
    assert model.algorithm == {"qlk": "qlk", "pr2": "pr2-maxent", "lf": "lf-maxent"}[algorithm]
    path = save_model(tmp_path / "m.json", model)
    back = load_model(path)
    assert back.weights == model.weights and back.algorithm == model.algorithm
    rebuilt = make_game(back.game_name, **back.game_config)
    assert np.array_equal(rebuilt.game.next_state, pg.game.next_state)


def test_fit_same_seed_same_history(setup):
    pg, settings, demos = setup
    a = fit("lf", pg, demos, rng=np.random.default_rng(3), settings=settings, max_iter=3)
    b = fit("lf", pg, demos, rng=np.random.default_rng(3), settings=settings, max_iter=3)
    assert a.history == b.history


def test_fit_gd_matches_rules(setup):
    pg, settings, demos = setup
    m = fit("lf", pg, demos, rng=np.random.default_rng(4), settings=settings, max_iter=4,
            method="gd", learning_rate=0.5)
    f = m.history["regularised"]
    assert all(b >= a - 1e-12 for a, b in zip(f, f[1:]))


def test_pr2_is_level_one(setup):
    pg, settings, demos = setup
    m = fit("pr2", pg, demos, rng=np.random.default_rng(5), settings=settings, max_iter=1)
    assert m.levels == (1,)
    assert np.all(m.posteriors[..., 0] == 1.0)


def test_default_leaders_merge():
    mg = make_game("merge-small")
    g = mg.grid
    from qlk.demonstration import Demonstration

    d1 = Demonstration(states=np.array([int(g.cell_index(5, 0, 2, 1, 1))]),
                       actions=np.zeros((0, 2), int))
    d2 = Demonstration(states=np.array([int(g.cell_index(2, 0, 5, 1, 1))]),
                       actions=np.zeros((0, 2), int))
    assert default_leaders(mg, [d1, d2]) == [0, 1]
    assert game_config(mg)["n_x1"] == 10
    with pytest.raises(ValueError, match="leaders"):
        default_leaders(mg.game, [d1])


def test_fit_bad_input(setup):
    pg, settings, demos = setup
    with pytest.raises(ValueError, match="algorithm"):
        fit("maxent", pg, demos, rng=np.random.default_rng(0))
    with pytest.raises(ValueError, match="method"):
        fit("lf", pg, demos, rng=np.random.default_rng(0), method="adam")  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="game"):
        fit("lf", "pacman", demos, rng=np.random.default_rng(0))  # type: ignore[arg-type]


@pytest.mark.parametrize(("algorithm", "method"),
                         [("qlk", "lbfgs"), ("qlk", "gd"), ("pr2", "lbfgs"), ("lf", "lbfgs")])
def test_a_fixed_crash_weight_is_held_by_every_algorithm(algorithm, method):
    """``MergeConfig.crash_weight``: both crash weights stay at their value, the rest learn."""
    from qlk.games.merge import fixed_weights, make_merge_game, small_merge_config
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    mg = make_merge_game(small_merge_config(crash_feature=True, crash_weight=-10.0))
    assert fixed_weights(mg.config) == {3: -10.0, 7: -10.0}
    assert fixed_weights(small_merge_config(crash_feature=True)) == {}  # learned
    game = mg.game
    theta = np.array([1.0, -0.5, 1.0, -10.0, 1.0, -0.5, 1.0, -10.0])
    h = solve_hierarchy(game, theta, QLKSettings(), gradients=False)
    rng = np.random.default_rng(0)
    free = np.flatnonzero(~game.terminal)
    demos = [sample_demonstration(game, h, (1, 1), start=int(rng.choice(free)), max_steps=8,
                                  rng=rng) for _ in range(4)]  # fmt: skip
    model = fit(algorithm, mg, demos, rng=rng, max_iter=4, init=np.zeros(8), method=method)
    hist = np.array(model.history["weights"])
    assert np.all(hist[:, [3, 7]] == -10.0)  # held from the first iteration on
    assert np.max(np.abs(hist[-1, [0, 1, 2, 4, 5, 6]])) > 1e-3  # the others moved from 0
    assert [w[3] for w in model.weights] == [-10.0, -10.0]
