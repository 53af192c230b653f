"""Reusable scratch buffers of the fast path (qlk.backends._workspace)."""

import threading
from dataclasses import replace

import numpy as np

from qlk.backends import _workspace as W
from qlk.demonstration import sample_demonstration
from qlk.hierarchy import QLKSettings, solve_hierarchy
from qlk.objective import objective
from tests.qlk.helpers import random_game


def test_same_name_and_shape_is_the_same_buffer_and_zero_clears_it():
    W.clear_scratch()
    a = W.scratch("t.a", (4, 3))
    a[:] = 7.0
    assert W.scratch("t.a", (4, 3)) is a
    z = W.scratch("t.a", (4, 3), zero=True)
    assert z is a and not z.any()
    assert W.scratch("t.a", (4, 3), np.int32) is not a  # dtype is part of the key
    assert W.scratch_bytes() == a.nbytes + 4 * 3 * 4
    W.clear_scratch()
    assert W.scratch_bytes() == 0


def test_a_name_keeps_its_most_recent_shapes_only():
    W.clear_scratch()
    first = W.scratch("t.b", (1,))
    for n in range(2, 2 + W.PER_NAME):
        W.scratch("t.b", (n,))
    assert W.scratch("t.b", (1,)) is not first  # the oldest was dropped
    assert W.scratch_bytes() == 8 * sum(range(2 + 1, 2 + W.PER_NAME)) + 8  # (1,) is back
    recent = W.scratch("t.b", (W.PER_NAME + 1,))
    assert W.scratch("t.b", (W.PER_NAME + 1,)) is recent
    W.clear_scratch()


def test_buffers_are_per_thread():
    W.clear_scratch()
    mine = W.scratch("t.c", (5,))
    other: list[np.ndarray] = []
    th = threading.Thread(target=lambda: other.append(W.scratch("t.c", (5,))))
    th.start()
    th.join()
    assert other[0] is not mine
    W.clear_scratch()


def test_adjoint_gradient_is_identical_when_buffers_are_reused_across_games():
    """Interleaving two games (different buffer shapes) and repeating gives equal bits."""
    rng = np.random.default_rng(5)
    settings = QLKSettings(levels=(0, 1, 2), rationality=1.0, backend="fast")
    problems = []
    for n_states in (15, 22):
        game = random_game(rng, n_states=n_states, n_actions=(3, 2), n_terminal=2)
        theta = rng.normal(size=game.n_weights)
        hier = solve_hierarchy(game, theta, settings, gradients=False)
        demos = [
            sample_demonstration(game, hier, (k, 2 - k), start=int(s), max_steps=6, rng=rng)
            for k, s in enumerate(np.flatnonzero(~game.terminal)[:3])
        ]
        problems.append((game, theta, demos))
    adjoint = replace(settings, gradient="adjoint")
    W.clear_scratch()
    first = [objective(g, th, d, adjoint).grad for g, th, d in problems]
    assert W.scratch_bytes() > 0  # the adjoint really used the pool
    again = [objective(g, th, d, adjoint).grad for g, th, d in problems]
    W.clear_scratch()
    fresh = [objective(g, th, d, adjoint).grad for g, th, d in problems]
    for a, b, c in zip(first, again, fresh, strict=True):
        assert np.any(a != 0.0)
        assert np.array_equal(a, b) and np.array_equal(a, c)
