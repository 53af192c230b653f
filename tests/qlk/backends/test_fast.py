"""The fast (numba) backend against the reference on small games (max abs diff <= 1e-9)."""

import numpy as np
import pytest

from qlk.backends import LevelSolution, get_backend
from qlk.backends import _kernels as K
from qlk.backends._dependency_order import get_ordering
from qlk.backends._wavefront import wave_grad, wave_value
from qlk.backends.fast import readonly
from qlk.games.merge import make_merge_game, small_merge_config
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import random_game

REF = get_backend("reference")
FAST = get_backend("fast")
TOL = 1e-12
LSE = SmoothMax("lse", temperature=0.6)
PNORM = SmoothMax("pnorm", kappa=40.0)


def _random_problem(rng, n_s=30, n_a=4, n_b=3, n_w=3, positive=False, n_term=3):
    ns = rng.integers(0, n_s, size=(n_s, n_a, n_b))
    cont = np.ones(n_s)
    cont[rng.choice(n_s, size=n_term, replace=False)] = 0.0
    return (ns, cont, *_draws(rng, n_s, n_b, n_w, positive))


def _draws(rng, n_s, n_b, n_w, positive):
    reward = rng.uniform(0.5, 1.5, n_s) if positive else rng.normal(size=n_s)
    logits = rng.normal(size=(n_s, n_b))
    pi = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    dreward = rng.normal(size=(n_s, n_w))
    dpi = 0.1 * rng.normal(size=(n_s, n_b, n_w))
    dpi -= dpi.mean(axis=1, keepdims=True)
    return reward, pi, dreward, dpi


def _merge_problem(rng, positive=False, n_w=6):
    game = make_merge_game(small_merge_config()).game
    ns = np.ascontiguousarray(game.next_state.reshape(game.n_states, game.n_actions[0], -1))
    ns.setflags(write=False)
    cont = 1.0 - game.terminal.astype(float)
    return (ns, cont, *_draws(rng, game.n_states, ns.shape[2], n_w, positive))


def _both(ns, cont, reward, pi, gamma, smooth, method, **kw):
    a = REF.solve_level(ns, reward, cont, pi, gamma=gamma, smooth=smooth, tol=TOL, **kw)
    b = FAST.solve_level(
        ns, reward, cont, pi, gamma=gamma, smooth=smooth, tol=TOL, method=method, **kw
    )
    return a, b


def _assert_close(a: LevelSolution, b: LevelSolution) -> None:
    assert isinstance(b, LevelSolution)
    assert np.max(np.abs(a.q - b.q)) <= 1e-9
    assert b.residual <= TOL
    if a.dq is None:
        assert b.dq is None
    else:
        assert b.dq is not None and b.dq.shape == a.dq.shape
        assert np.max(np.abs(a.dq - b.dq)) <= 1e-9


@pytest.mark.parametrize("method", ["jacobi", "ordered", "auto"])
@pytest.mark.parametrize("smooth", [LSE, PNORM], ids=["lse", "pnorm"])
@pytest.mark.parametrize("grad", ["none", "dreward", "dpi"])
def test_random_games_match_reference(method, smooth, grad):
    rng = np.random.default_rng(11)
    for _ in range(3):
        ns, cont, reward, pi, dr, dpi = _random_problem(rng, positive=smooth.kind == "pnorm")
        kw = {}
        if grad != "none":
            kw["dreward"] = dr
        if grad == "dpi":
            kw["dpi_others"] = dpi
        a, b = _both(ns, cont, reward, pi, 0.8, smooth, method, **kw)
        _assert_close(a, b)


@pytest.mark.parametrize("smooth", [LSE, SmoothMax("pnorm", kappa=100.0)], ids=["lse", "pnorm"])
def test_merge_grid_ordered_matches_reference(smooth):
    rng = np.random.default_rng(5)
    ns, cont, reward, pi, dr, dpi = _merge_problem(rng, positive=smooth.kind == "pnorm")
    order = get_ordering(ns, cont > 0)
    assert order.suitable(ns.shape[0]) and order.largest <= 8
    a, b = _both(ns, cont, reward, pi, 0.9, smooth, "auto", dreward=dr, dpi_others=dpi)
    _assert_close(a, b)
    # one ordered pass for the value and one for the gradient
    assert b.sweeps == 2 and a.sweeps > 400


def test_ordered_residual_equals_full_sweep_residual():
    """After an ordered pass only cyclic states have a non-zero Jacobi residual."""
    rng = np.random.default_rng(7)
    ns, cont, reward, pi, dr, dpi = (readonly(x) for x in _merge_problem(rng))
    order = get_ordering(ns, cont > 0)
    n_s, n_a, _ = ns.shape
    q, bk = np.zeros((n_s, n_a)), np.empty(n_s)
    # a loose inner tolerance leaves visible residuals on the cyclic states
    wave_value(order, pi, reward, cont, 0.9, 0, 0.6, False, 1e-3, 10_000, q, bk)
    full, _ = K.value_sweep(
        ns, pi, bk, reward, cont, 0.9, 0, 0.6, q, np.empty_like(q), np.empty_like(bk), 64
    )
    part = K.value_residual_at(ns, pi, bk, cont, q, order.cyclic_states)
    assert full > 1e-6 and part == full
    wts = np.empty_like(q)
    K.backup(q, reward, cont, 0.9, 0, 0.6, bk, wts, True, 64)
    dq, ext = np.zeros((n_s, n_a, dr.shape[1])), np.empty_like(dr)
    wave_grad(order, pi, dpi, True, bk, cont, wts, 0.9, dr, False, 1e-3, 10_000, dq, ext)
    full_g = K.grad_sweep(
        ns, pi, dpi, True, bk, ext, cont, wts, 0.9, dr, dq, np.empty_like(dq),
        np.empty_like(ext), 64,
    )  # fmt: skip
    part_g = K.grad_residual_at(ns, pi, dpi, True, bk, ext, cont, dq, order.cyclic_states)
    assert full_g > 1e-6 and part_g == full_g


def test_jacobi_same_sweeps_as_reference_cold_and_warm():
    rng = np.random.default_rng(2)
    ns, cont, reward, pi, dr, dpi = _random_problem(rng)
    a, b = _both(ns, cont, reward, pi, 0.85, LSE, "jacobi", dreward=dr, dpi_others=dpi)
    assert a.sweeps == b.sweeps
    # warm start from a perturbed solution: same iteration, same sweeps, same result
    q0 = a.q + 1e-3 * rng.normal(size=a.q.shape)
    dq0 = a.dq + 1e-3 * rng.normal(size=a.dq.shape)
    kw = dict(dreward=dr, dpi_others=dpi, q_init=q0, dq_init=dq0)
    a2, b2 = _both(ns, cont, reward, pi, 0.85, LSE, "jacobi", **kw)
    _assert_close(a2, b2)
    assert a2.sweeps == b2.sweeps < a.sweeps


@pytest.mark.parametrize("method", ["ordered", "auto"])
def test_ordered_warm_start(method):
    rng = np.random.default_rng(8)
    for problem in (_merge_problem(rng), _random_problem(rng)):
        ns, cont, reward, pi, dr, dpi = problem
        cold = FAST.solve_level(
            ns, reward, cont, pi, gamma=0.9, smooth=LSE, tol=TOL, dreward=dr, method=method
        )
        q0 = cold.q + 0.1 * rng.normal(size=cold.q.shape)
        dq0 = cold.dq + 0.1 * rng.normal(size=cold.dq.shape)
        a, b = _both(
            ns, cont, reward, pi, 0.9, LSE, method, dreward=dr, q_init=q0, dq_init=dq0
        )
        _assert_close(a, b)


def test_deterministic():
    rng = np.random.default_rng(4)
    ns, cont, reward, pi, dr, dpi = _merge_problem(rng)
    kw = dict(gamma=0.9, smooth=LSE, tol=1e-10, dreward=dr, dpi_others=dpi)
    first = FAST.solve_level(ns, reward, cont, pi, **kw)
    second = FAST.solve_level(ns, reward, cont, pi, **kw)
    assert first.q.tobytes() == second.q.tobytes()
    assert first.dq.tobytes() == second.dq.tobytes()


def test_ordering_cache_follows_table_contents():
    rng = np.random.default_rng(6)
    ns, cont, reward, pi, _, _ = _merge_problem(rng)
    table = np.array(ns)  # writeable copy: cached by contents
    a = FAST.solve_level(table, reward, cont, pi, gamma=0.9, smooth=LSE, tol=TOL, method="ordered")
    table[:, :, :] = table[::-1, :, :]  # a different game in the same array object
    ref = REF.solve_level(table, reward, cont, pi, gamma=0.9, smooth=LSE, tol=TOL)
    b = FAST.solve_level(table, reward, cont, pi, gamma=0.9, smooth=LSE, tol=TOL)
    assert np.max(np.abs(b.q - ref.q)) <= 1e-9
    assert np.max(np.abs(a.q - b.q)) > 1e-3


def _assert_backends_agree(game, theta, **settings_kw):
    """Solve the hierarchy (levels 0-2, gradients) with both backends; assert they agree.

    Returns the reference hierarchy.
    """
    out = {}
    for name in ("reference", "fast"):
        settings = QLKSettings(levels=(0, 1, 2), tol=TOL, backend=name, **settings_kw)
        out[name] = solve_hierarchy(game, theta, settings, gradients=True)
    ref, fast = out["reference"], out["fast"]
    for i in range(game.n_agents):
        for k in range(3):
            assert np.max(np.abs(ref.pi[i][k] - fast.pi[i][k])) <= 1e-9
            assert np.max(np.abs(ref.dq[i][k] - fast.dq[i][k])) <= 1e-9
            assert np.max(np.abs(ref.dpi[i][k] - fast.dpi[i][k])) <= 1e-9
    return ref


@pytest.mark.parametrize("backend_kw", [{}, {"rationality": (1.0, 2.0)}])
def test_hierarchy_with_fast_backend_matches_reference(backend_kw):
    rng = np.random.default_rng(9)
    game = random_game(rng, n_states=12, n_actions=(3, 2), n_terminal=2)
    theta = rng.normal(size=game.n_weights)
    _assert_backends_agree(game, theta, **backend_kw)


def test_merge_hierarchy_with_the_crash_feature_matches_reference():
    """Reference/fast identity of the whole hierarchy, gradients included, 4 features per car."""
    game = make_merge_game(small_merge_config(crash_feature=True)).game
    theta = np.array([1.0, -0.5, -1.0, -3.0, 1.0, -1.0, 0.5, -2.0])
    ref = _assert_backends_agree(game, theta)
    assert np.max(np.abs(ref.dq[0][1][..., 3])) > 1e-3  # the crash price moves car 1's values


def test_bad_input():
    rng = np.random.default_rng(1)
    ns, cont, reward, pi, dr, dpi = _random_problem(rng)
    kw = dict(gamma=0.8, smooth=LSE)
    with pytest.raises(ValueError, match="pi_others"):
        FAST.solve_level(ns, reward, cont, pi[:, :2], **kw)
    with pytest.raises(ValueError, match="reward"):
        FAST.solve_level(ns, reward[:-1], cont, pi, **kw)
    with pytest.raises(ValueError, match="next_state"):
        FAST.solve_level(ns + 100, reward, cont, pi, **kw)
    with pytest.raises(ValueError, match="q_init"):
        FAST.solve_level(ns, reward, cont, pi, q_init=np.zeros((2, 2)), **kw)
    with pytest.raises(ValueError, match="dpi_others"):
        FAST.solve_level(ns, reward, cont, pi, dreward=dr, dpi_others=dpi[:, :, :1], **kw)
    with pytest.raises(ValueError, match="dq_init"):
        FAST.solve_level(ns, reward, cont, pi, dreward=dr, dq_init=np.zeros(3), **kw)
    with pytest.raises(ValueError, match="method"):
        FAST.solve_level(ns, reward, cont, pi, method="magic", **kw)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="temperature"):
        FAST.solve_level(ns, reward, cont, pi, gamma=0.8, smooth=SmoothMax("lse"))
    with pytest.raises(ValueError, match="kappa"):
        FAST.solve_level(ns, reward, cont, pi, gamma=0.8, smooth=SmoothMax("pnorm", kappa=2.0))
    with pytest.raises(RuntimeError, match="not converged after 3 sweeps"):
        FAST.solve_level(ns, reward, cont, pi, max_sweeps=3, method="jacobi", **kw)


@pytest.mark.parametrize("method", ["jacobi", "ordered"])
def test_pnorm_refuses_non_positive_q(method):
    rng = np.random.default_rng(3)
    ns, cont, reward, pi, _, _ = _random_problem(rng)
    reward = -np.abs(reward) - 0.1
    with pytest.raises(ValueError, match="needs positive Q"):
        REF.solve_level(ns, reward, cont, pi, gamma=0.8, smooth=PNORM)
    with pytest.raises(ValueError, match="needs positive Q"):
        FAST.solve_level(ns, reward, cont, pi, gamma=0.8, smooth=PNORM, method=method)


def test_policy_kernels_match_hierarchy_functions():
    from qlk import hierarchy
    from qlk.backends import policy

    rng = np.random.default_rng(12)
    q = 3.0 * rng.normal(size=(50, 4))
    dq = rng.normal(size=(50, 4, 5))
    for lam in (0.5, 2.0):
        pi = hierarchy.quantal_policy(q, lam)
        np.testing.assert_allclose(policy.quantal_policy(q, lam), pi, rtol=0, atol=1e-15)
        np.testing.assert_allclose(
            policy.quantal_policy_grad(pi, dq, lam),
            hierarchy.quantal_policy_grad(pi, dq, lam),
            rtol=0,
            atol=1e-14,
        )
    with pytest.raises(ValueError, match="dq"):
        policy.quantal_policy_grad(pi, dq[:, :3], 1.0)
    with pytest.raises(ValueError, match="q"):
        policy.quantal_policy(q[0], 1.0)


def test_ordered_solve_reports_cyclic_components_not_converged():
    """One inner sweep cannot finish the merge grid's cycles (Newton on one-state cycles
    needs a few steps, Gauss-Seidel on the five-state ones more)."""
    rng = np.random.default_rng(3)
    ns, cont, reward, pi, dr, dpi = _merge_problem(rng)
    kw = dict(gamma=0.9, smooth=LSE, tol=1e-12, method="ordered", max_sweeps=1)
    with pytest.raises(RuntimeError, match=r"value iteration not converged in \d+ cyclic"):
        FAST.solve_level(ns, reward, cont, pi, **kw)
    ok = FAST.solve_level(ns, reward, cont, pi, **{**kw, "max_sweeps": 10_000})
    assert ok.residual <= 1e-12
