"""The level recursions in logs: path enumeration on a tiny game, and extreme weights."""

import itertools

import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.inference import step_logliks
from qlk.level_dynamics import hmm_terms, markov_level_posterior, switch_matrix
from qlk.objective import objective
from tests.qlk.helpers import central_diff, max_rel_error, random_game

LEVELS = (0, 1, 2)
LOG_MAX = float(np.log(np.finfo(np.float64).max))


def _tiny_game(scale):
    """A 6-state random game, its weights times ``scale`` and three 5-step demonstrations.

    The demonstrations are drawn at the unscaled weights with levels that change, so at
    ``scale = 1e3`` many of their actions have probabilities far below the float range
    under some levels (log-likelihoods of -1e2 to -1e4).
    """
    rng = np.random.default_rng(1)
    game = random_game(rng, n_states=6, n_actions=(2, 3), n_terminal=0)
    settings = QLKSettings(levels=LEVELS, rationality=1.5, tol=1e-13, backend="reference")
    theta = rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    demos = [
        sample_demonstration(game, h, (k % 3, (k + 1) % 3), start=k, max_steps=5,
                             rng=rng, level_switch=0.4, level_set=LEVELS)
        for k in range(3)
    ]  # fmt: skip
    return game, settings, theta * scale, demos


def _saturate(log_size, sign=1.0):
    return sign * np.exp(np.minimum(log_size, LOG_MAX))


def _enumerate(ll, a, p0):
    """Every level path of one agent (``ll[t, k]``): the terms of ``hmm_terms`` by brute force.

    Path weights and the transition derivatives are summed in logs; a derivative in an
    entry that is 0 sums the paths that use it once, with that factor left out.
    """
    n_t, n_k = ll.shape
    with np.errstate(divide="ignore"):
        la = np.log(a)
    paths = list(itertools.product(range(n_k), repeat=n_t))
    steps = np.arange(n_t)
    score = np.array([ll[steps, list(p)].sum() for p in paths])  # S(path)
    moves = [list(zip(p[:-1], p[1:], strict=True)) for p in paths]
    logw = np.array(
        [np.log(p0[p[0]]) + sum(la[m] for m in mv) for p, mv in zip(paths, moves, strict=True)]
    )
    logw = logw + score
    marginal = np.logaddexp.reduce(logw)
    q = np.exp(logw - marginal)
    expected = float(q @ score)
    gamma = np.zeros((n_t, n_k))
    for qq, p in zip(q, paths, strict=True):
        gamma[steps, list(p)] += qq
    # dE/dl_t(k) = E_q[1(k_t = k) (1 + S - E S)]
    dl = np.zeros((n_t, n_k))
    for qq, p, s in zip(q, paths, score, strict=True):
        dl[steps, list(p)] += qq * (1.0 + s - expected)
    terms = {m: ([], []) for m in itertools.product(range(n_k), repeat=2)}
    for p, mv, s in zip(paths, moves, score, strict=True):
        base = np.log(p0[p[0]]) + s - marginal
        for j, m in enumerate(mv):
            rest = sum(la[o] for jj, o in enumerate(mv) if jj != j)
            if np.isfinite(rest):
                terms[m][0].append(base + rest)
                terms[m][1].append(s - expected)
    dm, de = np.zeros((n_k, n_k)), np.zeros((n_k, n_k))
    for m, (logs, centred) in terms.items():
        if logs:
            top = max(logs)
            r = np.exp(np.array(logs) - top)
            dm[m] = _saturate(top + np.log(r.sum()))
            tot = float(r @ np.array(centred))
            de[m] = _saturate(top + np.log(abs(tot)), np.sign(tot)) if tot else 0.0
    return marginal, gamma, expected, dl, dm, de


@pytest.mark.parametrize("scale", [1.0, 1e3])
@pytest.mark.parametrize("rho", [(0.0, 0.0), (0.1, 0.1), (0.02, 0.5)])
def test_the_recursions_match_level_path_enumeration_on_a_tiny_game(scale, rho):
    game, settings, theta, demos = _tiny_game(scale)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    a = switch_matrix(rho, len(LEVELS))
    prior = np.array([[0.5, 0.3, 0.2], [0.2, 0.2, 0.6]])
    for demo in demos:
        ll, _ = step_logliks(h, demo, LEVELS, gradients=False)
        terms = hmm_terms(ll, a, prior)
        size = max(1.0, float(np.abs(ll).sum(axis=(0, 2)).max()))  # rounding grows with |S|
        for i in range(2):
            m, g, e, dl, dm, de = _enumerate(ll[:, i], a[i], prior[i])
            assert terms.marginal[i] == pytest.approx(m, rel=1e-12, abs=1e-12 * size)
            np.testing.assert_allclose(terms.smoothed[:, i], g, rtol=0, atol=1e-12)
            assert terms.expected[i] == pytest.approx(e, rel=0, abs=1e-12 * size)
            np.testing.assert_allclose(terms.dexpected_dl[:, i], dl, rtol=0, atol=1e-12 * size)
            np.testing.assert_allclose(terms.dmarginal_da[i], dm, rtol=1e-11, atol=1e-12)
            np.testing.assert_allclose(terms.dexpected_da[i], de, rtol=0,
                                       atol=1e-12 * size * max(1.0, np.abs(dm).max()))  # fmt: skip


def test_extreme_weights_give_finite_posteriors_likelihoods_and_gradients():
    game, settings, theta, demos = _tiny_game(1e3)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    for demo in demos:  # a level ruled out at one step (its odds underflow) leads at another
        ll, _ = step_logliks(h, demo, LEVELS, gradients=False)
        odds = ll - ll.max(axis=2, keepdims=True)
        assert (np.exp(odds) == 0).any() and (odds == 0).sum(axis=0).min() >= 1
    fixed = objective(game, theta, demos, settings)
    for rho in (0.0, 1e-300, 0.1):
        for criterion in ("expected", "marginal"):
            res = objective(game, theta, demos, settings, level_switch=rho, criterion=criterion)
            assert np.isfinite(res.value) and np.isfinite(res.marginal_loglik)
            assert np.all(np.isfinite(res.grad)) and np.all(np.isfinite(res.grad_level_switch))
            for post in res.step_posteriors:
                assert np.all(np.isfinite(post))
                np.testing.assert_allclose(post.sum(axis=2), 1.0, rtol=0, atol=1e-12)
        if rho == 0.0:
            assert res.marginal_loglik == pytest.approx(fixed.marginal_loglik, rel=1e-12)
        post = markov_level_posterior(h, demos[0], levels=LEVELS, level_switch=rho)
        for p in (post.predicted, post.filtered, post.smoothed):
            assert np.all(np.isfinite(p))
            np.testing.assert_allclose(p.sum(axis=2), 1.0, rtol=0, atol=1e-12)


@pytest.mark.parametrize("criterion", ["expected", "marginal"])
def test_gradients_at_extreme_weights_match_finite_differences(criterion):
    """At weights times 1e3 the values are about -1e4 and carry rounding of about 1e-10, so
    a rho derivative of ``E`` near 0 (near one-hot posteriors) is checked to 1e-5."""
    game, settings, theta, demos = _tiny_game(1e3)
    rho = np.array([0.1, 0.3])
    res = objective(game, theta, demos, settings, level_switch=rho, criterion=criterion)

    def value(t, r=rho):
        return objective(game, t, demos, settings, level_switch=r, criterion=criterion,
                         gradients=False).value  # fmt: skip

    assert max_rel_error(res.grad, central_diff(value, theta, h=1e-4)) < 1e-5
    if criterion == "marginal":
        drho = central_diff(lambda r: value(theta, r), rho, h=1e-6)
        assert max_rel_error(res.grad_level_switch, drho) < 1e-5
    else:
        drho = central_diff(lambda r: value(theta, r), rho, h=1e-4)
        np.testing.assert_allclose(res.grad_level_switch, drho, rtol=1e-5, atol=1e-5)
