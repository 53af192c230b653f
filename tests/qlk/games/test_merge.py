import numpy as np
import pytest

from qlk.games.merge import (
    STEP,
    MergeConfig,
    make_merge_game,
    recovery_weights,
    small_merge_config,
)


@pytest.fixture(scope="module")
def small():
    return make_merge_game(small_merge_config())


def _scalar_step(cfg, cells, a1, a2):
    """Reference dynamics written with plain Python scalars."""
    c1, y1, c2, j1, j2 = cells
    d1 = cfg.level_changes(1)[a1 // 2]
    d2 = cfg.level_changes(2)[a2]
    j1n = min(max(j1 + d1, 0), cfg.n_v1 - 1)
    j2n = min(max(j2 + d2, 0), cfg.n_v2 - 1)
    return (
        min(c1 + j1n, cfg.n_x1 - 1),
        min(y1 + a1 % 2, cfg.n_y1 - 1),
        min(c2 + j2n, cfg.n_x2 - 1),
        j1n,
        j2n,
    )


def test_default_is_the_papers_grid():
    cfg = MergeConfig()
    assert cfg.shape == (50, 4, 50, 5, 5)
    assert cfg.n_states == 250_000
    assert cfg.step == STEP == 0.5
    assert cfg.dv1 == pytest.approx(3.0)
    assert cfg.dx1 == pytest.approx(1.5)
    mg = make_merge_game()
    assert mg.game.n_actions == (10, 5)
    assert mg.game.next_state.dtype == np.int32
    assert mg.game.n_features == (3, 3)
    assert mg.game.stationary_actions == (4, 2)
    assert mg.game.action_names[0][4] == "a+0/keep"


def test_transitions_match_scalar_reference(small):
    cfg, grid, game = small.config, small.grid, small.game
    rng = np.random.default_rng(0)
    for s in rng.choice(game.n_states, 300, replace=False):
        cells = tuple(int(c) for c in grid.cells(s))
        for a1 in range(game.n_actions[0]):
            for a2 in range(game.n_actions[1]):
                got = int(game.next_state[s, a1, a2])
                if game.terminal[s]:
                    assert got == s
                else:
                    assert got == int(grid.cell_index(*_scalar_step(cfg, cells, a1, a2)))


def test_hand_checked_transition_default():
    mg = make_merge_game()
    g = mg.grid
    s = int(g.cell_index(10, 0, 0, 2, 1))  # x1=-45 m, 6 m/s; x2=-60 m, 3 m/s
    a1 = 3 * 2 + 1  # +6 m/s^2 and merge
    a2 = 1  # -6 m/s^2
    s2 = int(mg.game.next_state[s, a1, a2])
    assert tuple(int(c) for c in g.cells(s2)) == (13, 1, 0, 3, 0)
    x1, lat1, x2, v1, v2 = g.decode(s2)
    assert (x1, lat1, x2, v1, v2) == pytest.approx((-45 + 9 * 0.5, 4 / 3, -60, 9, 0))


def test_terminal_states(small):
    cfg, g, game = small.config, small.grid, small.game
    # collision: car 1 in the target lane level with car 2
    assert game.terminal[g.cell_index(3, 3, 3, 0, 0)]
    # side by side but car 1 still in its own lane: no collision
    assert not game.terminal[g.cell_index(3, 0, 3, 0, 0)]
    # lateral cell 1 (1.33 m) does not overlap car 2 (width 1.8 m, lane width 4 m)
    assert not game.terminal[g.cell_index(3, 1, 3, 0, 0)]
    assert game.terminal[g.cell_index(3, 2, 3, 0, 0)]
    # car 1 past the lane end while not merged (x = 1.5 m > 0)
    assert game.terminal[g.cell_index(9, 2, 0, 1, 1)]
    assert not game.terminal[g.cell_index(9, 3, 0, 1, 1)]
    # lane end itself (x = 0) is not yet out of the lane
    assert not game.terminal[g.cell_index(8, 0, 0, 1, 1)]
    # both exited
    assert game.terminal[g.cell_index(9, 3, 9, 0, 0)]
    # absorbing
    t = np.flatnonzero(game.terminal)
    assert np.all(game.next_state[t] == t[:, None, None])
    assert cfg.lane_end == 0.0


def test_features(small):
    g, game = small.grid, small.game
    phi1, phi2 = game.features
    live = ~game.terminal
    assert np.all(phi1 >= 0) and np.all(phi2 >= 0)
    assert phi1[live, 0].max() == pytest.approx(2.0)
    assert phi2[live, 0].max() == pytest.approx(1.0)
    # far apart, merged, at rest: fully safe, no braking needed, progress = lateral term 1
    s = int(g.cell_index(8, 3, 0, 0, 0))
    assert phi1[s] == pytest.approx([1.0, 0.0, 2.0])
    assert phi2[s] == pytest.approx([0.0, 0.0, (min(12 - 5, 6) / 6) ** 2])
    # unmerged car 1 at 6 m/s, 3 m before the lane end: a_req = 36 / 6 = 6 = a_max
    s = int(g.cell_index(6, 0, 0, 2, 0))
    assert phi1[s, 1] == pytest.approx(1.0)
    # safety: lane end 3 m away, car 2 at 4 m (longitudinal) x 2.2 m (lateral) gap
    assert phi1[s, 2] == pytest.approx((3 / 6) ** 2 + (np.hypot(4.0, 2.2) / 6) ** 2)
    # at 3 m/s: a_req = 9 / 6 = 1.5 -> (1.5 / 6)^2
    s = int(g.cell_index(6, 0, 0, 1, 0))
    assert phi1[s, 1] == pytest.approx((1.5 / 6) ** 2)
    # car 2 closing on a merged car 1 ahead: gap 9 - 5 = 4 m at 6 m/s -> a_req = 4.5
    s = int(g.cell_index(8, 3, 2, 0, 2))
    assert phi2[s, 1] == pytest.approx((4.5 / 6) ** 2)


def test_encode_decode_roundtrip(small):
    g = small.grid
    s = np.arange(small.game.n_states)
    s2, err = g.encode(*g.decode(s))
    assert np.array_equal(s2, s)
    assert err.shape == (s.size, 5)
    assert np.all(err < 1e-9)


def test_encode_nearest_and_clipping():
    g = make_merge_game(small_merge_config()).grid
    s, err = g.encode(-10.4, 1.0, -30.0, 2.0, 7.0)
    assert tuple(int(c) for c in g.cells(s)) == (1, 1, 0, 1, 2)
    assert err == pytest.approx([0.1, 1 / 3, 18.0, 1.0, 1.0])
    with pytest.raises(ValueError, match="v1"):
        g.encode(0, 0, 0, np.nan, 0)


def test_infer_action(small):
    g, game = small.grid, small.game
    rng = np.random.default_rng(1)
    for s in rng.choice(game.n_states, 200, replace=False):
        a1 = int(rng.integers(game.n_actions[0]))
        a2 = int(rng.integers(game.n_actions[1]))
        s_next = int(game.next_state[s, a1, a2])
        got = g.infer_action(int(s), s_next)
        assert got is not None
        assert int(game.next_state[s, got[0], got[1]]) == s_next
    # an unreachable successor: jump back upstream
    s = int(g.cell_index(5, 0, 5, 1, 1))
    assert g.infer_action(s, int(g.cell_index(0, 0, 0, 1, 1))) is None
    # ties resolved toward the smallest acceleration, keeping the lane
    s_term = int(g.cell_index(3, 3, 3, 0, 0))
    assert g.infer_action(s_term, s_term) == game.stationary_actions
    with pytest.raises(ValueError, match="s_next"):
        g.infer_action(0, 10**9)


@pytest.mark.parametrize(
    ("kw", "match"),
    [
        (dict(n_x1=1), "n_x1"),
        (dict(n_v2=2.0), "n_v2"),
        (dict(lane_width=-1.0), "lane_width"),
        (dict(gamma=1.0), "gamma"),
        (dict(accelerations=(-6.0, 6.0)), "accelerations"),
        (dict(accelerations=(-3.0, 0.0)), "accelerations"),
        (dict(lane_end=100.0), "lane_end"),
        (dict(d_safe=float("inf")), "d_safe"),
        (dict(crash_feature="yes"), "crash_feature"),
        (dict(crash_feature=1), "crash_feature"),
        (dict(crash_weight=-10.0), "crash_weight: needs crash_feature"),
        (dict(crash_feature=True, crash_weight=1.0), "crash_weight"),
        (dict(crash_feature=True, crash_weight=float("nan")), "crash_weight"),
        (dict(crash_feature=True, crash_weight="high"), "crash_weight"),
    ],
)
def test_config_validation(kw, match):
    with pytest.raises((ValueError, TypeError), match=match):
        MergeConfig(**kw)


def test_config_is_keyword_only():
    with pytest.raises(TypeError):
        MergeConfig(50)  # type: ignore[misc]


def test_track_follows_a_grid_trajectory_exactly(small):
    g, game = small.grid, small.game
    rng = np.random.default_rng(2)
    s = int(g.cell_index(0, 0, 1, 1, 1))
    states = [s]
    for _ in range(5):
        s = int(game.next_state[s, int(rng.integers(6)), int(rng.integers(3))])
        states.append(s)
    cont = g.decode(np.array(states))
    got, actions, err = g.track(*cont)
    assert np.array_equal(got, states)
    assert np.all(err < 1e-9)
    for t in range(5):
        assert int(game.next_state[got[t], actions[t, 0], actions[t, 1]]) == got[t + 1]


def test_track_noisy_recording_is_consistent(small):
    g, game = small.grid, small.game
    t = np.arange(8) * STEP
    x1 = -11.0 + 2.6 * t
    x2 = -10.0 + 3.3 * t
    got, actions, err = g.track(x1, np.linspace(0, 4, 8), x2, np.full(8, 2.6), np.full(8, 3.3))
    for k in range(7):
        assert int(game.next_state[got[k], actions[k, 0], actions[k, 1]]) == got[k + 1]
    assert err[:, 0].max() < 3.0
    with pytest.raises(ValueError, match="lat1"):
        g.track(x1, x1[:3], x2, x1, x2)


def test_absorbing_terminal_states_keep_their_reward(small):
    assert small.config.terminal_reward == "once"  # the default: the paper's game
    absorbing = make_merge_game(small_merge_config(terminal_reward="absorbing"))
    term = small.game.terminal
    assert np.array_equal(term, absorbing.game.terminal)
    for a, b in zip(absorbing.game.features, small.game.features):
        assert np.array_equal(a[~term], b[~term])  # live states: the features themselves
        assert np.allclose(a[term], b[term] / (1.0 - small.config.gamma))  # R / (1 - gamma)
    with pytest.raises(ValueError, match="terminal_reward"):
        small_merge_config(terminal_reward="never")


@pytest.mark.parametrize("terminal_reward", ["absorbing", "once"])
def test_a_per_step_bias_changes_a_level_solve_only_with_terminal_rewards_once(terminal_reward):
    """Shift invariance of one ql-k level solve (eq. 3) against given policies of the other.

    A constant reward ``c`` per step (kept in absorbing terminal states) shifts every action
    value by ``c / (1 - gamma)`` and leaves the policy alone; with terminal states worth 0
    afterwards, ending the game becomes attractive.
    """
    from qlk.backends import get_backend
    from qlk.hierarchy import prepare_game, quantal_policy
    from qlk.smoothmax import SmoothMax

    mg = make_merge_game(small_merge_config(terminal_reward=terminal_reward))
    game, gamma, lam = mg.game, mg.config.gamma, 2.0
    prep = prepare_game(game)
    reward = game.rewards(np.array([1.0, -1.0, 2.0, 1.0, -1.0, 2.0]))[0]
    const = np.ones(game.n_states)
    if terminal_reward == "absorbing":
        const[game.terminal] /= 1.0 - gamma
    n_b = prep.next_state[0].shape[2]
    pi_other = np.full((game.n_states, n_b), 1.0 / n_b)
    solve = get_backend("reference").solve_level
    sols = [solve(prep.next_state[0], reward + c * const, prep.cont, pi_other, gamma=gamma,
                  smooth=SmoothMax().resolve(lam), tol=1e-12) for c in (0.0, -1.0)]  # fmt: skip
    live = ~game.terminal
    dq = sols[1].q[live] - sols[0].q[live]
    gap = np.abs(quantal_policy(sols[1].q, lam) - quantal_policy(sols[0].q, lam))[live].max()
    if terminal_reward == "absorbing":
        assert np.allclose(dq, -1.0 / (1.0 - gamma), atol=1e-9)
        assert gap < 1e-9
    else:
        assert gap > 1e-2


@pytest.fixture(scope="module")
def crash():
    return make_merge_game(small_merge_config(crash_feature=True))


def test_crash_feature_is_one_in_collision_and_ran_out_states_only(small, crash):
    g, game = crash.grid, crash.game
    assert small.config.crash_feature is False  # default: the paper's three features
    assert small.game.feature_names == (("progress", "comfort", "safety"),) * 2
    assert game.feature_names == (("progress", "comfort", "safety", "crash"),) * 2
    assert game.n_features == (4, 4)
    phi1, phi2 = game.features
    for s, want in [
        (g.cell_index(3, 3, 3, 0, 0), 1.0),  # collision: merged, level with car 2
        (g.cell_index(3, 2, 3, 0, 0), 1.0),  # collision: lateral cell 2 overlaps car 2
        (g.cell_index(9, 2, 0, 1, 1), 1.0),  # car 1 ran out of its lane (x = 1.5 m > 0)
        (g.cell_index(9, 0, 9, 0, 0), 1.0),  # ran out, car 2 exited: still a failure
        (g.cell_index(9, 3, 9, 0, 0), 0.0),  # both exited: terminal, no failure
        (g.cell_index(9, 3, 3, 0, 0), 0.0),  # car 1 exited merged: no collision with car 2
        (g.cell_index(3, 0, 3, 0, 0), 0.0),  # side by side in their own lanes: live
        (g.cell_index(8, 0, 0, 1, 1), 0.0),  # at the lane end (x = 0): live
    ]:
        assert phi1[int(s), 3] == want and phi2[int(s), 3] == want, s
    # the failure states are exactly the terminal states that are not both-exited
    c1, _, c2, _, _ = g.cells(np.arange(game.n_states))
    both_exited = (c1 == crash.config.n_x1 - 1) & (c2 == crash.config.n_x2 - 1)
    failure = game.terminal & ~(both_exited & (phi1[:, 3] == 0))
    assert np.array_equal(phi1[:, 3] == 1.0, failure)
    assert set(np.unique(phi1[:, 3])) == {0.0, 1.0}
    assert np.array_equal(phi1[:, 3] == 1.0, crash.collision | crash.ran_out)
    assert crash.collision[int(g.cell_index(3, 3, 3, 0, 0))]
    assert crash.ran_out[int(g.cell_index(9, 2, 0, 1, 1))]
    assert not (crash.collision | crash.ran_out)[int(g.cell_index(9, 3, 9, 0, 0))]
    assert np.array_equal(phi1[:, 3], phi2[:, 3])
    # the other features, the terminal rule and the dynamics are the 3-feature game's
    assert np.array_equal(game.terminal, small.game.terminal)
    assert np.array_equal(game.next_state, small.game.next_state)
    for a, b in zip(game.features, small.game.features):
        assert np.array_equal(a[:, :3], b)


def test_crash_feature_with_absorbing_terminal_states_is_scaled_like_the_others(small):
    cfg = small_merge_config(crash_feature=True, terminal_reward="absorbing")
    game = make_merge_game(cfg).game
    term = game.terminal
    once = make_merge_game(small_merge_config(crash_feature=True)).game
    assert np.allclose(game.features[0][term, 3], once.features[0][term, 3] / (1 - cfg.gamma))
    assert game.features[0][term, 3].max() == pytest.approx(1.0 / (1 - cfg.gamma))


def test_a_zero_crash_price_is_the_three_feature_game(small, crash):
    from qlk.hierarchy import QLKSettings, solve_hierarchy

    w = [np.array([1.0, -0.5, -1.0]), np.array([1.0, -1.0, 0.5])]
    settings = QLKSettings(levels=(0, 1, 2), tol=1e-12)
    h3 = solve_hierarchy(small.game, small.game.join_weights(w), settings, gradients=False)
    h4 = solve_hierarchy(crash.game, crash.game.join_weights([np.append(x, 0.0) for x in w]),
                         settings, gradients=False)  # fmt: skip
    hp = solve_hierarchy(crash.game, crash.game.join_weights([np.append(x, -10.0) for x in w]),
                         settings, gradients=False)  # fmt: skip
    for i in range(2):
        for k in range(3):
            assert np.max(np.abs(h3.pi[i][k] - h4.pi[i][k])) <= 1e-12
    # a crash price moves ql-0 away from failure states one step ahead
    g = crash.grid
    s = int(g.cell_index(1, 1, 1, 1, 1))  # car 1 one lateral cell before overlapping car 2
    keep, merge = 2 * 1, 2 * 1 + 1  # zero acceleration, keep / merge
    assert crash.game.features[0][int(crash.game.next_state[s, merge, 1]), 3] == 1.0
    assert crash.game.features[0][int(crash.game.next_state[s, keep, 1]), 3] == 0.0
    assert hp.pi[0][0][s, merge] < 0.01 * h4.pi[0][0][s, merge]


def test_recovery_weights_keep_the_three_original_features():
    got = recovery_weights([[1.0, -2.0, 3.0, -40.0], [4.0, -5.0, 6.0]])
    assert [list(w) for w in got] == [[1.0, -2.0, 3.0], [4.0, -5.0, 6.0]]
    names = [("crash", "progress", "comfort", "safety")]
    by_name = recovery_weights([[9.0, 1.0, -2.0, 3.0]], names)
    assert list(by_name[0]) == [1.0, -2.0, 3.0]
    with pytest.raises(ValueError, match="weights\\[0\\]"):
        recovery_weights([[1.0, 2.0]])
    with pytest.raises(ValueError, match="weights\\[0\\]"):
        recovery_weights([[1.0, 2.0, 3.0]], [("progress", "comfort", "speed")])
