"""Both agents of a level in one pass (qlk.backends._pair) against one agent at a time."""

import sys

import numpy as np
import pytest

from qlk.backends import get_backend
from qlk.backends._dependency_order import get_ordering
from qlk.backends._pair import solve_level_pair
from qlk.games.merge import make_merge_game, small_merge_config
from qlk.hierarchy import QLKSettings, prepare_game, solve_hierarchy
from qlk.smoothmax import SmoothMax

FAST = get_backend("fast")


@pytest.fixture(scope="module")
def merge():
    return make_merge_game(small_merge_config()).game


def test_agents_share_one_ordering(merge):
    prep = prepare_game(merge)
    active = prep.cont > 0
    o0, o1 = (get_ordering(ns, active) for ns in prep.next_state)
    assert o1.perm is o0.perm
    assert np.array_equal(o1.table, np.swapaxes(o0.table, 1, 2))


@pytest.mark.parametrize("temperature", [None, 0.6])
def test_pair_pass_equals_one_agent_at_a_time(merge, temperature):
    """Same q, policy and backup as ``solve_level`` per agent (same sums, same order)."""
    prep = prepare_game(merge)
    rng = np.random.default_rng(3)
    rewards = tuple(rng.normal(size=merge.n_states) for _ in range(2))
    pis = []
    for j in (1, 0):
        logits = rng.normal(size=(merge.n_states, merge.n_actions[j]))
        pis.append(np.exp(logits) / np.exp(logits).sum(axis=1, keepdims=True))
    lam = 1.0
    smooth = SmoothMax("lse", temperature=temperature).resolve(lam)
    pair = solve_level_pair(
        prep.next_state, rewards, prep.cont, (pis[0], pis[1]), gamma=0.9, smooth=smooth,
        tol=1e-12, max_sweeps=10_000, q_inits=(None, None), rationality=lam,
    )  # fmt: skip
    assert pair is not None
    for i in range(2):
        one = FAST.solve_level(
            prep.next_state[i], rewards[i], prep.cont, pis[i], gamma=0.9, smooth=smooth,
            tol=1e-12, rationality=lam,
        )  # fmt: skip
        assert np.max(np.abs(pair[i].q - one.q)) <= 1e-12
        assert pair[i].pi is not None and one.pi is not None
        assert np.max(np.abs(pair[i].pi - one.pi)) <= 1e-14
        assert np.max(np.abs(pair[i].backup - one.backup)) <= 1e-12


def test_pair_adjoint_equals_one_agent_at_a_time(merge, monkeypatch):
    """The gradient with both agents' adjoints in one pass equals the one-agent passes'."""
    from qlk.demonstration import sample_demonstration
    from qlk.objective import objective

    settings = QLKSettings(levels=(0, 1, 2), backend="fast", tol=1e-12, gradient="adjoint")
    theta = np.array([1.0, -0.5, 1.0, 1.0, -0.5, 1.0])
    truth = solve_hierarchy(merge, theta, settings, gradients=False)
    rng = np.random.default_rng(0)
    demos = [
        sample_demonstration(merge, truth, (k, 2 - k), start=int(s), max_steps=8, rng=rng)
        for k, s in enumerate(rng.choice(np.flatnonzero(~merge.terminal), 3))
    ]
    both = objective(merge, 0.5 * theta, demos, settings)
    adjoint = sys.modules["qlk.adjoint"]
    monkeypatch.setattr(adjoint, "_pair_adjoint", lambda *a, **k: None)
    one = objective(merge, 0.5 * theta, demos, settings)
    assert both.grad is not None and one.grad is not None
    assert np.max(np.abs(both.grad - one.grad)) <= 1e-10 * max(1.0, np.max(np.abs(one.grad)))
