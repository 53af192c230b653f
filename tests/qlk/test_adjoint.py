"""The adjoint gradient of the objective against the forward gradient (eq. 2, 6-7)."""

from dataclasses import replace

import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.games.merge import make_merge_game, small_merge_config
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.objective import objective
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import random_game


def _demos(game, theta, settings, rng, n=4, starts=None):
    hier = solve_hierarchy(game, theta, settings, gradients=False)
    demos = []
    for d in range(n):
        levels = rng.choice(settings.levels, size=game.n_agents)
        if starts is None:
            start = int(rng.choice(np.flatnonzero(~game.terminal)))
        else:
            start = int(starts[d])
        demos.append(
            sample_demonstration(game, hier, levels, start=start, max_steps=8, rng=rng)
        )
    return demos


def _compare(game, theta, demos, settings, **kw):
    fwd = objective(game, theta, demos, replace(settings, gradient="forward"), **kw)
    assert fwd.hierarchy.dq is not None  # really the forward recursion
    adj = objective(game, theta, demos, replace(settings, gradient="adjoint"), **kw)
    assert adj.value == fwd.value
    scale = max(1.0, float(np.max(np.abs(fwd.grad))))
    assert np.max(np.abs(adj.grad - fwd.grad)) <= 1e-8 * scale, (adj.grad, fwd.grad)
    assert adj.hierarchy.dq is None  # the adjoint never forms dq[s, a, w]
    return fwd, adj


@pytest.mark.parametrize("rationality", [1.3, (1.0, 2.0)])
@pytest.mark.parametrize("backend", ["reference", "fast"])
def test_random_game_matches_forward_gradient(rationality, backend):
    rng = np.random.default_rng(21)
    game = random_game(rng, n_states=14, n_actions=(3, 2), n_terminal=2)
    theta = rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), rationality=rationality, tol=1e-12, backend=backend)
    demos = _demos(game, theta, settings, rng)
    _compare(game, theta + 0.3 * rng.normal(size=theta.size), demos, settings)


def test_three_agents_and_fixed_levels():
    rng = np.random.default_rng(4)
    game = random_game(rng, n_states=10, n_actions=(2, 3, 2), n_terminal=1)
    theta = rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), tol=1e-12, backend="fast")
    demos = _demos(game, theta, settings, rng, n=3)
    _compare(game, theta, demos, settings)
    _compare(game, theta, demos, settings, fixed_levels=(1, 2, 0))


@pytest.mark.parametrize("crash_feature", [False, True])
def test_merge_grid_ordered_adjoint(crash_feature):
    rng = np.random.default_rng(8)
    mg = make_merge_game(small_merge_config(crash_feature=crash_feature))
    game = mg.game
    w = [1.0, -0.5, 1.0, -2.0] if crash_feature else [1.0, -0.5, 1.0]
    theta = np.array(w + w)
    settings = QLKSettings(levels=(0, 1, 2), tol=1e-12, backend="fast")
    free = np.flatnonzero(~game.terminal)
    demos = _demos(game, theta, settings, rng, n=5, starts=rng.choice(free, size=5))
    fwd, adj = _compare(game, 1.1 * theta, demos, settings)
    assert np.max(np.abs(fwd.grad)) > 1e-3  # a non-trivial gradient


def test_pnorm_matches_forward_gradient():
    rng = np.random.default_rng(13)
    game = random_game(rng, n_states=12, n_actions=(3, 2), n_terminal=2, positive=True)
    theta = rng.uniform(0.5, 1.5, size=game.n_weights)
    smooth = SmoothMax("pnorm", kappa=60.0)
    settings = QLKSettings(levels=(0, 1, 2), smooth=smooth, tol=1e-12, backend="fast")
    demos = _demos(game, theta, settings, rng)
    _compare(game, 0.9 * theta, demos, settings)


def test_no_gradient_passthrough():
    rng = np.random.default_rng(2)
    game = random_game(rng, n_states=8)
    theta = rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1), tol=1e-12)
    demos = _demos(game, theta, settings, rng, n=2)
    settings = replace(settings, gradient="adjoint")
    res = objective(game, theta, demos, settings, gradients=False)
    assert res.grad is None
    with pytest.raises(ValueError, match="demos"):
        objective(game, theta, [], settings)
