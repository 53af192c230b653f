import itertools
import math

import numpy as np
import pytest

from qlk.game import Game
from qlk.hierarchy import QLKSettings, prepare_game, solve_hierarchy
from qlk.smoothmax import SmoothMax
from tests.qlk.helpers import central_diff, max_rel_error, random_game


def _softmax(x, lam):
    m = max(x)
    e = [math.exp(lam * (v - m)) for v in x]
    return [v / sum(e) for v in e]


def _brute_hierarchy(game, theta, lam, temperature, k_max, sweeps=400):
    """Pure-Python loops: ql-0 and ql-k (eq. 3-4) with lse, all agents using lam."""
    n, S = game.n_agents, game.n_states
    acts = game.n_actions
    R = [list(r) for r in game.rewards(theta)]
    term = [bool(t) for t in game.terminal]
    pi = [[None] * (k_max + 1) for _ in range(n)]
    q = [[None] * (k_max + 1) for _ in range(n)]
    for i in range(n):
        q0 = []
        for s in range(S):
            row = []
            for a in range(acts[i]):
                joint = list(game.stationary_actions)
                joint[i] = a
                row.append(0.0 if term[s] else R[i][int(game.next_state[(s, *joint)])])
            q0.append(row)
        q[i][0] = q0
        pi[i][0] = [_softmax(r, lam) for r in q0]
    for k in range(1, k_max + 1):
        for i in range(n):
            others = [j for j in range(n) if j != i]
            qk = [[0.0] * acts[i] for _ in range(S)]
            for _ in range(sweeps):
                v = []
                for s in range(S):
                    m = max(qk[s])
                    v.append(
                        m
                        + temperature
                        * math.log(sum(math.exp((x - m) / temperature) for x in qk[s]))
                    )
                new = [[0.0] * acts[i] for _ in range(S)]
                for s in range(S):
                    if term[s]:
                        continue
                    for a in range(acts[i]):
                        tot = 0.0
                        for b in itertools.product(*(range(acts[j]) for j in others)):
                            p = 1.0
                            joint = [0] * n
                            joint[i] = a
                            for j, aj in zip(others, b):
                                p *= pi[j][k - 1][s][aj]
                                joint[j] = aj
                            sp = int(game.next_state[(s, *joint)])
                            cont = 0.0 if term[sp] else 1.0
                            tot += p * (R[i][sp] + game.gamma * cont * v[sp])
                        new[s][a] = tot
                qk = new
            q[i][k] = qk
            pi[i][k] = [_softmax(r, lam) for r in qk]
    return q, pi


def test_probabilities_sum_to_one_everywhere():
    rng = np.random.default_rng(10)
    game = random_game(rng, n_states=7, n_actions=(2, 3, 2), n_terminal=2)
    theta = rng.normal(size=game.n_weights)
    h = solve_hierarchy(game, theta, QLKSettings(levels=(0, 1, 2, 3), rationality=2.0))
    for i in range(game.n_agents):
        assert len(h.pi[i]) == 4
        for k in range(4):
            p = h.pi[i][k]
            assert p.shape == (game.n_states, game.n_actions[i])
            np.testing.assert_allclose(p.sum(axis=1), 1.0, rtol=0, atol=1e-14)
            assert np.all(p > 0)
            # terminal rows: Q = 0, uniform policy
            assert np.all(h.q[i][k][game.terminal] == 0.0)
            np.testing.assert_allclose(p[game.terminal], 1.0 / game.n_actions[i])
            np.testing.assert_allclose(h.dpi[i][k].sum(axis=1), 0.0, atol=1e-12)


def test_ql0_closed_form_2x2():
    # states: 0 start, 1 "agent0 moved", 2 "agent1 moved", 3 both moved (terminal)
    ns = np.array([[[0, 2], [1, 3]], [[1, 3], [1, 3]], [[2, 2], [3, 3]], [[3, 3], [3, 3]]])
    phi0 = np.array([[0.0], [1.0], [-1.0], [2.0]])
    phi1 = np.array([[0.0], [-0.5], [1.5], [0.5]])
    game = Game(ns, np.array([0, 0, 0, 1]), (phi0, phi1), 0.9, stationary_actions=(0, 0))
    lam = 1.7
    theta = np.array([2.0, 3.0])
    h = solve_hierarchy(game, theta, QLKSettings(levels=(0,), rationality=lam))
    # agent 0: others stay (agent1 plays 0): next states from s=0 are ns[0, a, 0] = (0, 1)
    r0 = 2.0 * phi0[:, 0]
    q0 = np.array([[r0[0], r0[1]], [r0[1], r0[1]], [r0[2], r0[3]], [0.0, 0.0]])
    np.testing.assert_allclose(h.q[0][0], q0)
    e = np.exp(lam * q0)
    np.testing.assert_allclose(h.pi[0][0], e / e.sum(axis=1, keepdims=True), rtol=1e-14)
    r1 = 3.0 * phi1[:, 0]
    q1 = np.array([[r1[0], r1[2]], [r1[1], r1[3]], [r1[2], r1[2]], [0.0, 0.0]])
    np.testing.assert_allclose(h.q[1][0], q1)
    # gradient of ql-0 is the feature of the reached state
    np.testing.assert_allclose(h.dq[0][0][:, :, 0], q0 / 2.0)
    np.testing.assert_allclose(h.dq[0][0][:, :, 1], 0.0)
    np.testing.assert_allclose(h.dq[1][0][:, :, 1], q1 / 3.0)


@pytest.mark.parametrize("n_actions", [(2, 3), (2, 3, 2)])
def test_level_k_matches_brute_force(n_actions):
    rng = np.random.default_rng(11)
    game = random_game(rng, n_states=5, n_actions=n_actions, n_terminal=1, gamma=0.7)
    theta = rng.normal(size=game.n_weights)
    lam = 1.3
    settings = QLKSettings(levels=(0, 1, 2), rationality=lam, tol=1e-13)
    h = solve_hierarchy(game, theta, settings, gradients=False)
    assert h.dq is None and h.dpi is None
    q_bf, pi_bf = _brute_hierarchy(game, theta, lam, 1.0 / lam, 2, sweeps=150)
    for i in range(game.n_agents):
        for k in range(3):
            np.testing.assert_allclose(h.q[i][k], np.array(q_bf[i][k]), rtol=1e-10, atol=1e-10)
            np.testing.assert_allclose(h.pi[i][k], np.array(pi_bf[i][k]), rtol=1e-10, atol=1e-12)


def test_distinct_rationalities_use_own_lambda():
    rng = np.random.default_rng(12)
    game = random_game(rng, n_states=5, n_actions=(2, 2), gamma=0.7)
    theta = rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), rationality=(0.7, 2.5), tol=1e-13)
    h = solve_hierarchy(game, theta, settings)
    for i, lam in enumerate((0.7, 2.5)):
        q_bf, _ = _brute_hierarchy(game, theta, lam, 1.0 / lam, 2, sweeps=150)
        for k in range(3):
            np.testing.assert_allclose(h.q[i][k], np.array(q_bf[i][k]), rtol=1e-10, atol=1e-10)


_CASES = [
    ("lse", (2, 3), 1.5, SmoothMax("lse")),
    ("lse3", (2, 2, 3), (1.0, 2.0, 1.5), SmoothMax("lse", temperature=0.8)),
    ("pnorm", (2, 3), 2.0, SmoothMax("pnorm", kappa=30.0)),
    ("pnorm3", (3, 2, 2), (1.0, 3.0, 1.0), SmoothMax("pnorm", kappa=40.0)),
]


@pytest.mark.parametrize("case", _CASES, ids=[c[0] for c in _CASES])
def test_hierarchy_gradients_match_finite_differences(case):
    _, n_actions, lam, smooth = case
    rng = np.random.default_rng(13)
    positive = smooth.kind == "pnorm"
    game = random_game(
        rng, n_states=6, n_actions=n_actions, n_terminal=1, gamma=0.75, positive=positive
    )
    theta = rng.uniform(0.3, 1.0, game.n_weights) if positive else rng.normal(size=game.n_weights)
    settings = QLKSettings(levels=(0, 1, 2), rationality=lam, smooth=smooth, tol=1e-13)
    h = solve_hierarchy(game, theta, settings)

    def flat(t, attr):
        hh = solve_hierarchy(game, t, settings, gradients=False)
        return np.concatenate([np.ravel(x) for row in getattr(hh, attr) for x in row])

    for attr, dattr in (("q", "dq"), ("pi", "dpi")):
        num = central_diff(lambda t, a=attr: flat(t, a), theta, h=1e-5)
        ana = np.concatenate(
            [x.reshape(-1, game.n_weights) for row in getattr(h, dattr) for x in row]
        )
        assert max_rel_error(ana, num) <= 1e-6, attr


def test_warm_start_gives_same_result():
    rng = np.random.default_rng(14)
    game = random_game(rng, n_states=6, n_actions=(3, 2))
    theta = rng.normal(size=game.n_weights)
    settings = QLKSettings(rationality=(1.0, 2.0), tol=1e-12)
    h0 = solve_hierarchy(game, theta, settings)
    theta2 = theta + 0.01
    cold = solve_hierarchy(game, theta2, settings)
    warm = solve_hierarchy(game, theta2, settings, warm=h0)
    assert warm.total_sweeps < cold.total_sweeps
    for i in range(2):
        for k in range(3):
            np.testing.assert_allclose(warm.q[i][k], cold.q[i][k], atol=1e-10)
            np.testing.assert_allclose(warm.dq[i][k], cold.dq[i][k], atol=1e-10)
    # a warm hierarchy without gradients is fine too
    nograd = solve_hierarchy(game, theta, settings, gradients=False)
    again = solve_hierarchy(game, theta2, settings, warm=nograd)
    np.testing.assert_allclose(again.dq[0][2], cold.dq[0][2], atol=1e-10)


def test_prepared_game_is_cached_and_ordered():
    rng = np.random.default_rng(15)
    game = random_game(rng, n_states=4, n_actions=(2, 3, 4))
    prep = prepare_game(game)
    assert prepare_game(game) is prep
    ns1 = prep.next_state[1]
    assert ns1.shape == (4, 3, 8)
    for s, a0, a1, a2 in itertools.product(range(4), range(2), range(3), range(4)):
        assert ns1[s, a1, a0 * 4 + a2] == game.next_state[s, a0, a1, a2]
    assert prep.others[1] == (0, 2)


def test_pnorm_refusal_and_positive_q():
    rng = np.random.default_rng(16)
    game = random_game(rng, n_states=4, n_actions=(3, 3), gamma=0.9, positive=True)
    theta = np.ones(game.n_weights)
    bad = QLKSettings(smooth=SmoothMax("pnorm", kappa=5.0))
    with pytest.raises(ValueError, match=r"gamma \* \|A\|\*\*\(1/kappa\) = .* >= 1"):
        solve_hierarchy(game, theta, bad)
    ok = QLKSettings(smooth=SmoothMax("pnorm", kappa=100.0))
    with pytest.raises(ValueError, match="p-norm smooth max needs positive Q"):
        solve_hierarchy(game, -theta, ok)


def test_settings_validation():
    with pytest.raises(ValueError, match="levels: expected at least one"):
        QLKSettings(levels=())
    with pytest.raises(ValueError, match="levels: expected distinct non-negative"):
        QLKSettings(levels=(0, 1, 1))
    with pytest.raises(ValueError, match="levels: expected distinct non-negative"):
        QLKSettings(levels=(-1, 1))
    with pytest.raises(ValueError, match="rationality"):
        QLKSettings(rationality=0.0)
    with pytest.raises(ValueError, match="rationality"):
        QLKSettings(rationality=(1.0, -2.0))
    with pytest.raises(ValueError, match="tol"):
        QLKSettings(tol=0.0)
    with pytest.raises(ValueError, match="max_sweeps"):
        QLKSettings(max_sweeps=0)
    with pytest.raises(ValueError, match="backend: unknown backend 'cuda'"):
        QLKSettings(backend="cuda")
    with pytest.raises(TypeError, match="smooth"):
        QLKSettings(smooth="lse")  # type: ignore[arg-type]
    with pytest.raises(TypeError):
        QLKSettings(0, 1)  # type: ignore[misc]
    assert QLKSettings(levels=(2, 0)).levels == (0, 2)
    s = QLKSettings(rationality=(1.0, 2.0))
    assert s.rationalities(2) == (1.0, 2.0)
    with pytest.raises(ValueError, match="rationality: expected 1 or 3 values"):
        s.rationalities(3)
    rng = np.random.default_rng(0)
    game = random_game(rng)
    with pytest.raises(ValueError, match="weights: expected shape"):
        solve_hierarchy(game, np.ones(3), QLKSettings())
    with pytest.raises(RuntimeError, match="not converged"):
        solve_hierarchy(game, np.ones(4), QLKSettings(max_sweeps=2))


def test_gradient_method_resolution_and_bad_value():
    assert QLKSettings(backend="fast").gradient_method == "adjoint"
    assert QLKSettings(backend="reference").gradient_method == "forward"
    assert QLKSettings(backend="fast", gradient="forward").gradient_method == "forward"
    with pytest.raises(ValueError, match="gradient: unknown method"):
        QLKSettings(gradient="backward")
