"""Central finite-difference checks of the core's exact gradients on both paper games."""

import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.games import make_game
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.objective import objective

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""
EPS = 1e-5


def _games():
    pac = make_game("pacman", layout=TINY, gamma=0.8)
    merge = make_game(
        "merge-small", n_x1=6, n_x2=6, x1_min=-6.0, x2_min=-6.0, gamma=0.8
    )
    crash = make_game(
        "merge-small", n_x1=6, n_x2=6, x1_min=-6.0, x2_min=-6.0, gamma=0.8, crash_feature=True
    )
    return {
        "merge-crash": (  # the crash feature (a price per failure state) on
            crash,
            [int(crash.grid.cell_index(0, 0, 1, 1, 1)), int(crash.grid.cell_index(1, 0, 0, 2, 1))],
            np.array([2.0, -1.0, 3.0, -1.5, 1.0, -2.0, 3.0, -0.5]),
        ),
        "pacman": (pac, [pac.initial_state] * 3, np.array([1.0, 2.0, 3.0, 3.0, -1.0, 1.0])),
        "merge": (
            merge,
            [int(merge.grid.cell_index(0, 0, 1, 1, 1)), int(merge.grid.cell_index(1, 0, 0, 2, 1))],
            np.array([2.0, -1.0, 3.0, 1.0, -2.0, 3.0]),
        ),
    }


@pytest.mark.parametrize("name", ["pacman", "merge", "merge-crash"])
@pytest.mark.parametrize("fixed", [None, (1, 1)])
def test_objective_gradient_matches_central_differences(name, fixed):
    wrapper, starts, theta_true = _games()[name]
    game = wrapper.game
    settings = QLKSettings(levels=(0, 1, 2), rationality=(2.0, 3.0), tol=1e-13)
    h = solve_hierarchy(game, theta_true, settings, gradients=False)
    rng = np.random.default_rng(0)
    demos = [
        sample_demonstration(game, h, (k % 3, (k + 2) % 3), start=s, max_steps=6, rng=rng)
        for k, s in enumerate(starts)
    ]
    n_w = theta_true.size
    assert n_w == game.n_weights
    theta = theta_true + 0.3 * rng.standard_normal(n_w)
    res = objective(game, theta, demos, settings, fixed_levels=fixed)
    fd = np.zeros(n_w)
    for w in range(n_w):
        e = np.zeros(n_w)
        e[w] = EPS
        fp = objective(game, theta + e, demos, settings, gradients=False, fixed_levels=fixed)
        fm = objective(game, theta - e, demos, settings, gradients=False, fixed_levels=fixed)
        fd[w] = (fp.value - fm.value) / (2 * EPS)
    rel = np.max(np.abs(res.grad - fd)) / np.max(np.abs(fd))
    assert np.max(np.abs(fd)) > 1e-3  # a gradient that is not trivially zero
    if name == "merge-crash":  # the crash prices' own components are checked, not only small
        assert np.all(np.abs(fd[[3, 7]]) > 1e-3)
    assert rel <= 1e-6


@pytest.mark.parametrize("name", ["pacman", "merge", "merge-crash"])
def test_policy_gradient_matches_central_differences(name):
    wrapper, _, theta = _games()[name]
    game = wrapper.game
    settings = QLKSettings(levels=(0, 1, 2), rationality=2.0, tol=1e-13)
    h = solve_hierarchy(game, theta, settings)
    for w in range(theta.size):
        e = np.zeros(theta.size)
        e[w] = EPS
        hp = solve_hierarchy(game, theta + e, settings, gradients=False)
        hm = solve_hierarchy(game, theta - e, settings, gradients=False)
        for i in range(2):
            for k in range(3):
                fd = (hp.pi[i][k] - hm.pi[i][k]) / (2 * EPS)
                an = h.dpi[i][k][:, :, w]
                scale = max(np.max(np.abs(fd)), 1e-3)
                assert np.max(np.abs(an - fd)) / scale <= 1e-6
