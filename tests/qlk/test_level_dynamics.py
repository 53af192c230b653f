import dataclasses
import itertools
import json
from pathlib import Path

import numpy as np
import pytest

from qlk.demonstration import sample_demonstration
from qlk.fit import fit
from qlk.games import make_game
from qlk.games.merge import make_merge_game, small_merge_config
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.inference import level_posterior
from qlk.learner import fit_qlk
from qlk.level_dynamics import (
    RHO_MAX,
    _terms,
    check_transition,
    forward_backward,
    hmm_terms,
    markov_level_posterior,
    resolve_level_switch,
    sample_level_path,
    switch_matrix,
)
from qlk.model import LearnedModel, load_model, save_model
from qlk.objective import objective
from qlk.optimize import maximize
from qlk.synth import random_initial_state
from tests.qlk.helpers import central_diff, max_rel_error, random_game

OLD_MODEL = Path(__file__).parent / "data" / "model_fixed_levels_v1.json"
TRUE_THETA = np.array([1.0, -0.5, 1.0, 1.0, -0.5, 1.0])
TINY = "#####\n#P.G#\n# # #\n#. .#\n#####\n"


def _random_case(seed, levels, rationality=1.5, n_actions=(2, 3)):
    rng = np.random.default_rng(seed)
    game = random_game(rng, n_states=8, n_actions=n_actions)
    settings = QLKSettings(levels=levels, rationality=rationality, tol=1e-13)
    theta = rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    start = int(np.flatnonzero(~game.terminal)[0])
    lv = settings.levels
    demos = [
        sample_demonstration(game, h, [lv[(k + i) % len(lv)] for i in range(len(n_actions))],
                             start=start, max_steps=10, rng=rng)
        for k in range(3)
    ]  # fmt: skip
    return game, settings, theta, demos


def _pacman_case(levels):
    pg = make_game("pacman", layout=TINY, gamma=0.8)
    settings = QLKSettings(levels=levels, rationality=2.0, tol=1e-12)
    theta = np.array([1.0, 2.0, 3.0, 3.0, -1.0, 1.0])
    h = solve_hierarchy(pg.game, theta, settings, gradients=False)
    rng = np.random.default_rng(0)
    lv = settings.levels
    demos = [
        sample_demonstration(pg.game, h, (lv[k % len(lv)], lv[(k + 1) % len(lv)]),
                             start=pg.initial_state, max_steps=10, rng=rng)
        for k in range(4)
    ]  # fmt: skip
    return pg.game, settings, theta, demos


def _merge_case(levels):
    mg = make_merge_game(small_merge_config())
    settings = QLKSettings(levels=levels, rationality=1.0, tol=1e-12, backend="fast")
    h = solve_hierarchy(mg.game, TRUE_THETA, settings, gradients=False)
    rng = np.random.default_rng(1)
    lv = settings.levels
    demos = [
        sample_demonstration(mg.game, h, (lv[k % len(lv)], lv[-1]),
                             start=random_initial_state(mg, rng), max_steps=12, rng=rng)
        for k in range(3)
    ]  # fmt: skip
    return mg.game, settings, TRUE_THETA + 0.1, demos


CASES = {
    "random-012": lambda: _random_case(0, (0, 1, 2)),
    "random-01-per-agent-lambda": lambda: _random_case(1, (0, 1), rationality=(1.0, 3.0)),
    "random-12-three-agents": lambda: _random_case(2, (1, 2), n_actions=(2, 2, 3)),
    "random-single-level": lambda: _random_case(3, (2,)),
    "pacman-012": lambda: _pacman_case((0, 1, 2)),
    "merge-012": lambda: _merge_case((0, 1, 2)),
    "merge-12": lambda: _merge_case((1, 2)),
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_rho_zero_is_the_fixed_level_model(case):
    game, settings, theta, demos = CASES[case]()
    h = solve_hierarchy(game, theta, settings, gradients=False)
    for demo in demos:
        fixed = level_posterior(h, demo, levels=settings.levels, gradients=False)
        markov = markov_level_posterior(h, demo, levels=settings.levels, level_switch=0.0)
        np.testing.assert_allclose(markov.predicted, fixed.posterior, rtol=0, atol=1e-10)
        np.testing.assert_allclose(markov.filtered, fixed.posterior[1:], rtol=0, atol=1e-10)
        final = np.broadcast_to(fixed.final, markov.smoothed.shape)
        np.testing.assert_allclose(markov.smoothed, final, rtol=0, atol=1e-10)
    for mode in ("forward", "adjoint"):
        s = dataclasses.replace(settings, gradient=mode)
        fixed = objective(game, theta, demos, s)
        for criterion, value in (("expected", fixed.value), ("marginal", fixed.marginal_loglik)):
            res = objective(game, theta, demos, s, level_switch=0.0, criterion=criterion)
            assert res.value == pytest.approx(value, abs=1e-10)
            assert res.marginal_loglik == pytest.approx(fixed.marginal_loglik, abs=1e-10)
            np.testing.assert_allclose(res.posterior, fixed.posterior, rtol=0, atol=1e-10)
            np.testing.assert_allclose(res.loglik, fixed.loglik, rtol=0, atol=1e-10)
        res = objective(game, theta, demos, s, level_switch=0.0)
        np.testing.assert_allclose(res.grad, fixed.grad, rtol=0, atol=1e-10)


def _brute_force(ll, a, p0):
    """Enumerate the level paths of one agent: marginal, smoothed posterior, expected value."""
    n_t, n_k = ll.shape
    weights, scores, paths = [], [], []
    for path in itertools.product(range(n_k), repeat=n_t):
        w = np.log(p0[path[0]]) + sum(np.log(a[path[t], path[t + 1]]) for t in range(n_t - 1))
        weights.append(w + sum(ll[t, k] for t, k in enumerate(path)))
        scores.append(sum(ll[t, k] for t, k in enumerate(path)))
        paths.append(path)
    w = np.array(weights)
    z = np.logaddexp.reduce(w)
    q = np.exp(w - z)
    gamma = np.zeros((n_t, n_k))
    for qq, path in zip(q, paths, strict=True):
        gamma[np.arange(n_t), list(path)] += qq
    return z, gamma, float(q @ np.array(scores))


def test_forward_backward_matches_path_enumeration_for_any_transition():
    rng = np.random.default_rng(5)
    n_t, n, n_k = 5, 2, 3
    ll = np.log(rng.dirichlet(np.ones(4), size=(n_t, n, n_k))[..., 0])
    a = rng.dirichlet(np.ones(n_k), size=(n, n_k)) + np.eye(n_k)
    a /= a.sum(axis=2, keepdims=True)
    prior = rng.dirichlet(np.ones(n_k), size=n)
    terms = hmm_terms(ll, a, prior)
    flt, gamma = forward_backward(ll, a, prior)
    for i in range(n):
        z, g, e = _brute_force(ll[:, i], a[i], prior[i])
        assert terms.marginal[i] == pytest.approx(z, abs=1e-12)
        assert flt.marginal[i] == pytest.approx(z, abs=1e-12)
        np.testing.assert_allclose(gamma[:, i], g, atol=1e-12)
        assert terms.expected[i] == pytest.approx(e, abs=1e-12)
    # derivatives in the per-step log-likelihoods and in the transition entries
    for what, da in (("expected", terms.dexpected_da), ("marginal", terms.dmarginal_da)):
        dl = terms.dexpected_dl if what == "expected" else terms.smoothed
        num_l = central_diff(
            lambda x, w=what: getattr(hmm_terms(x.reshape(ll.shape), a, prior), w), ll.ravel()
        )  # [n, T * n * K]
        own = np.stack([num_l[i].reshape(ll.shape)[:, i] for i in range(n)], axis=1)
        assert max_rel_error(dl, own) < 1e-6
        num_a = central_diff(
            lambda x, w=what: getattr(_terms(ll, x.reshape(a.shape), prior), w),
            a.ravel(), h=1e-6,
        )  # fmt: skip  (rows off 1 by h: the formulas hold for any positive matrix)
        own_a = np.stack([num_a[i].reshape(a.shape)[i] for i in range(n)])
        assert max_rel_error(da, own_a) < 1e-6


def test_a_transition_row_not_summing_to_one_is_refused():
    ll = np.zeros((3, 1, 2))
    with pytest.raises(ValueError, match=r"transition: each row must sum to 1"):
        forward_backward(ll, np.array([[0.9, 0.2], [0.1, 0.9]]))
    with pytest.raises(ValueError, match=r"transition: expected shape"):
        check_transition(np.eye(3), 1, 2)
    with pytest.raises(ValueError, match=r"transition: expected a positive probability"):
        check_transition(np.array([[0.0, 1.0], [1.0, 0.0]]), 1, 2)


def _fd_rho(f, rho, h=1e-6):
    """d f / d rho[i] per agent: central, or one-sided second order at 0."""
    out = []
    for i in range(rho.size):
        e = np.zeros_like(rho)
        e[i] = h
        if rho[i] < 2 * h:
            out.append((-3 * f(rho) + 4 * f(rho + e) - f(rho + 2 * e)) / (2 * h))
        else:
            out.append((f(rho + e) - f(rho - e)) / (2 * h))
    return np.array(out)


@pytest.mark.parametrize("mode", ["forward", "adjoint", "fast-auto"])
@pytest.mark.parametrize("criterion", ["expected", "marginal"])
@pytest.mark.parametrize("rho", [(0.0, 0.0), (0.3, 0.3), (0.05, 0.4)])
def test_gradients_in_weights_and_rho_match_finite_differences(mode, criterion, rho):
    game, settings, theta, demos = _random_case(0, (0, 1, 2))
    backend, gradient = ("fast", "auto") if mode == "fast-auto" else ("reference", mode)
    s = QLKSettings(levels=(0, 1, 2), rationality=1.5, tol=1e-13, backend=backend,
                    gradient=gradient)  # fmt: skip
    rho = np.array(rho)
    res = objective(game, theta, demos, s, level_switch=rho, criterion=criterion)

    def value(t, r=rho):
        return objective(game, t, demos, s, level_switch=r, criterion=criterion,
                         gradients=False).value  # fmt: skip

    assert max_rel_error(res.grad, central_diff(value, theta, h=1e-6)) < 1e-5
    drho = _fd_rho(lambda r: value(theta, r), rho)
    assert max_rel_error(res.grad_level_switch, drho) < 1e-5


def test_sampled_switches_follow_the_chain():
    rng = np.random.default_rng(0)
    path = sample_level_path(rng, (0, 2), 20_000, (0.1, 0.0), (0, 1, 2))
    moves = np.diff(path, axis=0) != 0
    assert moves[:, 0].mean() == pytest.approx(0.1, abs=0.01)
    assert not moves[:, 1].any()
    assert set(np.unique(path[:, 0])) == {0, 1, 2}
    game, settings, theta, _ = _random_case(0, (0, 1, 2))
    h = solve_hierarchy(game, theta, settings, gradients=False)
    start = int(np.flatnonzero(~game.terminal)[0])
    a = sample_demonstration(game, h, (1, 2), start=start, max_steps=10,
                             rng=np.random.default_rng(4))  # fmt: skip
    b = sample_demonstration(game, h, (1, 2), start=start, max_steps=10,
                             rng=np.random.default_rng(4), level_switch=0.0)  # fmt: skip
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.step_levels is not None and (a.step_levels == [1, 2]).all()
    with pytest.raises(ValueError, match=r"level_switch: expected probabilities in \[0, 1\)"):
        sample_demonstration(game, h, (1, 2), start=start, max_steps=3, rng=rng,
                             level_switch=1.0)  # fmt: skip


def _switching_merge_demos(rho, n_demos, seed):
    mg = make_merge_game(small_merge_config())
    settings = QLKSettings(levels=(0, 1, 2), rationality=1.0, backend="fast")
    h = solve_hierarchy(mg.game, TRUE_THETA, settings, gradients=False)
    rng = np.random.default_rng(seed)
    demos = [
        sample_demonstration(mg.game, h, tuple(rng.choice(3, size=2)),
                             start=random_initial_state(mg, rng), max_steps=30, rng=rng,
                             level_switch=rho, level_set=(0, 1, 2))
        for _ in range(n_demos)
    ]  # fmt: skip
    return mg, settings, demos


@pytest.mark.parametrize("rho_true", [0.0, 0.2])
def test_a_learned_rho_recovers_the_switching_rate(rho_true):
    mg, settings, demos = _switching_merge_demos(rho_true, 60, seed=11)
    init = TRUE_THETA + np.random.default_rng(0).normal(scale=0.2, size=6)
    model = fit("qlk", mg, demos, rng=np.random.default_rng(0), settings=settings,
                init=init, max_iter=40, level_switch="shared")  # fmt: skip
    rho = np.array(model.level_switch)
    assert model.level_switch_learned and rho[0] == rho[1]
    assert abs(rho[0] - rho_true) < 0.05, rho
    assert len(model.history["level_switch"]) == len(model.history["objective"])


def test_a_joint_fit_moves_rho_and_weights_within_bounds():
    game, settings, theta, demos = _random_case(0, (0, 1, 2))
    for method in ("gd", "lbfgs"):
        res = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), max_iter=5,
                      method=method, level_switch=None, level_switch_init=0.2)  # fmt: skip
        assert res.level_switch_learned and res.level_switch is not None
        assert res.history.level_switch.shape == (len(res.history), 2)
        assert np.all((res.history.level_switch >= 0) & (res.history.level_switch <= RHO_MAX))
        assert res.history.objective[-1] >= res.history.objective[0]
        assert res.result.criterion == "marginal"
    fixed = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), max_iter=2,
                    level_switch=0.2)  # fmt: skip
    assert not fixed.level_switch_learned and fixed.result.criterion == "expected"
    np.testing.assert_array_equal(fixed.level_switch, [0.2, 0.2])
    off = fit_qlk(game, demos, settings, rng=np.random.default_rng(0), max_iter=2)
    assert off.level_switch is None and off.history.level_switch.shape == (3, 0)


def test_maximize_holds_a_probability_at_its_bound():
    def evaluate(x):  # J = -x0^2 - 10 x1 : x1 wants to go below 0
        return -x[0] ** 2 - 10 * x[1], np.array([-2 * x[0], -10.0]), 0.0, np.zeros((1, 1, 1))

    for method in ("gd", "lbfgs"):
        recs, converged, _ = maximize(evaluate, np.array([1.0, 0.5]), n_transitions=1,
                                      method=method, max_iter=100, l2=1.0, n_level_params=1)
        assert recs[-1].level_switch[0] == 0.0 and converged
        assert recs[-1].theta.shape == (1,)


def test_an_old_model_file_loads_as_rho_zero(tmp_path):
    model = load_model(OLD_MODEL)
    assert model.level_switch == () and not model.level_switch_learned
    np.testing.assert_array_equal(model.rho, [0.0, 0.0])
    np.testing.assert_array_equal(model.transition(), np.broadcast_to(np.eye(3), (2, 3, 3)))
    assert model.to_dict() == json.loads(OLD_MODEL.read_text())  # written back unchanged
    assert "level_dynamics" not in model.to_dict()


def test_a_model_with_level_dynamics_round_trips(tmp_path):
    mg, settings, demos = _switching_merge_demos(0.1, 3, seed=2)
    model = fit("qlk", mg, demos, rng=np.random.default_rng(0), settings=settings,
                max_iter=2, level_switch=None)  # fmt: skip
    back = load_model(save_model(tmp_path / "m.json", model))
    assert back.to_dict() == model.to_dict()
    data = json.loads((tmp_path / "m.json").read_text())
    assert data["level_dynamics"]["model"] == "switch-uniform"
    assert data["level_dynamics"]["learned"] is True
    np.testing.assert_allclose(back.transition(), switch_matrix(back.rho, 3))


def test_bad_level_dynamics_are_refused_naming_the_key(tmp_path):
    mg, settings, demos = _switching_merge_demos(0.1, 2, seed=3)
    rng = np.random.default_rng(0)
    for algorithm in ("pr2", "lf"):
        with pytest.raises(ValueError, match=rf"level_switch: algorithm '{algorithm}' has no"):
            fit(algorithm, mg, demos, rng=rng, settings=settings, level_switch=0.1)
        with pytest.raises(ValueError, match=r"level_switch: algorithm"):
            fit(algorithm, mg, demos, rng=rng, settings=settings, level_switch=None)
    for bad in (1.0, -0.1, float("nan"), "sometimes", True, (0.1, 0.2, 0.3)):
        with pytest.raises(ValueError, match=r"level_switch: expected"):
            fit("qlk", mg, demos, rng=rng, settings=settings, level_switch=bad)
    one = QLKSettings(levels=(1,), backend="fast")
    with pytest.raises(ValueError, match=r"level_switch: the level set has one level"):
        fit("qlk", mg, demos, rng=rng, settings=one, level_switch=None)
    with pytest.raises(ValueError, match=r"level_switch: fixed levels"):
        fit_qlk(mg.game, demos, settings, rng=rng, fixed_levels=(1, 1), level_switch=0.1)
    with pytest.raises(ValueError, match=r"level_switch: fixed levels"):
        objective(mg.game, TRUE_THETA, demos, settings, fixed_levels=(1, 1), level_switch=0.1)
    assert resolve_level_switch(0.0, 2, 1).mode == "off"
    good = load_model(OLD_MODEL).to_dict()
    path = tmp_path / "m.json"
    entries = [
        ({**good, "level_dynamics": {"model": "switch-uniform", "rho": [0.1, 1.2]}},
         r"m\.json: level_dynamics\.rho: expected probabilities in \[0, 1\)"),
        ({**good, "level_dynamics": {"model": "full", "rho": [0.1, 0.1]}},
         r"m\.json: key 'level_dynamics': expected an object with model"),
        ({**good, "level_dynamics": {"model": "switch-uniform", "rho": [0.1]}},
         r"m\.json: level_dynamics\.rho: expected one probability or 2"),
        ({**good, "level_dynamics": {"model": "switch-uniform", "rho": [0.1, 0.1],
                                     "learned": "yes"}},
         r"m\.json: key 'level_dynamics\.learned'"),
        ({**good, "algorithm": "pr2-maxent",
          "level_dynamics": {"model": "switch-uniform", "rho": [0.1, 0.1]}},
         r"m\.json: level_dynamics: algorithm 'pr2-maxent' has no levels"),
    ]  # fmt: skip
    for data, message in entries:
        path.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=message):
            load_model(path)
    with pytest.raises(ValueError, match=r"level_dynamics: algorithm 'lf-maxent'"):
        LearnedModel(**{**_fields(load_model(OLD_MODEL)), "algorithm": "lf-maxent",
                        "level_switch": (0.1, 0.1)})  # fmt: skip


def _fields(model):
    return {f.name: getattr(model, f.name) for f in dataclasses.fields(model)}
