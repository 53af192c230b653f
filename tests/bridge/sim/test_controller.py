from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import (
    ConstantController,
    LevelBelief,
    Observation,
    QlkController,
    ScriptedController,
)
from bridge.sim.drivers._controllers import choose_action
from qlk.demonstration import sample_demonstration
from qlk.inference import level_posterior


def _obs(state: int = 0, maps: tuple[int, int] = (0, 0), step: int = 0) -> Observation:
    return Observation(step, state, (0.0, 0.0, 0.0, 0.0, 0.0), maps)


def test_choose_action_samples_the_distribution_and_argmax() -> None:
    p = np.array([0.1, 0.6, 0.3])
    rng = np.random.default_rng(0)
    draws = np.array([choose_action(p, rng, "sample") for _ in range(20000)])
    np.testing.assert_allclose(np.bincount(draws, minlength=3) / draws.size, p, atol=0.015)
    assert choose_action(p, rng, "argmax") == 1
    a = [choose_action(p, np.random.default_rng(7), "sample") for _ in range(3)]
    assert len(set(a)) == 1  # same seed, same draw


def test_level_belief_equals_the_core_posterior(merge: Any, hierarchy: Any) -> None:
    rng = np.random.default_rng(3)
    start, _ = merge.grid.encode(-21.0, 0.0, -19.5, 3.0, 3.0)
    demo = sample_demonstration(merge.game, hierarchy, (2, 1), start=int(start), max_steps=15,
                                rng=rng)
    post = level_posterior(hierarchy, demo, levels=(0, 1, 2), gradients=False)
    beliefs = [LevelBelief(hierarchy.pi[i]) for i in (0, 1)]
    for t in range(demo.n_steps):
        for i in (0, 1):
            beliefs[i].update(int(demo.states[t]), int(demo.actions[t, i]))
            np.testing.assert_allclose(beliefs[i].probs, post.posterior[t + 1, i], atol=1e-9)
    assert beliefs[0].map_level == int(np.argmax(post.final[0]))
    sub = LevelBelief([hierarchy.pi[0][1], hierarchy.pi[0][2]], levels=(1, 2))
    sub.update(int(demo.states[0]), int(demo.actions[0, 0]))
    assert sub.map_level in (1, 2)


def test_a_switching_level_belief_is_the_forward_filter_of_a_hidden_markov_level(
    merge: Any, hierarchy: Any
) -> None:
    rng = np.random.default_rng(4)
    start, _ = merge.grid.encode(-21.0, 0.0, -19.5, 3.0, 3.0)
    demo = sample_demonstration(merge.game, hierarchy, (2, 1), start=int(start), max_steps=15,
                                rng=rng)
    eps, n = 0.3, 3
    trans = np.full((n, n), eps / (n - 1)) + (1.0 - eps - eps / (n - 1)) * np.eye(n)
    belief = LevelBelief(hierarchy.pi[1], switch=eps)
    plain = LevelBelief(hierarchy.pi[1])
    p = np.full(n, 1.0 / n)
    for t in range(demo.n_steps):
        s, a = int(demo.states[t]), int(demo.actions[t, 1])
        filtered = p * np.array([hierarchy.pi[1][k][s, a] for k in range(n)])
        p = (filtered / filtered.sum()) @ trans  # P(k_{t+1} | a_0..t)
        belief.update(s, a)
        plain.update(s, a)
        np.testing.assert_allclose(belief.probs, p, atol=1e-12)
        assert belief.probs.min() >= eps / (n - 1) - 1e-12  # never certain of one level
    assert plain.probs.max() > belief.probs.max()  # the fixed level grows more certain


def test_qlk_controller_levels(hierarchy: Any) -> None:
    c = QlkController(hierarchy.pi[0], car=1, level=2, levels="online", action="argmax")
    assert c.acting_level(_obs(maps=(0, 0))) == 1  # one above the target's MAP level 0
    assert c.acting_level(_obs(maps=(0, 1))) == 2
    assert c.acting_level(_obs(maps=(0, 2))) == 2  # capped at the highest solved level
    fixed = QlkController(hierarchy.pi[1], car=2, level=0)
    assert fixed.acting_level(_obs(maps=(2, 2))) == 0
    pr2 = QlkController(hierarchy.pi[0], car=1, level=1, allowed_levels=(1,), levels="online")
    assert pr2.acting_level(_obs(maps=(2, 0))) == 1
    s = 5
    assert c.choose(_obs(s, (0, 1)), np.random.default_rng(0)) == int(
        np.argmax(hierarchy.pi[0][2][s]))


def test_controller_validation(hierarchy: Any) -> None:
    with pytest.raises(ValueError, match="car"):
        QlkController(hierarchy.pi[0], car=3, level=0)
    with pytest.raises(ValueError, match="levels"):
        QlkController(hierarchy.pi[0], car=1, level=0, levels="adaptive")
    with pytest.raises(ValueError, match="action"):
        QlkController(hierarchy.pi[0], car=1, level=0, action="greedy")
    with pytest.raises(ValueError, match="level: 5"):
        QlkController(hierarchy.pi[0], car=1, level=5)
    with pytest.raises(ValueError, match="prior"):
        LevelBelief(hierarchy.pi[0], prior=np.array([1.0, -1.0, 1.0]))
    for bad in (-0.1, 1.0):
        with pytest.raises(ValueError, match="switch"):
            LevelBelief(hierarchy.pi[0], switch=bad)


def test_scripted_and_constant() -> None:
    s = ScriptedController([3, 4], fallback=1)
    rng = np.random.default_rng(0)
    assert [s.choose(_obs(step=t), rng) for t in range(4)] == [3, 4, 1, 1]
    assert ConstantController(0).choose(_obs(), rng) == 0
