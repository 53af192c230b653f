import numpy as np
import pytest

from qlk.game import Game


def _kw(**over):
    ns = np.zeros((3, 2, 2), dtype=int)
    ns[0] = [[1, 2], [2, 1]]
    kw = dict(
        next_state=ns,
        terminal=np.array([0, 0, 1]),
        features=(np.ones((3, 2)), np.ones((3, 1))),
        gamma=0.9,
        stationary_actions=(0, 1),
    )
    kw.update(over)
    return kw


def test_valid_game_shapes_and_weights():
    g = Game(**_kw())
    assert g.n_agents == 2 and g.n_states == 3 and g.n_actions == (2, 2)
    assert g.n_features == (2, 1) and g.n_weights == 3
    assert g.agent_names == ("agent0", "agent1") and g.feature_names[0] == ("f0", "f1")
    assert not g.next_state.flags.writeable and g.terminal.dtype == bool
    w = g.split_weights([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(g.join_weights(w), [1.0, 2.0, 3.0])
    r0, r1 = g.rewards([1.0, 2.0, 3.0])
    np.testing.assert_array_equal(r0, 3.0)
    np.testing.assert_array_equal(r1, 3.0)


def test_bad_games():
    ns = _kw()["next_state"].copy()
    ns[1, 1, 0] = 5
    with pytest.raises(ValueError, match=r"next_state\[1, 1, 0\] = 5 is out of range \[0, 3\)"):
        Game(**_kw(next_state=ns))
    with pytest.raises(TypeError, match="next_state: expected an integer array"):
        Game(**_kw(next_state=np.zeros((3, 2, 2))))
    with pytest.raises(ValueError, match="next_state: expected shape"):
        Game(**_kw(next_state=np.zeros((3, 2), dtype=int)))
    with pytest.raises(ValueError, match="terminal: expected shape"):
        Game(**_kw(terminal=np.zeros(2)))
    with pytest.raises(ValueError, match="terminal: expected booleans"):
        Game(**_kw(terminal=np.array([0, 2, 0])))
    with pytest.raises(ValueError, match="features: expected 2 arrays"):
        Game(**_kw(features=(np.ones((3, 2)),)))
    with pytest.raises(ValueError, match=r"features\[1\]: expected shape \(3, F_1\)"):
        Game(**_kw(features=(np.ones((3, 2)), np.ones((4, 1)))))
    with pytest.raises(ValueError, match=r"features\[0\]: non-finite value at state 1"):
        Game(**_kw(features=(np.array([[0.0, 0], [np.inf, 0], [0, 0]]), np.ones((3, 1)))))
    with pytest.raises(ValueError, match="gamma"):
        Game(**_kw(gamma=1.0))
    with pytest.raises(ValueError, match=r"stationary_actions\[1\] = 2 is out of range"):
        Game(**_kw(stationary_actions=(0, 2)))
    with pytest.raises(ValueError, match="agent_names: expected 2 names"):
        Game(**_kw(agent_names=("a",)))
    g = Game(**_kw())
    with pytest.raises(ValueError, match="weights: expected shape"):
        g.split_weights([1.0])
    with pytest.raises(ValueError, match="weights: non-finite"):
        g.split_weights([1.0, np.nan, 0.0])
    with pytest.raises(ValueError, match=r"weights\[1\]: expected shape"):
        g.join_weights([[1.0, 2.0], [1.0, 2.0]])
