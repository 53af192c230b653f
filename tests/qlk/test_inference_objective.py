import numpy as np
import pytest

from qlk.demonstration import Demonstration, sample_demonstration
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.inference import level_posterior, resolve_prior
from qlk.objective import objective
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import central_diff, max_rel_error, random_game


def _demos(game, h, rng, n=3, steps=12, levels=None):
    starts = np.flatnonzero(~game.terminal)
    out = []
    for d in range(n):
        lv = levels if levels is not None else tuple(int(x) for x in rng.integers(0, 3, 2))
        out.append(
            sample_demonstration(
                game, h, lv, start=int(starts[d % starts.size]), max_steps=steps, rng=rng
            )
        )
    return out


def test_posterior_is_recursive_bayes():
    rng = np.random.default_rng(20)
    game = random_game(rng, n_states=6, n_actions=(3, 2), n_terminal=0)
    h = solve_hierarchy(game, rng.normal(size=game.n_weights), QLKSettings())
    demo = _demos(game, h, rng, n=1, steps=15)[0]
    prior = np.array([0.2, 0.3, 0.5])
    lp = level_posterior(h, demo, levels=(0, 1, 2), prior=prior)
    p = np.tile(prior, (2, 1))
    np.testing.assert_allclose(lp.posterior[0], p)
    np.testing.assert_allclose(lp.dposterior[0], 0.0)
    for t in range(demo.n_steps):
        s = demo.states[t]
        for i in range(2):
            like = np.array([h.pi[i][k][s, demo.actions[t, i]] for k in range(3)])
            p[i] = like * p[i] / np.sum(like * p[i])
        np.testing.assert_allclose(lp.posterior[t + 1], p, rtol=1e-12)
    np.testing.assert_allclose(lp.posterior.sum(axis=2), 1.0)


@pytest.mark.parametrize("kind", ["lse", "pnorm"])
def test_posterior_and_objective_gradients(kind):
    rng = np.random.default_rng(21)
    pos = kind == "pnorm"
    game = random_game(rng, n_states=6, n_actions=(2, 3), n_terminal=1, gamma=0.7, positive=pos)
    smooth = SmoothMax("pnorm", kappa=30.0) if pos else SmoothMax("lse")
    settings = QLKSettings(levels=(0, 1, 2), rationality=1.5, smooth=smooth, tol=1e-13)
    theta = rng.uniform(0.3, 1.0, game.n_weights) if pos else rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, settings)
    demos = _demos(game, h, rng)
    prior = np.array([[0.5, 0.3, 0.2], [0.2, 0.4, 0.4]])

    lp = level_posterior(h, demos[0], levels=(0, 1, 2), prior=prior)
    num = central_diff(
        lambda t: (
            level_posterior(
                solve_hierarchy(game, t, settings, gradients=False),
                demos[0],
                levels=(0, 1, 2),
                prior=prior,
                gradients=False,
            ).posterior
        ),
        theta,
    )
    assert max_rel_error(lp.dposterior, num) <= 1e-6

    res = objective(game, theta, demos, settings, prior=prior)
    num = central_diff(
        lambda t: np.array(objective(game, t, demos, settings, prior=prior, gradients=False).value),
        theta,
    )
    assert max_rel_error(res.grad, num) <= 1e-6
    assert res.posterior.shape == (3, 2, 3) and res.loglik.shape == (3, 2, 3)
    np.testing.assert_allclose(res.value, np.sum(res.posterior * res.loglik))
    # sum_k post_k L_k = log Z + KL(post || prior): marginal = value - sum of KLs
    kl = np.sum(res.posterior * (np.log(res.posterior) - np.log(prior)[None]))
    np.testing.assert_allclose(res.marginal_loglik, res.value - kl, rtol=1e-12)
    assert kl > 0


def test_fixed_levels_is_plain_loglik_with_gradient():
    rng = np.random.default_rng(22)
    game = random_game(rng, n_states=6, n_actions=(2, 3), n_terminal=1)
    settings = QLKSettings(rationality=2.0, tol=1e-13)
    theta = rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, settings)
    demos = _demos(game, h, rng, levels=(1, 1))
    res = objective(game, theta, demos, settings, fixed_levels=(1, 1))
    manual = sum(
        np.log(h.pi[i][1][d.states[:-1], d.actions[:, i]]).sum() for d in demos for i in range(2)
    )
    np.testing.assert_allclose(res.value, manual, rtol=1e-12)
    assert res.marginal_loglik == res.value and res.levels == (1,)
    np.testing.assert_array_equal(res.posterior, 1.0)
    num = central_diff(
        lambda t: np.array(
            objective(game, t, demos, settings, fixed_levels=(1, 1), gradients=False).value
        ),
        theta,
    )
    assert max_rel_error(res.grad, num) <= 1e-6
    mixed = objective(game, theta, demos, settings, fixed_levels=(2, 0))
    assert mixed.levels == (0, 2)
    with pytest.raises(ValueError, match="fixed_levels: expected 2 non-negative"):
        objective(game, theta, demos, settings, fixed_levels=(1,))


def test_posterior_converges_to_generating_level():
    rng = np.random.default_rng(23)
    game = random_game(rng, n_states=10, n_actions=(3, 3), n_terminal=0, gamma=0.8)
    theta = 2.0 * rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), rationality=1.0)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    for true in [(0, 2), (1, 0), (2, 1)]:
        demo = sample_demonstration(game, h, true, start=0, max_steps=2000, rng=rng)
        lp = level_posterior(h, demo, levels=(0, 1, 2), gradients=False)
        for i in range(2):
            assert lp.final[i, true[i]] > 0.99, (true, lp.final)


def test_input_errors():
    rng = np.random.default_rng(24)
    game = random_game(rng, n_states=5, n_actions=(2, 2))
    settings = QLKSettings()
    theta = rng.normal(size=game.n_weights)
    with pytest.raises(ValueError, match="prior: expected shape"):
        resolve_prior([0.5, 0.5], 2, 3)
    with pytest.raises(ValueError, match="prior: each row must sum to 1"):
        resolve_prior([0.5, 0.6, 0.1], 2, 3)
    with pytest.raises(ValueError, match="prior: expected strictly positive"):
        resolve_prior([1.0, 0.0, 0.0], 2, 3)
    with pytest.raises(ValueError, match="demos: expected at least one"):
        objective(game, theta, [], settings)
    bad = Demonstration(states=[0, 0], actions=[[0, 5]], name="bad")
    with pytest.raises(ValueError, match="demos\\[0\\]: demonstration 'bad': step 0"):
        objective(game, theta, [bad], settings)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    ok = Demonstration(states=[0], actions=np.zeros((0, 2), int))
    with pytest.raises(ValueError, match="levels: level 3 is not solved"):
        level_posterior(h, ok, levels=(0, 3))
    with pytest.raises(ValueError, match="solved without gradients"):
        level_posterior(h, ok, levels=(0, 1))


def test_loglik_is_finite_where_pi_underflows():
    rng = np.random.default_rng(25)
    game = random_game(rng, n_states=5, n_actions=(2, 2), n_terminal=0)
    theta = 5.0 * rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, QLKSettings(levels=(0, 1), rationality=2000.0))
    q = h.q[0][0]
    s = int(np.argmax(np.abs(q[:, 0] - q[:, 1])))
    worst = int(np.argmin(q[s]))
    assert h.pi[0][0][s, worst] == 0.0  # underflow in the policy itself
    a1 = 0
    demo = Demonstration(states=[s, int(game.next_state[s, worst, a1])], actions=[[worst, a1]])
    lp = level_posterior(h, demo, levels=(0, 1))
    expected = 2000.0 * (q[s, worst] - q[s].max()) - np.log(
        np.exp(2000.0 * (q[s] - q[s].max())).sum()
    )
    np.testing.assert_allclose(lp.loglik[0, 0], expected, rtol=1e-12)
    assert np.all(np.isfinite(lp.posterior)) and np.all(np.isfinite(lp.dposterior))
