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
updated every step and logged. Its switch probability (:class:`~bridge.sim.drivers.
LevelBelief` ``switch``) is the observed car's ``rho`` of a model with level dynamics
(``LearnedModel.level_switch``; 0 for a fixed-level model), unless ``level_switch`` is set
above 0: then it is that, for every car. ``online`` drivers thus act on the model's forward
filter and ``belief`` drivers on its predicted level.

``level_chain`` (known drivers of a recording) lets an assigned level change during the
interaction: each car acts at the path of its own seeded chain
(:class:`~bridge.sim.drivers.LevelChain`, :func:`chain_generator`) started at its
assigned level.

:func:`sumo_factory` is the ``sumo`` baseline of a live experiment: the same pair
detection, the pairs left to SUMO's own drivers (:attr:`PairControl.observe`).
"""

from __future__ import annotations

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
    LevelChain,
    QlkController,
    check_level_switch,
)
from bridge.sim.drivers._level_sources import (
    LevelRule,
    chain_generator,
    history_posterior,
    level_population,
)
from bridge.sim.drivers._lf_closed_loop import LfController
from bridge.sim.engine._merge_pairs import PairSpec
from bridge.sim.runinfo import ControllerFactory, PairControl

__all__ = [
    "ALGORITHMS",
    "DriverModel",
    "belief_switch",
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
    level_chain: float = 0.0,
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
            between steps (:class:`~bridge.sim.drivers.LevelBelief` ``switch``); 0, the
            default, takes each observed car's ``rho`` from the model (0, the paper's
            fixed level, for a model without level dynamics). It changes what ``"online"``
            and ``"belief"`` drivers act on, and the logged posteriors.
        history_levels: ``levels="history"``: ``"map"`` or ``"sample"`` (module doc).
        lf_follower: ``lf``: ``"policy"`` or ``"recorded"`` (module doc).
        level_chain: the drivers' own probability of changing level between steps (module
            doc); 0 keeps each car at its assigned level.

    Raises:
        ValueError: bad ``levels``/``action``/``history_levels``/``lf_follower`` mode, a
            fixed level outside the solved ones, ``level_switch`` or ``level_chain``
            outside ``[0, 1)``, or ``level_chain`` with ``online``/``belief`` levels or an
            algorithm without levels.
    """
    check_level_switch(level_switch)
    check_level_switch(level_chain, "level_chain")
    if level_chain > 0 and (dm.algorithm in ("lf", "pr2") or (
            levels in ("online", "belief") and fixed_levels is None)):
        raise ValueError(f"level_chain: needs ql-k drivers at assigned levels, got algorithm "
                         f"{dm.algorithm!r} with levels {levels!r}")  # fmt: skip
    for name, value, allowed_values in (
        ("levels", levels, LEVEL_MODES), ("action", action, ACTION_MODES),
        ("history_levels", history_levels, HISTORY_LEVELS),
        ("lf_follower", lf_follower, LF_FOLLOWERS),
    ):  # fmt: skip
        if value not in allowed_values:
            raise ValueError(f"{name}: expected one of {allowed_values}, got {value!r}")
    if dm.algorithm == "lf":
        return _lf_factory(dm, action=action, lf_horizon=lf_horizon,
                           recorded=lf_follower == "recorded")  # fmt: skip
    return _qlk_factory(dm, levels=levels, action=action, fixed_levels=fixed_levels, seed=seed,
                        level_switch=level_switch, history_levels=history_levels,
                        level_chain=level_chain)  # fmt: skip


def _lf_factory(
    dm: DriverModel, *, action: str, lf_horizon: int, recorded: bool
) -> ControllerFactory:
    """LF-MaxEnt pairs: a leader and a follower :class:`LfController` (module doc)."""
    model = dm.model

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


def _qlk_factory(
    dm: DriverModel,
    *,
    levels: str,
    action: str,
    fixed_levels: tuple[int, int] | None,
    seed: int,
    level_switch: float,
    history_levels: str,
    level_chain: float,
) -> ControllerFactory:
    """ql-k and PR2 pairs: two :class:`QlkController` and the observers' beliefs."""
    model, h = dm.model, dm.hierarchy
    switch = belief_switch(dm, level_switch)
    allowed = (1,) if dm.algorithm == "pr2" else dm.levels
    if fixed_levels is not None:
        for i, k in enumerate(fixed_levels):
            if k not in allowed:
                raise ValueError(f"fixed_levels[{i}]: {k} is not one of {allowed}")
    elif levels in ("online", "belief") and dm.response_level is not None:
        allowed = dm.acting_levels  # with the best response to a top-level read
    rule = LevelRule.of(dm, levels, fixed_levels, seed, history_levels)

    def factory(pid: str, spec: PairSpec | None) -> PairControl:
        lv, start, mode = rule.levels_of(dm, pid, spec)
        belief = mode == "belief"
        chains = [
            LevelChain(lv[car - 1], level_chain, dm.levels, chain_generator(seed, pid, car))
            if level_chain > 0 else None
            for car in (1, 2)
        ]
        ctrls = [
            QlkController(h.pi[car - 1], car=car, level=lv[car - 1], levels=mode, action=action,
                          allowed_levels=allowed, q_values=h.q[car - 1] if belief else None,
                          rationality=float(model.rationality[car - 1]) if belief else 1.0,
                          belief_levels=dm.levels if belief else None,
                          chain=chains[car - 1])  # fmt: skip
            for car in (1, 2)
        ]
        b1, b2 = (
            LevelBelief([h.pi[i][k] for k in dm.levels], levels=dm.levels, switch=switch[i],
                        prior=None if (p := start[i]) is None else _positive(p))
            for i in (0, 1)
        )  # fmt: skip
        beliefs = (b1, b2)
        return PairControl(ctrls[0], ctrls[1], beliefs, lv, mode)

    return factory


def belief_switch(dm: DriverModel, level_switch: float = 0.0) -> tuple[float, float]:
    """Each observer belief's switch probability (of car 1's and car 2's level).

    ``level_switch`` if above 0, else the observed car's ``rho`` of the model's level
    dynamics (0 without them).
    """
    if level_switch > 0:
        return (float(level_switch), float(level_switch))
    rho = getattr(dm.model, "rho", None)
    if rho is None or dm.algorithm not in ("qlk", "true") or len(dm.levels) < 2:
        return (0.0, 0.0)
    r = np.asarray(rho, dtype=np.float64)
    return (float(r[0]), float(r[1]))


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
