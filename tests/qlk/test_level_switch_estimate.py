"""The maximum-likelihood switch probability with the weights held (the oracle's rho)."""

import numpy as np
import pytest

from qlk.level_dynamics import (
    marginal_loglik,
    max_likelihood_switch,
    sample_level_path,
    switch_matrix,
)


def _logliks(rho, n_demos, n_steps, gap, seed):
    """Per-step log-likelihoods of level paths drawn from the chain: 0 at the acting level,
    ``-gap`` elsewhere (``gap`` large: the levels are all but observed)."""
    rng = np.random.default_rng(seed)
    out, switches, moves = [], 0, 0
    for _ in range(n_demos):
        path = sample_level_path(rng, tuple(rng.integers(0, 3, size=2)), n_steps, rho, (0, 1, 2))
        ll = np.full((n_steps, 2, 3), -float(gap))
        ll[np.arange(n_steps)[:, None], np.arange(2)[None, :], path] = 0.0
        out.append(ll)
        switches += int((path[1:] != path[:-1]).sum())
        moves += 2 * (n_steps - 1)
    return out, switches / moves


def test_with_observed_levels_it_is_the_switch_rate_of_the_paths():
    lls, rate = _logliks(0.1, 100, 8, gap=40.0, seed=0)
    rho, value = max_likelihood_switch(lls, 3)
    assert rho == pytest.approx(rate, abs=1e-4)
    a = lambda r: sum(marginal_loglik(x, switch_matrix([r, r], 3)).sum() for x in lls)  # noqa: E731
    assert value == pytest.approx(a(rho), abs=1e-9)
    assert value >= max(a(rho - 1e-3), a(rho + 1e-3))


def test_paths_without_switches_give_rho_zero():
    lls, rate = _logliks(0.0, 50, 8, gap=3.0, seed=1)
    assert rate == 0.0
    rho, _ = max_likelihood_switch(lls, 3)
    assert rho < 1e-3
    with pytest.raises(ValueError, match="logliks: expected at least one"):
        max_likelihood_switch([], 3)
