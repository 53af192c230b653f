import numpy as np
import pytest

from qlk.demonstration import Demonstration, sample_demonstration, validate_demonstration
from qlk.game import Game
from qlk.hierarchy import QLKSettings, solve_hierarchy
from tests.qlk.helpers import random_game


def _game():
    # 0 -> (a0, a1) -> states; 3 terminal
    ns = np.array([[[0, 1], [2, 3]], [[1, 3], [3, 3]], [[2, 3], [3, 3]], [[3, 3], [3, 3]]])
    phi = np.eye(4)
    return Game(ns, np.array([0, 0, 0, 1]), (phi, phi), 0.9, stationary_actions=(0, 0))


def test_valid_demo_passes():
    game = _game()
    demo = Demonstration(states=np.array([0, 1, 3]), actions=np.array([[0, 1], [0, 1]]))
    validate_demonstration(game, demo)
    assert demo.n_steps == 2 and demo.n_agents == 2
    assert not demo.states.flags.writeable
    validate_demonstration(game, Demonstration(states=[2], actions=np.zeros((0, 2), int)))


def test_shape_errors():
    with pytest.raises(ValueError, match="actions: expected 2 rows"):
        Demonstration(states=[0, 1, 3], actions=[[0, 1]])
    with pytest.raises(ValueError, match="states: expected at least one"):
        Demonstration(states=np.array([], dtype=int), actions=np.zeros((0, 2), int))
    with pytest.raises(TypeError, match="states: expected an integer array"):
        Demonstration(states=[0.5, 1.0], actions=[[0, 1]])
    with pytest.raises(ValueError, match="states: expected 1 dimension"):
        Demonstration(states=[[0, 1]], actions=[[0, 1]])
    with pytest.raises(ValueError, match="levels: expected shape \\(2,\\)"):
        Demonstration(states=[0, 1], actions=[[0, 1]], levels=[1])
    with pytest.raises(ValueError, match="levels: expected non-negative"):
        Demonstration(states=[0, 1], actions=[[0, 1]], levels=[1, -1])


def test_validation_names_the_step():
    game = _game()
    with pytest.raises(ValueError, match="'d1': step 1: next_state\\[1, \\[0, 0\\]\\] = 1"):
        validate_demonstration(
            game, Demonstration(states=[0, 1, 3], actions=[[0, 1], [0, 0]], name="d1")
        )
    with pytest.raises(ValueError, match="states\\[1\\] = 7 is out of range"):
        validate_demonstration(game, Demonstration(states=[0, 7], actions=[[0, 1]]))
    with pytest.raises(ValueError, match="step 0: actions\\[0, 1\\] = 2 is not a legal action"):
        validate_demonstration(game, Demonstration(states=[0, 1], actions=[[0, 2]]))
    with pytest.raises(ValueError, match="step 1: transition out of terminal state 3"):
        validate_demonstration(game, Demonstration(states=[1, 3, 3], actions=[[0, 1], [0, 0]]))
    with pytest.raises(ValueError, match="actions has 3 columns, the game has 2 agents"):
        validate_demonstration(game, Demonstration(states=[0, 1], actions=[[0, 1, 0]]))


def test_sampling_is_reproducible_and_valid():
    rng = np.random.default_rng(1)
    game = random_game(rng, n_states=8, n_actions=(2, 3), n_terminal=1)
    h = solve_hierarchy(game, rng.normal(size=game.n_weights), QLKSettings())
    start = int(np.flatnonzero(~game.terminal)[0])
    a = sample_demonstration(
        game, h, (1, 2), start=start, max_steps=30, rng=np.random.default_rng(5)
    )
    b = sample_demonstration(
        game, h, (1, 2), start=start, max_steps=30, rng=np.random.default_rng(5)
    )
    validate_demonstration(game, a)
    np.testing.assert_array_equal(a.states, b.states)
    np.testing.assert_array_equal(a.actions, b.actions)
    assert a.levels.tolist() == [1, 2]
    with pytest.raises(ValueError, match="levels\\[0\\] = 5"):
        sample_demonstration(game, h, (5, 0), start=start, max_steps=3, rng=rng)
