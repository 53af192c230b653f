import numpy as np
import pytest

from qlk.backends import LevelSolution, get_backend
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import central_diff, max_rel_error


def _problem(rng, n_s=5, n_a=3, n_b=4, positive=False):
    ns = rng.integers(0, n_s, size=(n_s, n_a, n_b))
    cont = np.ones(n_s)
    cont[rng.integers(0, n_s)] = 0.0
    reward = rng.uniform(0.5, 1.5, n_s) if positive else rng.normal(size=n_s)
    logits = rng.normal(size=(n_s, n_b))
    pi = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
    return ns, reward, cont, pi


def _brute_force(ns, reward, cont, pi, gamma, smooth, sweeps=3000):
    """Pure-Python loops over states: the fixed point of eq. 3."""
    n_s, n_a, n_b = ns.shape
    q = [[0.0] * n_a for _ in range(n_s)]
    for _ in range(sweeps):
        v = []
        for s in range(n_s):
            if smooth.kind == "lse":
                t = smooth.temperature
                m = max(q[s])
                v.append(m + t * np.log(sum(np.exp((x - m) / t) for x in q[s])))
            else:
                v.append(sum(x**smooth.kappa for x in q[s]) ** (1 / smooth.kappa) if cont[s] else 0)
        new = [[0.0] * n_a for _ in range(n_s)]
        for s in range(n_s):
            if cont[s] == 0:
                continue
            for a in range(n_a):
                tot = 0.0
                for b in range(n_b):
                    sp = ns[s, a, b]
                    tot += pi[s, b] * (reward[sp] + gamma * cont[sp] * v[sp])
                new[s][a] = tot
        q = new
    return np.array(q)


@pytest.mark.parametrize(
    "smooth", [SmoothMax("lse", temperature=0.6), SmoothMax("pnorm", kappa=20.0)]
)
def test_matches_brute_force(smooth):
    rng = np.random.default_rng(3)
    ns, reward, cont, pi = _problem(rng, positive=smooth.kind == "pnorm")
    sol = get_backend("reference").solve_level(
        ns, reward, cont, pi, gamma=0.8, smooth=smooth, tol=1e-13
    )
    assert isinstance(sol, LevelSolution)
    assert sol.residual <= 1e-13 and sol.dq is None and sol.sweeps > 1
    brute = _brute_force(ns, reward, cont, pi, 0.8, smooth, sweeps=300)
    np.testing.assert_allclose(sol.q, brute, rtol=1e-10, atol=1e-10)
    assert np.all(sol.q[cont == 0] == 0.0)


@pytest.mark.parametrize(
    "smooth", [SmoothMax("lse", temperature=0.6), SmoothMax("pnorm", kappa=20.0)]
)
def test_forward_gradient_matches_finite_differences(smooth):
    rng = np.random.default_rng(4)
    n_s, n_b, n_w = 5, 4, 3
    ns, _, cont, _ = _problem(rng, n_s=n_s, n_b=n_b)
    phi = rng.uniform(0.5, 1.5, size=(n_s, n_w))
    u = rng.normal(size=(n_s, n_b, n_w)) * 0.3
    base = rng.normal(size=(n_s, n_b))
    solve = get_backend("reference").solve_level

    def parts(theta):
        reward = phi @ theta
        logits = base + u @ theta
        pi = np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True)
        return reward, pi

    def q_of(theta):
        reward, pi = parts(theta)
        return solve(ns, reward, cont, pi, gamma=0.8, smooth=smooth, tol=1e-13).q

    theta = rng.uniform(0.5, 1.0, n_w)
    reward, pi = parts(theta)
    dpi = pi[:, :, None] * (u - np.einsum("sb,sbw->sw", pi, u)[:, None, :])
    sol = solve(
        ns, reward, cont, pi, gamma=0.8, smooth=smooth, tol=1e-13, dreward=phi, dpi_others=dpi
    )
    num = central_diff(q_of, theta, h=1e-5)
    assert sol.dq is not None
    assert max_rel_error(sol.dq, num) <= 1e-6
    # warm start reproduces the cold result
    warm = solve(
        ns,
        reward,
        cont,
        pi,
        gamma=0.8,
        smooth=smooth,
        tol=1e-13,
        dreward=phi,
        dpi_others=dpi,
        q_init=sol.q,
        dq_init=sol.dq,
    )
    assert warm.sweeps < sol.sweeps
    np.testing.assert_allclose(warm.q, sol.q, atol=1e-12)
    np.testing.assert_allclose(warm.dq, sol.dq, atol=1e-12)


def test_errors():
    rng = np.random.default_rng(5)
    ns, reward, cont, pi = _problem(rng)
    solve = get_backend().solve_level
    with pytest.raises(RuntimeError, match="not converged after 3 sweeps"):
        solve(ns, reward, cont, pi, gamma=0.9, smooth=SmoothMax(temperature=1.0), max_sweeps=3)
    with pytest.raises(ValueError, match="does not contract"):
        solve(ns, reward, cont, pi, gamma=0.9, smooth=SmoothMax("pnorm", kappa=2.0))
    with pytest.raises(ValueError, match="needs positive Q"):
        solve(ns, -np.abs(reward), cont, pi, gamma=0.5, smooth=SmoothMax("pnorm", kappa=50.0))
    with pytest.raises(ValueError, match="pi_others: expected shape"):
        solve(ns, reward, cont, pi[:, :2], gamma=0.5, smooth=SmoothMax(temperature=1.0))
    with pytest.raises(ValueError, match="backend: unknown backend 'gpu'"):
        get_backend("gpu")
