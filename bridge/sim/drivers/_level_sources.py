"""Where a ql-k or PR2 pair's levels come from: the model's population, a history, a record.

:class:`LevelRule` applies one of the ``levels`` rules of :func:`~._driver_models.make_factory`
(module doc there) to a pair; the functions are the level posteriors and populations the
rules draw on (paper eq. 5).
"""

from __future__ import annotations

import zlib
from collections import Counter
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bridge.sim.engine._merge_pairs import PairSpec

__all__ = [
    "DriverModel",
    "LevelRule",
    "chain_generator",
    "history_posterior",
    "level_population",
    "pair_generator",
    "recorded_map_levels",
    "training_map_levels",
]


class DriverModel(Protocol):
    """What the level rules read of a :class:`~._driver_models.DriverModel`."""

    @property
    def model(self) -> Any:
        """The learned model (weights, training posteriors, known levels)."""
        ...

    @property
    def algorithm(self) -> str:
        """``qlk``, ``pr2`` or ``lf``."""
        ...

    @property
    def hierarchy(self) -> Any:
        """The solved hierarchy (``None`` for ``lf``)."""
        ...

    @property
    def levels(self) -> tuple[int, ...]:
        """The model's level set."""
        ...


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


def chain_generator(seed: int, pid: str, car: int) -> np.random.Generator:
    """The generator of one car's level chain (a switching driver).

    From the run's seed, the pair's id and the car (1 or 2): each car has its own chain,
    the same whatever other pairs the run had.
    """
    return np.random.default_rng([int(seed), zlib.crc32(pid.encode("utf-8")), int(car)])


@dataclass(frozen=True)
class LevelRule:
    """Where a ql-k or PR2 pair's levels come from (``levels``, module doc)."""

    levels: str
    fixed_levels: tuple[int, int] | None
    seed: int
    history_levels: str
    population: np.ndarray | None
    common: tuple[int, int] | None
    history_prior: np.ndarray | None

    @classmethod
    def of(
        cls,
        dm: DriverModel,
        levels: str,
        fixed_levels: tuple[int, int] | None,
        seed: int,
        history_levels: str,
    ) -> LevelRule:
        """The rule of ``levels``, with the model's population where the rule draws on it."""
        population = level_population(dm) if levels == "prior" and dm.algorithm != "pr2" else None
        common = training_map_levels(dm) if levels == "common" else None
        history_prior = level_population(dm) if levels == "history" else None
        return cls(levels, fixed_levels, seed, history_levels, population, common, history_prior)

    def levels_of(
        self, dm: DriverModel, pid: str, spec: PairSpec | None
    ) -> tuple[tuple[int, int], tuple[np.ndarray | None, np.ndarray | None], str]:
        """``(levels, beliefs' starting marginals, level source)`` of pair ``pid``."""
        levels, fixed_levels = self.levels, self.fixed_levels
        start: tuple[np.ndarray | None, np.ndarray | None] = (None, None)
        if dm.algorithm == "pr2":
            lv: tuple[int, int] = (1, 1)
        elif fixed_levels is not None:
            lv = (int(fixed_levels[0]), int(fixed_levels[1]))
        elif levels == "prior":
            assert self.population is not None
            flat = self.population.reshape(-1)
            j = int(pair_generator(self.seed, pid).choice(flat.shape[0], p=flat))
            lv = (dm.levels[j // len(dm.levels)], dm.levels[j % len(dm.levels)])
        elif self.common is not None:
            lv = self.common
        elif levels == "history":
            post = history_posterior(dm, spec, self.history_prior)
            lv = _history_pair(dm, post, self.history_levels, self.seed, pid)
            start = (post.sum(axis=1), post.sum(axis=0))
        else:
            lv = (recorded_map_levels(dm, spec) if spec is not None else None) or (
                training_map_levels(dm)
            )
        mode = "fixed" if fixed_levels is not None else levels
        if dm.algorithm == "pr2":  # level 1 always; the beliefs still start from the history
            mode = "fixed"
            if levels == "history":
                post = history_posterior(dm, spec, self.history_prior)
                start = (post.sum(axis=1), post.sum(axis=0))
        return lv, start, mode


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
