import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.learner import fit_qlk, normalize_weights
from qlk.metrics import log_likelihood, mean_step_loglik, weight_correlation
from qlk.objective import objective
from tests.qlk.helpers import random_game


def _setup(seed=1, n_demos=30, steps=40):
    rng = np.random.default_rng(seed)
    game = random_game(
        rng, n_states=12, n_actions=(3, 3), n_features=(4, 4), n_terminal=1, gamma=0.8
    )
    true = rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), rationality=1.0, tol=1e-8)
    h = solve_hierarchy(game, true, settings, gradients=False)
    starts = np.flatnonzero(~game.terminal)
    demos = [
        sample_demonstration(
            game, h, tuple(int(k) for k in rng.integers(0, 3, 2)),
            start=int(rng.choice(starts)), max_steps=steps, rng=rng,
        )
        for _ in range(n_demos)
    ]  # fmt: skip
    return game, true, settings, demos


@pytest.mark.parametrize("method", ["gd", "lbfgs"])
def test_learning_recovers_known_weights(method):
    game, true, settings, demos = _setup()
    fit = fit_qlk(
        game, demos, settings, rng=np.random.default_rng(7), learning_rate=2.0,
        max_iter=300, method=method, tol_obj=1e-7,
    )  # fmt: skip
    corr = weight_correlation(fit.weights, game.split_weights(true))
    assert corr.pearson_all > 0.95, corr
    assert min(corr.pearson) > 0.95, corr
    assert fit.converged, fit.reason
    hist = fit.history
    assert hist.objective[-1] > hist.objective[0]
    assert hist.weights.shape == (len(hist), game.n_weights)
    assert hist.posteriors.shape == (len(hist), len(demos), 2, 3)
    for w in fit.normalized_weights:
        np.testing.assert_allclose(np.linalg.norm(w), 1.0)
    if method == "gd":
        # accepted gd steps never decrease the regularised objective
        f = np.array([r.regularised for r in hist.records])
        assert np.all(np.diff(f) >= -1e-12 * np.abs(f[:-1]).clip(1.0))


def test_same_seed_identical_history_and_callback():
    game, _, settings, demos = _setup(n_demos=6, steps=15)
    seen = []
    runs = [
        fit_qlk(
            game, demos, settings, rng=np.random.default_rng(3), max_iter=15, callback=seen.append
        )  # fmt: skip
        for _ in range(2)
    ]
    a, b = (r.history for r in runs)
    assert len(a) == len(b) and len(seen) == len(a) + len(b)
    for ra, rb in zip(a.records, b.records):
        assert ra.objective == rb.objective
        assert ra.theta.tobytes() == rb.theta.tobytes()
        assert ra.posterior.tobytes() == rb.posterior.tobytes()
    other = fit_qlk(game, demos, settings, rng=np.random.default_rng(4), max_iter=2)
    assert other.history.records[0].theta.tobytes() != a.records[0].theta.tobytes()


def test_l2_and_stopping_and_fixed_levels():
    game, _, settings, demos = _setup(n_demos=6, steps=15)
    init = np.ones(game.n_weights)
    strong = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), init=init,
                     l2=10.0, max_iter=30, learning_rate=0.05)  # fmt: skip
    weak = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), init=init,
                   l2=0.0, max_iter=30, learning_rate=0.05)  # fmt: skip
    assert np.linalg.norm(strong.theta) < 0.5 * np.linalg.norm(weak.theta)
    capped = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), max_iter=3)
    assert capped.reason == "max_iter" and not capped.converged and len(capped.history) == 4
    loose = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), tol_grad=1e9)
    assert loose.reason == "grad" and len(loose.history) == 1
    fixed = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), max_iter=3,
                    fixed_levels=(1, 1))  # fmt: skip
    assert fixed.levels == (1,)


def test_learner_input_errors():
    game, _, settings, demos = _setup(n_demos=2, steps=5)
    rng = np.random.default_rng(0)
    with pytest.raises(ValueError, match="learning_rate"):
        fit_qlk(game, demos, settings, rng=rng, learning_rate=0.0)
    with pytest.raises(ValueError, match="l2"):
        fit_qlk(game, demos, settings, rng=rng, l2=-1.0)
    with pytest.raises(ValueError, match="method"):
        fit_qlk(game, demos, settings, rng=rng, method="adam")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="weights: expected shape"):
        fit_qlk(game, demos, settings, rng=rng, init=[1.0])
    with pytest.raises(ValueError, match="demos: expected at least one"):
        fit_qlk(game, [], settings, rng=rng)


def test_metrics():
    c = weight_correlation([[1, 2, 3], [3, 1, 2]], [[2, 4, 7], [30, 10, 20]])
    assert c.spearman == (1.0, 1.0)
    np.testing.assert_allclose(c.pearson[1], 1.0)
    assert 0.0 < c.pearson_all < 1.0
    assert np.isnan(weight_correlation([[1.0], [1.0]], [[2.0], [3.0]]).pearson[0])
    with pytest.raises(ValueError, match="learned\\[1\\]: shape"):
        weight_correlation([[1, 2], [1, 2]], [[1, 2], [1, 2, 3]])
    game, true, settings, demos = _setup(n_demos=3, steps=10)
    h = solve_hierarchy(game, true, settings, gradients=False)
    ll = log_likelihood(h, demos, (1, 2))
    res = objective(game, true, demos, settings, fixed_levels=(1, 2), gradients=False)
    np.testing.assert_allclose(ll, res.value, rtol=1e-12)
    assert mean_step_loglik(ll, demos) == ll / sum(d.n_steps for d in demos)
    nw = normalize_weights(game, np.concatenate([np.zeros(4), np.ones(4)]))
    assert np.all(nw[0] == 0) and np.isclose(np.linalg.norm(nw[1]), 1.0)


@pytest.mark.parametrize("method", ["gd", "lbfgs"])
def test_maximize_generic_objective(method):
    from qlk.learner import maximize

    c = np.array([1.0, -2.0, 0.5])

    def evaluate(x):
        if method == "gd" and abs(x[0]) > 5:  # outside the "domain": a failed step
            raise ValueError("domain")
        j = -10.0 * float((x - c) @ (x - c))
        return j, -20.0 * (x - c), j, np.zeros((1, 2, 1))

    records, converged, reason = maximize(
        evaluate, np.array([4.0, 0.0, 0.0]), n_transitions=10, learning_rate=3.0,
        max_iter=200, tol_grad=1e-9, tol_obj=0.0, method=method,
    )  # fmt: skip
    assert converged and reason == "grad", reason
    np.testing.assert_allclose(records[-1].theta, c, atol=1e-8)
    if method == "gd":
        # step 1 leaves the domain, step 2 lowers F: both rejected, the rate halved each time
        assert [r.learning_rate for r in records[:4]] == [3.0, 1.5, 0.75, 0.75]
        np.testing.assert_array_equal(records[2].theta, records[0].theta)
