"""Known drivers whose level changes during an interaction; beliefs that take the model's rho."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import LevelChain, Observation, load_driver_model, make_factory
from bridge.sim.drivers._driver_models import belief_switch
from bridge.sim.drivers._level_sources import chain_generator
from qlk.level_chain import sample_level_path
from tests.bridge.sim.conftest import write_model

W = [[1.0, -0.5, 3.0], [0.5, -1.0, 3.0]]


def _obs(step: int) -> Observation:
    return Observation(step, 0, (0.0, 0.0, 0.0, 0.0, 0.0), (1, 1))


def test_the_chain_drawn_step_by_step_is_the_whole_path_drawn_at_once() -> None:
    chain = LevelChain(1, 0.3, (0, 1, 2), np.random.default_rng(5))
    steps = [chain.level_at(t) for t in range(60)]
    whole = sample_level_path(np.random.default_rng(5), [1], 60, 0.3, (0, 1, 2))[:, 0]
    assert steps == whole.tolist()
    assert chain.level_at(10) == steps[10]  # asking again draws nothing
    assert len(set(steps)) > 1


def test_switching_drivers_act_at_their_own_seeded_chains(tmp_path: Any) -> None:
    dm = load_driver_model(write_model(tmp_path / "m.json", crash_feature=False, weights=W))
    pair = make_factory(dm, fixed_levels=(0, 2), seed=7, level_chain=0.2)("live00003", None)
    for car, ctrl in ((1, pair.merger), (2, pair.target)):
        got = [ctrl.acting_level(_obs(t)) for t in range(40)]  # type: ignore[attr-defined]
        first = (0, 2)[car - 1]
        want = sample_level_path(chain_generator(7, "live00003", car), [first], 40, 0.2,
                                 dm.levels)[:, 0]  # fmt: skip
        assert got == want.tolist() and got[0] == first
    fixed = make_factory(dm, fixed_levels=(0, 2), seed=7)("live00003", None)
    assert {fixed.merger.acting_level(_obs(t)) for t in range(40)} == {0}  # type: ignore[attr-defined]


def test_a_level_chain_needs_ql_k_drivers_at_assigned_levels(tmp_path: Any) -> None:
    dm = load_driver_model(write_model(tmp_path / "m.json", crash_feature=False, weights=W))
    with pytest.raises(ValueError, match="level_chain"):
        make_factory(dm, levels="online", level_chain=0.1)
    with pytest.raises(ValueError, match="level_chain"):
        make_factory(dm, fixed_levels=(0, 1), level_chain=1.0)
    pr2 = load_driver_model(write_model(tmp_path / "p.json", crash_feature=False, weights=W,
                                        algorithm="pr2"))  # fmt: skip
    with pytest.raises(ValueError, match="level_chain"):
        make_factory(pr2, level_chain=0.1)


def test_beliefs_take_the_models_rho_unless_a_level_switch_is_given(tmp_path: Any) -> None:
    dm = load_driver_model(write_model(tmp_path / "m.json", crash_feature=False, weights=W))
    assert belief_switch(dm) == (0.0, 0.0)
    markov = dataclasses.replace(dm, model=dataclasses.replace(dm.model, level_switch=(0.1, 0.3)))
    assert belief_switch(markov) == (0.1, 0.3)
    assert belief_switch(markov, 0.24) == (0.24, 0.24)
    pair = make_factory(markov, levels="online")("p", None)
    assert pair.beliefs is not None
    assert (pair.beliefs[0].switch, pair.beliefs[1].switch) == (0.1, 0.3)
