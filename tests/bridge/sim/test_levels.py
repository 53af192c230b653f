"""Where a ql-k driver's level comes from: the prior, fixed, common and online rules."""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import pytest

from bridge.sim.drivers import (
    DriverModel,
    Observation,
    QlkController,
    load_driver_model,
    make_factory,
)
from bridge.sim.drivers._level_sources import level_population, pair_generator
from tests.bridge.sim.conftest import write_model


class _Model:
    def __init__(self, posteriors: Any, levels: tuple[int, ...], extra: Any = None) -> None:
        self.posteriors = np.asarray(posteriors, dtype=float)
        self.levels = levels
        self.extra = extra or {}


POST = [[[0.1, 0.8, 0.1], [0.7, 0.2, 0.1]],
        [[0.0, 0.0, 1.0], [0.0, 1.0, 0.0]]]  # fmt: skip


def test_population_keeps_the_pairing_of_the_training_pairs(merge: Any, hierarchy: Any) -> None:
    dm = DriverModel(_Model(POST, (0, 1, 2)), "qlk", merge, hierarchy, (0, 1, 2))
    joint = level_population(dm)
    p0, p1 = np.asarray(POST[0]), np.asarray(POST[1])
    expected = 0.5 * (np.outer(p0[0], p0[1]) + np.outer(p1[0], p1[1]))
    np.testing.assert_allclose(joint, expected, atol=1e-15)
    # the marginals alone would put mass on (2, 0); the pairing of pair 1 is (2, 1)
    assert joint[2, 1] > joint[2, 0]


def test_population_of_a_true_model_is_its_level_pairs(merge: Any, hierarchy: Any) -> None:
    model = _Model(np.zeros((0, 2, 3)), (0, 1, 2), extra={"level_pairs": [[0, 1], [2, 1]]})
    joint = level_population(DriverModel(model, "qlk", merge, hierarchy, (0, 1, 2)))
    assert joint[0, 1] == joint[2, 1] == 0.5 and joint.sum() == 1.0
    bad = _Model(np.zeros((0, 2, 3)), (0, 1, 2), extra={"level_pairs": [[0, 3]]})
    with pytest.raises(ValueError, match="level_pairs"):
        level_population(DriverModel(bad, "qlk", merge, hierarchy, (0, 1, 2)))
    none = _Model(np.zeros((0, 2, 3)), (0, 1, 2))
    np.testing.assert_allclose(
        level_population(DriverModel(none, "qlk", merge, hierarchy, (0, 1, 2))), 1.0 / 9
    )


def test_prior_levels_are_drawn_per_pair_and_kept(merge: Any, hierarchy: Any) -> None:
    dm = DriverModel(_Model(POST, (0, 1, 2)), "qlk", merge, hierarchy, (0, 1, 2))
    factory = make_factory(dm, levels="prior", seed=3)
    draws = [factory(f"p{i}", None).levels for i in range(400)]
    # the same pair id and seed draw the same levels, whatever was drawn before
    assert make_factory(dm, levels="prior", seed=3)("p7", None).levels == draws[7]
    assert len({make_factory(dm, levels="prior", seed=s)("p7", None).levels
                for s in range(20)}) > 1  # fmt: skip
    joint = level_population(dm)
    counts = np.zeros((3, 3))
    for k1, k2 in draws:
        counts[k1, k2] += 1
    # every draw is a pair the population holds, at its frequency (4 sigma)
    assert counts[joint == 0].sum() == 0
    sd = np.sqrt(joint * (1 - joint) / len(draws))
    assert np.all(np.abs(counts / len(draws) - joint) <= 4 * sd + 1e-12)
    ctrl = factory("p0", None)
    assert ctrl.level_source == "prior"
    obs = Observation(step=5, state=0, continuous=(0.0,) * 5, map_levels=(2, 2))
    merger = ctrl.merger
    assert isinstance(merger, QlkController)
    assert merger.acting_level(obs) == ctrl.levels[0]  # beliefs do not move it


def test_common_levels_are_each_cars_most_frequent_level_of_the_population(
    merge: Any, hierarchy: Any
) -> None:
    # learned: the training MAP levels (merger 1 and 2 -> tie, the lower; target 0 and 1 -> 0)
    dm = DriverModel(_Model(POST, (0, 1, 2)), "qlk", merge, hierarchy, (0, 1, 2))
    ctrl = make_factory(dm, levels="common")("p0", None)
    assert ctrl.levels == (1, 0) and ctrl.level_source == "common"
    obs = Observation(step=5, state=0, continuous=(0.0,) * 5, map_levels=(2, 2))
    assert isinstance(ctrl.merger, QlkController) and ctrl.merger.acting_level(obs) == 1
    # a true model: its known level pairs (it has no training posteriors; the top level was
    # taken before, acting at (2, 2) where the recordings hold (1, 1) most often)
    pairs = [[0, 1], [1, 2], [2, 1], [1, 1]]
    true = _Model(np.zeros((0, 2, 3)), (0, 1, 2), extra={"level_pairs": pairs})
    ctrl = make_factory(DriverModel(true, "qlk", merge, hierarchy, (0, 1, 2)),
                        levels="common")("p0", None)  # fmt: skip
    assert ctrl.levels == (1, 1)


def test_online_drivers_escalate_where_prior_ones_do_not(hierarchy: Any) -> None:
    """The online rule acts one above the other's MAP: two ql-1-looking cars act at 2, 2."""
    online = [QlkController(hierarchy.pi[c - 1], car=c, level=0, levels="online") for c in (1, 2)]
    obs = Observation(step=5, state=0, continuous=(0.0,) * 5, map_levels=(1, 1))
    assert [c.acting_level(obs) for c in online] == [2, 2]
    prior = [QlkController(hierarchy.pi[c - 1], car=c, level=1, levels="prior") for c in (1, 2)]
    assert [c.acting_level(obs) for c in prior] == [1, 1]


def test_an_online_driver_answers_a_top_level_read_with_the_level_above(tmp_path: Any) -> None:
    """Read at the top level, the other car gets its best response, not a second top level."""
    w = [[0.8, -0.5, -0.7], [0.6, 0.1, -0.2]]
    dm = load_driver_model(write_model(tmp_path / "m.json", crash_feature=False, weights=w))
    assert dm.levels == (0, 1, 2) and dm.response_level == 3 and len(dm.hierarchy.pi[0]) == 4
    three = load_driver_model(dataclasses.replace(dm.model, levels=(0, 1)))
    for i in range(2):  # solving one more level changes none below it
        for k in (0, 1):
            np.testing.assert_array_equal(three.hierarchy.pi[i][k], dm.hierarchy.pi[i][k])
    ctrl = make_factory(dm, levels="online")("p", None)
    cars = (ctrl.merger, ctrl.target)
    assert ctrl.beliefs is not None and ctrl.beliefs[0].levels == (0, 1, 2)
    for read, acting in [((2, 2), (3, 3)), ((0, 2), (3, 1)), ((1, 1), (2, 2))]:
        obs = Observation(step=5, state=0, continuous=(0.0,) * 5, map_levels=read)
        assert tuple(c.acting_level(obs) for c in cars) == acting
    with pytest.raises(ValueError, match="fixed_levels"):  # fixed levels are the model's
        make_factory(dm, levels="online", fixed_levels=(3, 1))
    prior = make_factory(dm, levels="prior")("p", None).merger
    assert isinstance(prior, QlkController) and prior.allowed_levels == (0, 1, 2)
    pr2 = load_driver_model(write_model(tmp_path / "p.json", crash_feature=False, weights=w,
                                        algorithm="pr2"))  # fmt: skip
    assert pr2.response_level is None and len(pr2.hierarchy.pi[0]) == 3
    obs = Observation(step=5, state=0, continuous=(0.0,) * 5, map_levels=(2, 2))
    pr2_ctrl = make_factory(pr2, levels="online")("p", None)
    assert [c.acting_level(obs) for c in (pr2_ctrl.merger, pr2_ctrl.target)] == [1, 1]


def test_pair_generator_depends_on_seed_and_id() -> None:
    a = pair_generator(1, "x").random()
    assert a == pair_generator(1, "x").random()
    assert a != pair_generator(2, "x").random() and a != pair_generator(1, "y").random()


def _belief_cars(tmp_path: Any) -> tuple[Any, Any, Any]:
    w = [[0.8, -0.5, -0.7], [0.6, 0.1, -0.2]]
    dm = load_driver_model(write_model(tmp_path / "m.json", crash_feature=False, weights=w))
    belief = make_factory(dm, levels="belief")("p", None)
    online = make_factory(dm, levels="online")("p", None)
    return dm, belief, online


def test_the_factory_gives_its_level_switch_to_both_observers(tmp_path: Any) -> None:
    dm, belief, _ = _belief_cars(tmp_path)
    switching = make_factory(dm, levels="belief", level_switch=0.24)("p", None)
    assert belief.beliefs is not None and switching.beliefs is not None
    assert [b.switch for b in belief.beliefs] == [0.0, 0.0]  # the paper's fixed level
    assert [b.switch for b in switching.beliefs] == [0.24, 0.24]
    s = int(np.flatnonzero(~dm.merge.game.terminal)[0])
    for a in (0, 2, 2, 2):
        belief.beliefs[1].update(s, a)
        switching.beliefs[1].update(s, a)
    assert np.max(switching.beliefs[1].probs) < np.max(belief.beliefs[1].probs)
    for bad in (1.0, -0.5):
        with pytest.raises(ValueError, match="level_switch"):
            make_factory(dm, levels="belief", level_switch=bad)


def test_a_belief_driver_with_a_certain_posterior_is_the_online_driver(tmp_path: Any) -> None:
    dm, belief, online = _belief_cars(tmp_path)
    assert belief.level_source == "belief" and belief.beliefs is not None
    rng = np.random.default_rng(0)
    for s in rng.integers(0, dm.merge.game.n_states, 200):
        for read in [(0, 0), (1, 2), (2, 2), (2, 0)]:
            probs = tuple(tuple(float(k == r) for k in dm.levels) for r in read)
            obs = Observation(5, int(s), (0.0,) * 5, read, probs)  # type: ignore[arg-type]
            for b, o in ((belief.merger, online.merger), (belief.target, online.target)):
                np.testing.assert_allclose(b.distribution(obs), o.distribution(obs), atol=1e-12)
                assert b.acting_level(obs) == o.acting_level(obs)  # logged: the MAP's answer


def test_a_belief_driver_answers_the_posterior_weighted_values(tmp_path: Any) -> None:
    """``softmax(lambda sum_k P(k) Q_{k+1})``: of all action distributions it has the most
    expected value under the posterior plus entropy / lambda, more than the answer to the
    MAP level or the posterior mixture of the level answers."""
    dm, belief, online = _belief_cars(tmp_path)
    h, lam = dm.hierarchy, float(dm.model.rationality[0])
    post = (0.5, 0.3, 0.2)  # the target car's posterior: MAP 0, answered at level 1
    rng = np.random.default_rng(1)
    gains = []
    for s in rng.integers(0, dm.merge.game.n_states, 300):
        if dm.merge.game.terminal[s]:
            continue
        obs = Observation(5, int(s), (0.0,) * 5, (0, 0), ((1.0, 0.0, 0.0), post))
        q = sum(p * h.q[0][k + 1][s] for p, k in zip(post, dm.levels, strict=True))
        p = belief.merger.distribution(obs)
        e = np.exp(lam * (q - q.max()))
        np.testing.assert_allclose(p, e / e.sum(), atol=1e-12)

        def free(d: np.ndarray, q: np.ndarray = q) -> float:
            return float(d @ q - (d * np.log(np.maximum(d, 1e-300))).sum() / lam)

        mix = sum(w * h.pi[0][k + 1][s] for w, k in zip(post, dm.levels, strict=True))
        for other in (online.merger.distribution(obs), mix):
            assert free(p) >= free(other) - 1e-12
            gains.append(free(p) - free(other))
    assert max(gains) > 1e-3  # the rules differ where the levels' answers do


def test_a_belief_driver_needs_its_values_and_the_posterior(hierarchy: Any) -> None:
    with pytest.raises(ValueError, match="q_values"):
        QlkController(hierarchy.pi[0], car=1, level=1, levels="belief")
    ctrl = QlkController(hierarchy.pi[0], car=1, level=1, levels="belief",
                         q_values=hierarchy.q[0], belief_levels=(0, 1, 2))  # fmt: skip
    with pytest.raises(ValueError, match="level_probs"):
        ctrl.distribution(Observation(0, 0, (0.0,) * 5, (0, 0)))
    with pytest.raises(ValueError, match="rationality"):
        QlkController(hierarchy.pi[0], car=1, level=1, levels="belief", rationality=0.0,
                      q_values=hierarchy.q[0], belief_levels=(0, 1, 2))  # fmt: skip
