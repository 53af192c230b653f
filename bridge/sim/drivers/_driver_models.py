"""Drivers from a saved model: the same bridge runs ours (ql-k), PR2-MaxEnt and LF-MaxEnt.

:func:`load_driver_model` rebuilds the merge game from the model's ``game_name`` and
``game_config`` and, for ql-k and PR2, solves the hierarchy of the learned weights once.
:func:`make_factory` turns it into the :data:`~bridge.sim.engine.ControllerFactory` of
:func:`~bridge.sim.engine.run_cosim`:

* ``qlk``: each car is a :class:`~bridge.sim.drivers.QlkController`. Where its level
  comes from (``levels``):

  - ``"history"`` (the replays' default): the pair's level posterior from the recorded
    history it is given (:attr:`PairSpec.record`, the steps before insertion), eq. 5 with
    the model's population of level pairs as the prior (:func:`history_posterior`); the
    pair drives at the MAP level pair, or at one drawn from the posterior
    (``history_levels="sample"``, :func:`pair_generator`), held fixed. The observers'
    beliefs start from the history's posterior. With no history it is the prior's mode.
  - ``"prior"``: the pair's two levels are drawn once, at take-over, from
    the model's population of level pairs (:func:`level_population`: the training
    pairs' level posteriors; for a true model its known level pairs), with a generator of
    the run's seed and the pair's id, and kept for the interaction: a ql-k driver has one
    level. It uses nothing of the interaction it drives.
  - ``"fixed"`` (the default of :func:`make_factory` and :class:`bridge.LearnedDrivers`;
    ``simulate`` and the pipeline default to ``"online"``): ``fixed_levels`` if given; in
    replay, the MAP level of each car under the model's level posterior (eq. 5) along the
    *recorded* interaction, which uses the answer a replay is scored against; otherwise
    the most frequent MAP level of the model's training posteriors.
  - ``"common"``: every pair at each car's most frequent level of the model's population
    (:func:`training_map_levels`), whatever the interaction: PR2 drives every pair at
    level 1 in the same way. It uses nothing of the interaction it drives.
  - ``"online"``: one above the other car's current MAP level (see
    :mod:`._controllers`), up to ``DriverModel.response_level`` = the model's top
    level + 1, solved for it: a car read at the top level gets its best response, not a
    second top-level driver (capped at the top, two online drivers escalated to (2, 2) and
    each expected the other to yield; DEVELOPERS.md, "Level response, SUMO's lane spacing and
    machines").
  - ``"belief"``: the quantal best response to the observer's whole posterior of the
    other car's level: each action valued by ``sum_k P(other = k) Q_{k+1}[s, a]`` (the
    hierarchy's action values, ``response_level`` for a top-level read), then
    ``softmax(lambda .)`` (see :mod:`._controllers`).
* ``pr2``: ql-1 reasoning against ql-0 (PR2-MaxEnt's depth-1 recursion), fixed level 1.
* ``lf``: :class:`~bridge.sim.drivers.LfController`, roles as in training (the car ahead at the
  first step leads): the leader acts from its stationary policy against the other's
  stationary action, the follower best-responds to the leader's policy
  (``lf_follower="policy"``, ``DriverModel.follower_pi``), or, in the paper's variant
  (``lf_follower="recorded"``, replay only), to the other car's recorded trajectory, which
  reads the future the replay is scored on.

For ``qlk`` and ``pr2`` the observer's level posterior over the model's level set is
updated every step and logged.

:func:`sumo_factory` is the ``sumo`` baseline of a live experiment: the same pair
detection, the pairs left to SUMO's own drivers (:attr:`PairControl.observe`).
"""

from __future__ import annotations

import zlib
from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bridge.sim.drivers._controllers import (
    ACTION_MODES,
    HISTORY_LEVELS,
    LEVEL_MODES,
    LF_FOLLOWERS,
    ConstantController,
    LevelBelief,
    QlkController,
    check_level_switch,
)
from bridge.sim.drivers._lf_closed_loop import LfController
from bridge.sim.engine._merge_pairs import PairSpec
from bridge.sim.runinfo import ControllerFactory, PairControl

__all__ = [
    "ALGORITHMS",
    "DriverModel",
    "history_posterior",
    "level_population",
    "load_driver_model",
    "make_factory",
    "normalise_algorithm",
    "sumo_factory",
]

ALGORITHMS: dict[str, str] = {
    "qlk": "qlk", "ours": "qlk", "pr2": "pr2", "pr2-maxent": "pr2", "lf": "lf",
    "lf-maxent": "lf", "true": "true",
}  # fmt: skip
"""Model labels: ``true`` is a ground-truth ql-k model (given weights, no training); it drives
and scores like ``qlk`` and is reported as its own row."""


def normalise_algorithm(name: str) -> str:
    """``qlk``, ``pr2`` or ``lf`` for a model's algorithm name.

    Raises:
        ValueError: unknown algorithm.
    """
    key = str(name).lower()
    if key not in ALGORITHMS:
        raise ValueError(f"algorithm: unknown {name!r}; expected one of {sorted(ALGORITHMS)}")
    return ALGORITHMS[key]


@dataclass(frozen=True)
class DriverModel:
    """A learned model made ready to drive: game, solved hierarchy, level set."""

    model: Any
    """The :class:`qlk.model.LearnedModel`."""
    algorithm: str
    """``qlk``, ``pr2`` or ``lf``."""
    merge: Any
    """The :class:`qlk.games.merge.MergeGame` of the model."""
    hierarchy: Any
    """Solved :class:`qlk.hierarchy.Hierarchy` (``None`` for ``lf``)."""
    levels: tuple[int, ...]
    """Level set K of the beliefs (the model's levels; PR2 adds 0 and 1)."""
    leader_pi: tuple[np.ndarray, ...] | None = None
    """``lf``: each car's stationary leader policy ``pi[s, a]``."""
    follower_pi: tuple[np.ndarray, ...] | None = None
    """``lf``: each car's stationary best response to the other car's leader policy (the
    follower's policy in live traffic, :func:`._lf_closed_loop.follower_policy`)."""
    response_level: int | None = None
    """``qlk``: ``max(levels) + 1``, solved as well, the level an ``online`` driver acts at
    against a car it reads at the top level of ``levels`` (``None`` for ``pr2`` and ``lf``)."""

    @property
    def label(self) -> str:
        """The algorithm written into run logs: ``true`` for a ground-truth model."""
        return "true" if str(self.model.algorithm).lower() == "true" else self.algorithm

    @property
    def acting_levels(self) -> tuple[int, ...]:
        """Levels an ``online`` driver may act at: ``levels`` and the ``response_level``."""
        return self.levels if self.response_level is None else (*self.levels, self.response_level)

    @property
    def n_levels(self) -> int:
        """Number of level-posterior columns in the logs (0 for ``lf``)."""
        return 0 if self.hierarchy is None else len(self.levels)


def load_driver_model(model: Any, *, backend: str = "reference") -> DriverModel:
    """Build a :class:`DriverModel` from a ``LearnedModel`` or a model JSON path.

    Raises:
        ValueError: the model is not a merge-game model, or has an unknown algorithm.
    """
    from qlk.games import MergeGame, make_game
    from qlk.hierarchy import solve_hierarchy
    from qlk.model import load_model

    source = "model"
    if isinstance(model, str | Path):
        source = str(model)
        model = load_model(model)
    algorithm = normalise_algorithm(model.algorithm)
    try:
        merge = make_game(model.game_name, **model.game_config)
    except (ValueError, TypeError) as exc:  # name the file, not only the key
        raise ValueError(f"{source}: game_config: {exc}") from exc
    if not isinstance(merge, MergeGame):
        raise ValueError(f"model: game {model.game_name!r} is not a merge game")
    names = merge.game.feature_names
    for i, w in enumerate(model.weights):  # e.g. crash_feature set by hand on a 3-weight model
        if len(w) != len(names[i]) or (model.feature_names and model.feature_names[i] != names[i]):
            got = model.feature_names[i] if model.feature_names else f"{len(w)} weights"
            raise ValueError(f"{source}: weights of {merge.game.agent_names[i]}: expected the "
                             f"features {', '.join(names[i])} of its game_config, got {got}")
    if algorithm == "lf":
        from bridge.sim.drivers._lf_closed_loop import follower_policy, leader_policy

        leaders = tuple(
            leader_policy(merge, np.asarray(model.weights[i]), model.rationality[i], i + 1,
                          smooth=model.smooth, backend=backend)  # fmt: skip
            for i in range(2)
        )
        followers = tuple(
            follower_policy(merge, np.asarray(model.weights[i]), model.rationality[i], i + 1,
                            leaders[1 - i], smooth=model.smooth, backend=backend)  # fmt: skip
            for i in range(2)
        )
        return DriverModel(model, algorithm, merge, None, tuple(model.levels), leaders,
                           follower_pi=followers)
    levels = tuple(model.levels)
    if algorithm == "pr2":
        levels = tuple(sorted(set(levels) | {0, 1}))
    response = None if algorithm == "pr2" else max(levels) + 1
    solved = levels if response is None else (*levels, response)
    settings = model.settings(levels=solved, backend=backend)
    hierarchy = solve_hierarchy(merge.game, model.theta, settings, gradients=False)
    return DriverModel(model, algorithm, merge, hierarchy, levels, response_level=response)


def recorded_map_levels(dm: DriverModel, spec: PairSpec) -> tuple[int, int] | None:
    """MAP level of each car along the recorded interaction (eq. 5), if it has grid data."""
    from qlk.demonstration import Demonstration
    from qlk.inference import level_posterior

    rec = spec.record
    if rec is None or rec.states is None or rec.actions is None or rec.n_steps == 0:
        return None
    demo = Demonstration(states=rec.states, actions=rec.actions, name=spec.interaction_id)
    post = level_posterior(dm.hierarchy, demo, levels=dm.levels, gradients=False).final
    return (dm.levels[int(np.argmax(post[0]))], dm.levels[int(np.argmax(post[1]))])


def history_posterior(
    dm: DriverModel, spec: PairSpec | None, prior: np.ndarray | None = None
) -> np.ndarray:
    """Joint posterior ``P[j1, j2]`` over ``dm.levels`` of a pair's levels, from its record.

    Eq. 5 along the record the pair carries (under the history protocol, the steps before
    its insertion), with :func:`level_population` as the prior over level pairs
    (:func:`qlk.inference.pair_level_posterior`). A pair without grid data or without
    recorded actions gets the prior. ``prior``: :func:`level_population` computed before.
    """
    from qlk.demonstration import Demonstration
    from qlk.inference import level_posterior, pair_level_posterior

    prior = level_population(dm) if prior is None else prior
    rec = None if spec is None else spec.record
    if spec is None or rec is None or rec.states is None or rec.actions is None or (
        rec.n_steps == 0
    ):
        return prior
    demo = Demonstration(states=rec.states, actions=rec.actions, name=spec.interaction_id)
    ll = level_posterior(dm.hierarchy, demo, levels=dm.levels, gradients=False).loglik
    return pair_level_posterior(ll, prior)


def _known_level_pairs(dm: DriverModel) -> list[tuple[int, int]] | None:
    """A true model's known level pairs (``extra["level_pairs"]``), checked; else ``None``.

    Raises:
        ValueError: a pair with a level the model does not have.
    """
    known = (getattr(dm.model, "extra", None) or {}).get("level_pairs")
    if not known:
        return None
    lv = tuple(dm.levels)
    for k1, k2 in known:
        if k1 not in lv or k2 not in lv:
            raise ValueError(f"level_pairs: ({k1}, {k2}) not in the model's levels {lv}")
    return [(int(k1), int(k2)) for k1, k2 in known]


def training_map_levels(dm: DriverModel) -> tuple[int, int]:
    """Most frequent level of each car in the model's population (ties: the lower level).

    A learned model: the MAP levels of its training posteriors; a model with known level
    pairs (a true model, ``extra["level_pairs"]``): those pairs; neither: the top level.
    """
    post = np.asarray(dm.model.posteriors)
    mlev = tuple(dm.model.levels)
    known = _known_level_pairs(dm)
    out = []
    for i in range(2):
        if known:
            counts = Counter(pair[i] for pair in known)
        elif post.shape[0] == 0:
            out.append(max(mlev))
            continue
        else:
            counts = Counter(int(mlev[int(np.argmax(p))]) for p in post[:, i, :])
        out.append(min(counts, key=lambda k: (-counts[k], k)))
    return out[0], out[1]


def level_population(dm: DriverModel) -> np.ndarray:
    """The model's population of level pairs: ``P[j1, j2]`` over ``dm.levels`` (sums to 1).

    * a model with known level pairs (a true model, ``extra["level_pairs"]``): uniform over
      those pairs;
    * a learned model: the mean over its training pairs ``d`` of
      ``posterior[d, 0, j1] * posterior[d, 1, j2]`` (the final posteriors of eq. 5), so the
      levels of the two cars keep the pairing the data showed;
    * neither: uniform over all pairs of levels.
    """
    lv = tuple(dm.levels)
    n = len(lv)
    known = _known_level_pairs(dm)
    if known:
        joint = np.zeros((n, n))
        for k1, k2 in known:
            joint[lv.index(k1), lv.index(k2)] += 1.0
        return joint / joint.sum()
    post = np.asarray(dm.model.posteriors, dtype=np.float64)
    mlev = tuple(dm.model.levels)
    if post.ndim != 3 or post.shape[0] == 0:
        return np.full((n, n), 1.0 / (n * n))
    idx = [lv.index(k) for k in mlev]
    p = np.zeros((post.shape[0], 2, n))
    p[:, :, idx] = post
    joint = np.einsum("di,dj->ij", p[:, 0], p[:, 1]) / post.shape[0]
    return joint / joint.sum()


def pair_generator(seed: int, pid: str) -> np.random.Generator:
    """The generator of one pair's level draw, from the run's seed and the pair's id.

    A pair draws the same levels whatever other pairs the run had.
    """
    return np.random.default_rng([int(seed), zlib.crc32(pid.encode("utf-8"))])


def _other_cells(dm: DriverModel, spec: PairSpec | None, car: int) -> np.ndarray | None:
    if spec is None or spec.record is None or spec.record.states is None:
        return None
    c = dm.merge.grid.cells(spec.record.states)
    return np.stack([c[2], c[4]], axis=1) if car == 1 else np.stack([c[0], c[1], c[3]], axis=1)


def make_factory(
    dm: DriverModel,
    *,
    levels: str = "fixed",
    action: str = "sample",
    fixed_levels: tuple[int, int] | None = None,
    lf_horizon: int = 20,
    seed: int = 0,
    level_switch: float = 0.0,
    history_levels: str = "map",
    lf_follower: str = "policy",
) -> ControllerFactory:
    """The controller factory of a driver model (rules in the module doc).

    Args:
        dm: the driver model.
        levels: ``"history"``, ``"prior"``, ``"fixed"``, ``"common"``, ``"online"`` or
            ``"belief"`` (module doc).
        action: ``"sample"`` or ``"argmax"``.
        fixed_levels: levels of every pair (merger, target); implies fixed levels.
        lf_horizon: LF-MaxEnt's look-ahead [steps].
        seed: the run's seed (the ``"prior"`` level draws, :func:`pair_generator`).
        level_switch: the observers' probability that the other car's level changes
            between steps (:class:`~bridge.sim.drivers.LevelBelief` ``switch``; 0, the
            default, is the paper's fixed level). It changes what ``"online"`` and
            ``"belief"`` drivers act on, and the logged posteriors.
        history_levels: ``levels="history"``: ``"map"`` or ``"sample"`` (module doc).
        lf_follower: ``lf``: ``"policy"`` or ``"recorded"`` (module doc).

    Raises:
        ValueError: bad ``levels``/``action``/``history_levels``/``lf_follower`` mode, a
            fixed level outside the solved ones, or ``level_switch`` outside ``[0, 1)``.
    """
    check_level_switch(level_switch)
    for name, value, allowed_values in (
        ("levels", levels, LEVEL_MODES), ("action", action, ACTION_MODES),
        ("history_levels", history_levels, HISTORY_LEVELS),
        ("lf_follower", lf_follower, LF_FOLLOWERS),
    ):  # fmt: skip
        if value not in allowed_values:
            raise ValueError(f"{name}: expected one of {allowed_values}, got {value!r}")
    model = dm.model
    if dm.algorithm == "lf":
        recorded = lf_follower == "recorded"

        def lf_factory(pid: str, spec: PairSpec | None) -> PairControl:
            ctrls = [
                LfController(
                    dm.merge, np.asarray(model.weights[car - 1]), model.rationality[car - 1],
                    car, horizon=lf_horizon,
                    recorded_other=_other_cells(dm, spec, car) if recorded else None,
                    action=action, smooth=model.smooth,
                    leader_pi=None if dm.leader_pi is None else dm.leader_pi[car - 1],
                    follower_pi=None if dm.follower_pi is None else dm.follower_pi[car - 1],
                )  # fmt: skip
                for car in (1, 2)
            ]
            return PairControl(ctrls[0], ctrls[1], None, (None, None), "fixed")

        return lf_factory

    h = dm.hierarchy
    allowed = (1,) if dm.algorithm == "pr2" else dm.levels
    if fixed_levels is not None:
        for i, k in enumerate(fixed_levels):
            if k not in allowed:
                raise ValueError(f"fixed_levels[{i}]: {k} is not one of {allowed}")
    elif levels in ("online", "belief") and dm.response_level is not None:
        allowed = dm.acting_levels  # with the best response to a top-level read

    population = level_population(dm) if levels == "prior" and dm.algorithm != "pr2" else None
    common = training_map_levels(dm) if levels == "common" else None
    history_prior = level_population(dm) if levels == "history" else None

    def factory(pid: str, spec: PairSpec | None) -> PairControl:
        start: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        if dm.algorithm == "pr2":
            lv: tuple[int, int] = (1, 1)
        elif fixed_levels is not None:
            lv = (int(fixed_levels[0]), int(fixed_levels[1]))
        elif levels == "prior":
            assert population is not None
            flat = population.reshape(-1)
            j = int(pair_generator(seed, pid).choice(flat.shape[0], p=flat))
            lv = (dm.levels[j // len(dm.levels)], dm.levels[j % len(dm.levels)])
        elif common is not None:
            lv = common
        elif levels == "history":
            post = history_posterior(dm, spec, history_prior)
            lv = _history_pair(dm, post, history_levels, seed, pid)
            start = (post.sum(axis=1), post.sum(axis=0))
        else:
            lv = (recorded_map_levels(dm, spec) if spec is not None else None) or (
                training_map_levels(dm)
            )
        mode = "fixed" if fixed_levels is not None else levels
        if dm.algorithm == "pr2":  # level 1 always; the beliefs still start from the history
            mode = "fixed"
            if levels == "history":
                post = history_posterior(dm, spec, history_prior)
                start = (post.sum(axis=1), post.sum(axis=0))
        belief = mode == "belief"
        ctrls = [
            QlkController(h.pi[car - 1], car=car, level=lv[car - 1], levels=mode, action=action,
                          allowed_levels=allowed, q_values=h.q[car - 1] if belief else None,
                          rationality=float(model.rationality[car - 1]) if belief else 1.0,
                          belief_levels=dm.levels if belief else None)  # fmt: skip
            for car in (1, 2)
        ]
        b1, b2 = (
            LevelBelief([h.pi[i][k] for k in dm.levels], levels=dm.levels, switch=level_switch,
                        prior=None if (p := start[i]) is None else _positive(p))
            for i in (0, 1)
        )  # fmt: skip
        beliefs = (b1, b2)
        return PairControl(ctrls[0], ctrls[1], beliefs, lv, mode)

    return factory


def _history_pair(
    dm: DriverModel, post: np.ndarray, how: str, seed: int, pid: str
) -> tuple[int, int]:
    """The level pair a ``history`` pair drives at: the MAP of ``post`` or a draw from it."""
    n = len(dm.levels)
    flat = post.reshape(-1)
    if how == "sample":
        j = int(pair_generator(seed, pid).choice(flat.shape[0], p=flat))
    else:
        j = int(np.argmax(flat))  # ties: the lower merger level, then the lower target level
    return dm.levels[j // n], dm.levels[j % n]


def _positive(p: np.ndarray) -> np.ndarray:
    """A belief's prior from a marginal posterior: no level ruled out for good."""
    q = np.maximum(np.asarray(p, dtype=np.float64), 1e-12)
    return q / q.sum()


def sumo_factory() -> ControllerFactory:
    """Pairs that SUMO keeps driving: detected and logged, never taken over."""

    def factory(pid: str, spec: PairSpec | None) -> PairControl:
        idle = ConstantController(-1)  # never asked (PairControl.observe)
        return PairControl(idle, idle, None, (None, None), "fixed", observe=True)

    return factory
