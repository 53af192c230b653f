import numpy as np
import pytest

from qlk.baselines.lf import lf_objective, merge_leader, pacman_leader
from qlk.demonstration import Demonstration, sample_demonstration
from qlk.games import make_game
from qlk.hierarchy import QLKSettings, solve_hierarchy

TINY = """\
#####
#P.G#
# # #
#. .#
#####
"""


def _demos(game, theta, starts, rng, levels=(1, 0), steps=8):
    st = QLKSettings(levels=(0, 1, 2), rationality=2.0)
    h = solve_hierarchy(game, theta, st, gradients=False)
    return [
        sample_demonstration(game, h, levels, start=int(s), max_steps=steps, rng=rng)
        for s in starts
    ]


def _fd_check(game, demos, leaders, theta, settings):
    res = lf_objective(game, theta, demos, leaders, settings)
    eps = 1e-5
    fd = np.zeros_like(theta)
    for w in range(theta.size):
        e = np.zeros_like(theta)
        e[w] = eps
        fp = lf_objective(game, theta + e, demos, leaders, settings, gradients=False).value
        fm = lf_objective(game, theta - e, demos, leaders, settings, gradients=False).value
        fd[w] = (fp - fm) / (2 * eps)
    err = np.max(np.abs(res.grad - fd)) / max(np.max(np.abs(fd)), 1e-12)
    return res, err


def test_lf_gradient_pacman_finite_differences():
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    game = pg.game
    rng = np.random.default_rng(0)
    theta_true = np.array([1.0, 1.0, 1.0, 1.0, -1.0, 1.0])
    demos = _demos(game, theta_true, [pg.initial_state] * 4, rng)
    settings = QLKSettings(rationality=2.0, tol=1e-13)
    theta = rng.standard_normal(6)
    res, err = _fd_check(game, demos, [pacman_leader()] * 4, theta, settings)
    assert res.loglik.shape == (4, 2)
    assert np.all(res.loglik <= 0)
    assert err <= 1e-6


def test_lf_gradient_merge_finite_differences():
    mg = make_game("merge-small", gamma=0.8)
    game, grid = mg.game, mg.grid
    rng = np.random.default_rng(1)
    theta_true = np.array([1.0, -0.5, 1.0, 1.0, -0.5, 1.0])
    starts = [int(grid.cell_index(0, 0, 2, 1, 1)), int(grid.cell_index(2, 0, 0, 1, 1))]
    demos = _demos(game, theta_true, starts, rng)
    leaders = []
    for d in demos:
        x1, _, x2, _, _ = grid.decode(d.states[0])
        leaders.append(merge_leader(float(x1), float(x2)))
    assert leaders == [1, 0]
    settings = QLKSettings(rationality=(2.0, 3.0), tol=1e-13)
    res, err = _fd_check(game, demos, leaders, rng.standard_normal(6), settings)
    assert err <= 1e-6


def test_lf_follower_replays_the_leader():
    # A follower's likelihood must not depend on the leader's weights, and vice versa.
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    game = pg.game
    rng = np.random.default_rng(2)
    demos = _demos(game, np.ones(6), [pg.initial_state] * 3, rng)
    st = QLKSettings(rationality=2.0)
    a = lf_objective(game, np.array([1.0, 2, 3, 4, 5, 6]), demos, [0] * 3, st)
    b = lf_objective(game, np.array([1.0, 2, 3, -4, 0, 1]), demos, [0] * 3, st)
    assert np.allclose(a.loglik[:, 0], b.loglik[:, 0])
    assert not np.allclose(a.loglik[:, 1], b.loglik[:, 1])
    assert np.all(a.grad[3:] != 0) and np.all(b.grad[:3] == a.grad[:3])


def test_lf_bad_input():
    pg = make_game("pacman", layout=TINY)
    game = pg.game
    demo = Demonstration(states=np.array([pg.initial_state]), actions=np.zeros((0, 2), int))
    st = QLKSettings()
    with pytest.raises(ValueError, match="leaders"):
        lf_objective(game, np.ones(6), [demo], [0, 1], st)
    with pytest.raises(ValueError, match=r"leaders\[0\] = 5"):
        lf_objective(game, np.ones(6), [demo], [5], st)
    with pytest.raises(ValueError, match="demos"):
        lf_objective(game, np.ones(6), [], [], st)


def test_lf_extreme_weights_stay_finite():
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    game = pg.game
    rng = np.random.default_rng(3)
    demos = _demos(game, np.ones(6), [pg.initial_state] * 3, rng)
    res = lf_objective(game, 300.0 * rng.standard_normal(6), demos, [0] * 3,
                       QLKSettings(rationality=5.0))
    assert np.isfinite(res.value) and np.all(np.isfinite(res.grad))
