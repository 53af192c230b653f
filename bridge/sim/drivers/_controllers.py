"""Controllers that choose a merge-game action for one car of a pair at each step.

A controller sees an :class:`Observation` (the pair's grid state, continuous state,
step index and the observer's level beliefs) and returns an action index of its car
(car 1, the merger: ``a1 = lon * 2 + lat``; car 2, the target-lane car: ``a2 = lon``;
see :mod:`qlk.games.merge`). Randomness comes only from the run's
``np.random.Generator``.

* :class:`QlkController`: acts from the quantal policies of a solved ql-k hierarchy,
  ``policies[k][s, a]`` = ``hierarchy.pi[i][k]`` (paper eq. 4), at a fixed level (modes
  ``"fixed"`` and ``"prior"``: the mode says where the level came from, see
  :func:`bridge.sim.drivers.make_factory`) or, in ``levels="online"`` mode, one level above
  the other car's current MAP level (``min(MAP_other + 1, highest allowed level)``), the
  level-k best response to the inferred level. The factory allows one level above the
  beliefs' top level, so that a car read at the top level is answered by its best
  response; with the cap at the top level, two online drivers escalated to (2, 2), each
  expecting the other to yield (README, "Why learned pairs collide").
  In ``levels="belief"`` mode it quantal-best-responds to the whole posterior of the other
  car's level: ``pi[s, :] = softmax(lambda sum_j P(other = k_j) Q_{r(k_j)}[s, :])`` with
  ``Q_k = hierarchy.q[i][k]`` (eq. 3: the action values against a ql-(k-1) other) and
  ``r(k)`` the level that answers a ql-k other (one above, capped as above). It weighs each
  action by its value against every level the other car may be, the decision rule that
  goes with the posterior of eq. 5, instead of the best response to its most probable
  level; with a certain posterior it is the ``online`` rule's policy.
  PR2-MaxEnt models are a ql-1 policy (against ql-0), run as a fixed level 1.
  With a :class:`LevelChain` (``chain``) a driver of an assigned level changes level during
  the interaction: it acts at the chain's level of each step, started at ``level``.
* :class:`TimePolicyController`: acts from a time-indexed policy ``pi[t][s, a]``
  (LF-MaxEnt; see :mod:`._lf_closed_loop` for what it best-responds to in closed loop).
* :class:`ScriptedController`: replays a fixed action sequence (recorded actions), then
  a fallback action.
* :class:`ConstantController`: always the same action (e.g. always brake).

:class:`LevelBelief` is the observer's recursive Bayesian level posterior (paper eq. 5),
``log P(k | a_0..t) = log P(k) + sum_t log pi_k[s_t, a_t] + const``, optionally with a
level that may switch between steps (``switch``, a hidden Markov level).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from bridge.sim.driver_settings import Action, HistoryLevels, LevelRule, LfFollower

__all__ = [
    "ACTION_MODES",
    "HISTORY_LEVELS",
    "LEVEL_MODES",
    "LF_FOLLOWERS",
    "ConstantController",
    "Controller",
    "LevelBelief",
    "LevelChain",
    "Observation",
    "QlkController",
    "ScriptedController",
    "TimePolicyController",
    "check_level_switch",
    "choose_action",
]

ACTION_MODES: tuple[str, ...] = tuple(m.value for m in Action)
"""How a driver picks its action (:class:`~bridge.sim.driver_settings.Action`)."""
LEVEL_MODES: tuple[str, ...] = tuple(m.value for m in LevelRule if m is not LevelRule.AUTO)
"""Where a ql-k driver's level comes from (:func:`bridge.sim.drivers.make_factory`): the
rules of :class:`~bridge.sim.driver_settings.LevelRule` once ``auto`` is resolved."""
HISTORY_LEVELS: tuple[str, ...] = tuple(m.value for m in HistoryLevels)
"""``levels="history"``: the MAP level pair of the history's posterior, or one drawn from it."""
LF_FOLLOWERS: tuple[str, ...] = tuple(m.value for m in LfFollower)
"""What an LF follower answers (:class:`~bridge.sim.driver_settings.LfFollower`)."""


@dataclass(frozen=True)
class Observation:
    """What a controller of a pair sees at one step."""

    step: int
    """Step index since the pair was taken over (0 at take-over)."""
    state: int
    """Grid state of the pair (:meth:`qlk.games.merge.MergeGrid.encode`)."""
    continuous: tuple[float, float, float, float, float]
    """``(x1 [m], lat1 [m], x2 [m], v1 [m/s], v2 [m/s])`` before snapping."""
    map_levels: tuple[int, int]
    """The observer's current MAP level of car 1 and car 2."""
    level_probs: tuple[tuple[float, ...], tuple[float, ...]] = ((), ())
    """The observer's current posterior of car 1's and car 2's level (over the beliefs'
    level set; empty without beliefs)."""

    @classmethod
    def from_beliefs(
        cls, step: int, state: int, continuous: tuple[float, float, float, float, float],
        beliefs: Sequence[LevelBelief] | None,
    ) -> Observation:  # fmt: skip
        """What the controllers see, with the observer's beliefs of car 1 and car 2.

        Without beliefs (``None``): MAP levels 0 and empty posteriors.
        """
        if not beliefs:
            return cls(step, state, continuous, (0, 0))
        probs = (tuple(beliefs[0].probs.tolist()), tuple(beliefs[1].probs.tolist()))
        return cls(step, state, continuous, (beliefs[0].map_level, beliefs[1].map_level), probs)


class Controller(Protocol):
    """Chooses an action of one car."""

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """Return the action index of this controller's car."""
        ...


def choose_action(p: np.ndarray, rng: np.random.Generator, mode: str) -> int:
    """Pick an action from the distribution ``p[a]``: sampled or the most likely one.

    ``sample`` draws exactly one uniform number from ``rng`` (inverse CDF), so runs with
    the same seed draw the same stream; ``argmax`` draws nothing (ties: lowest index).
    """
    if mode == "argmax":
        return int(np.argmax(p))
    u = rng.random()
    c = np.cumsum(p)
    return int(min(np.searchsorted(c, u * c[-1], side="right"), p.shape[0] - 1))


def _check_mode(value: str, allowed: tuple[str, ...], what: str) -> None:
    if value not in allowed:
        raise ValueError(f"{what}: expected one of {allowed}, got {value!r}")


def _check_policies(policies: Sequence[np.ndarray], what: str) -> tuple[np.ndarray, ...]:
    out = tuple(np.asarray(p, dtype=np.float64) for p in policies)
    if not out:
        raise ValueError(f"{what}: expected at least one policy")
    for k, p in enumerate(out):
        if p.ndim != 2 or p.shape != out[0].shape:
            raise ValueError(f"{what}[{k}]: expected shape {out[0].shape} [S, A], got {p.shape}")
    return out


class LevelChain:
    """The level a switching driver acts at in each step of its interaction.

    The path is :func:`qlk.level_chain.sample_level_path` of the uniform-to-others chain
    (keep the level with probability ``1 - rho``, else move to one of the other ``levels``),
    drawn step by step from the car's own generator as the steps come: the same path as one
    draw of the whole interaction.

    Args:
        first: the level of step 0.
        rho: the switch probability, in ``[0, 1)``.
        levels: the levels the chain moves between (``first`` among them).
        rng: the car's generator (nothing else draws from it).
    """

    def __init__(
        self, first: int, rho: float, levels: Sequence[int], rng: np.random.Generator
    ) -> None:
        from qlk.level_chain import sample_level_path

        self._draw = sample_level_path
        self.rho = check_level_switch(rho, "level_switch")
        self.levels = tuple(int(k) for k in levels)
        self._rng = rng
        self._path = [int(self._draw(rng, [first], 1, self.rho, self.levels)[0, 0])]

    def level_at(self, step: int) -> int:
        """The level of step ``step`` (0 at take-over)."""
        while len(self._path) <= step:
            nxt = self._draw(self._rng, [self._path[-1]], 2, self.rho, self.levels)
            self._path.append(int(nxt[1, 0]))
        return self._path[max(int(step), 0)]


@dataclass
class QlkController:
    """A ql-k driver of one car, from its quantal policies ``policies[k][s, a]``.

    Args:
        policies: ``hierarchy.pi[i]``: per level ``k = 0..K`` the policy ``[S, A_i]``.
        car: 1 (merger) or 2 (target-lane car).
        level: the fixed level (``levels="fixed"``) or the fallback before any belief.
        levels: ``"history"``, ``"fixed"``, ``"prior"`` or ``"common"`` (act at ``level``),
            ``"online"``
            (one above the other car's MAP level) or ``"belief"`` (the quantal best
            response to the other car's level posterior; needs ``q_values``).
        action: ``"sample"`` (with the run's generator) or ``"argmax"``.
    """

    policies: Sequence[np.ndarray]
    car: int
    level: int
    levels: str = "fixed"
    action: str = "sample"
    allowed_levels: tuple[int, ...] | None = None
    """Levels it may act at (default: all solved levels)."""
    q_values: Sequence[np.ndarray] | None = None
    """``levels="belief"``: ``hierarchy.q[i]``, per level ``k`` the action values ``[S, A_i]``
    whose quantal policy is ``policies[k]``."""
    rationality: float = 1.0
    """``levels="belief"``: lambda of the quantal response (the model's, of this car)."""
    belief_levels: tuple[int, ...] | None = None
    """``levels="belief"``: the level values of the posterior in ``Observation.level_probs``."""
    chain: LevelChain | None = None
    """A level that changes during the interaction (assigned levels only; class doc)."""

    def __post_init__(self) -> None:
        self.policies = _check_policies(self.policies, "policies")
        if self.levels == "belief":
            if self.q_values is None or self.belief_levels is None:
                raise ValueError("levels 'belief': needs q_values and belief_levels")
            self.q_values = _check_policies(self.q_values, "q_values")
            if len(self.q_values) != len(self.policies):
                raise ValueError(f"q_values: expected {len(self.policies)} levels, "
                                 f"got {len(self.q_values)}")  # fmt: skip
            lam = self.rationality
            if not (math.isfinite(lam) and lam > 0):
                raise ValueError(f"rationality: expected a finite value > 0, got {lam}")
        if self.car not in (1, 2):
            raise ValueError(f"car: expected 1 or 2, got {self.car}")
        _check_mode(self.levels, LEVEL_MODES, "levels")
        _check_mode(self.action, ACTION_MODES, "action")
        allowed = self.allowed_levels or tuple(range(len(self.policies)))
        if any(not 0 <= k < len(self.policies) for k in allowed):
            raise ValueError(f"allowed_levels: {allowed} not all in 0..{len(self.policies) - 1}")
        self.allowed_levels = tuple(sorted(allowed))
        if self.level not in self.allowed_levels:
            raise ValueError(f"level: {self.level} is not one of {self.allowed_levels}")
        if self.chain is not None and self.levels in ("online", "belief"):
            raise ValueError(f"chain: a level chain needs an assigned level, not "
                             f"levels={self.levels!r}")  # fmt: skip

    def response_level(self, other: int) -> int:
        """The allowed level that answers a ql-``other`` car (one above, capped)."""
        assert self.allowed_levels is not None
        fits = [k for k in self.allowed_levels if k <= other + 1]
        return fits[-1] if fits else self.allowed_levels[0]

    def acting_level(self, obs: Observation) -> int:
        """The level it acts at for this observation (``belief``: the answer to the MAP)."""
        if self.levels not in ("online", "belief"):
            return self.level if self.chain is None else self.chain.level_at(obs.step)
        return self.response_level(obs.map_levels[1 if self.car == 1 else 0])

    def distribution(self, obs: Observation) -> np.ndarray:
        """``p[a]`` of its car's actions for this observation."""
        if self.levels != "belief":
            return np.asarray(self.policies[self.acting_level(obs)][obs.state])
        assert self.q_values is not None and self.belief_levels is not None
        post = obs.level_probs[1 if self.car == 1 else 0]
        if len(post) != len(self.belief_levels):
            raise ValueError(f"level_probs: expected {len(self.belief_levels)} probabilities "
                             f"of the other car's level, got {len(post)}")  # fmt: skip
        from qlk.hierarchy import quantal_policy

        q = sum(float(p) * self.q_values[self.response_level(k)][obs.state]
                for p, k in zip(post, self.belief_levels, strict=True))  # fmt: skip
        return np.asarray(quantal_policy(np.asarray(q)[None, :], self.rationality)[0])

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """Action of its car from :meth:`distribution`."""
        return choose_action(self.distribution(obs), rng, self.action)


@dataclass
class TimePolicyController:
    """Acts from a time-indexed policy ``policy(step)[s, a]`` (LF-MaxEnt style).

    Args:
        policy_at: function of the step index returning the policy ``[S, A]``.
        action: ``"sample"`` or ``"argmax"``.
    """

    policy_at: object
    action: str = "sample"

    def __post_init__(self) -> None:
        _check_mode(self.action, ACTION_MODES, "action")
        if not callable(self.policy_at):
            raise TypeError("policy_at: expected a callable step -> policy[S, A]")

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """Action from ``policy_at(step)[s, :]``."""
        p = self.policy_at(obs.step)  # type: ignore[operator]
        return choose_action(np.asarray(p)[obs.state], rng, self.action)


@dataclass
class ScriptedController:
    """Plays ``actions[step]``, then ``fallback`` once the script is exhausted."""

    actions: Sequence[int]
    fallback: int

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """The scripted action of this step."""
        if obs.step < len(self.actions):
            return int(self.actions[obs.step])
        return int(self.fallback)


@dataclass
class ConstantController:
    """Always the same action (e.g. the hardest braking)."""

    action: int

    def choose(self, obs: Observation, rng: np.random.Generator) -> int:
        """The constant action."""
        return int(self.action)


def check_level_switch(value: object, name: str = "level_switch") -> float:
    """A level-switch probability (:class:`LevelBelief` ``switch``) as a float.

    Raises:
        ValueError: not a number in ``[0, 1)`` (the message names ``name``).
    """
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not 0 <= value < 1:
        raise ValueError(f"{name}: expected a probability in [0, 1), got {value!r}")
    return float(value)


@dataclass
class LevelBelief:
    """Recursive Bayesian posterior over one car's level (paper eq. 5).

    Args:
        policies: ``policies[j][s, a]`` of the observed car, one per level of ``levels``.
        levels: the level values ``K[j]`` (default ``0..len(policies) - 1``).
        prior: prior ``P(K[j])`` (default uniform).
        floor: probability floor for a policy entry (avoids ``log 0`` for actions a
            level deems impossible).
        switch: probability that the observed car's level changes between two steps, to
            each other level alike (a hidden Markov level; 0, the default, is the paper's
            fixed level of eq. 5). In ``[0, 1)``.

    With ``switch = eps > 0`` :meth:`update` is the forward filter of that hidden Markov
    model: after the Bayes step the posterior is carried one step on,
    ``P(k_{t+1}) = (1 - eps) P(k_t) + eps (1 - P(k_t)) / (n - 1)``, so that :attr:`probs`
    is always the belief about the level the car acts at next. A switching level keeps
    the posterior from growing certain of one level; without it, the posterior of a car
    that has acted like one level for a few steps stays there after it changes.
    """

    policies: Sequence[np.ndarray]
    levels: tuple[int, ...] | None = None
    prior: np.ndarray | None = None
    floor: float = 1e-300
    switch: float = 0.0
    log_post: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        self.policies = _check_policies(self.policies, "policies")
        n = len(self.policies)
        self.levels = tuple(range(n)) if self.levels is None else tuple(self.levels)
        if len(self.levels) != n:
            raise ValueError(f"levels: expected {n} level values, got {self.levels}")
        prior = np.full(n, 1.0 / n) if self.prior is None else np.asarray(self.prior, float)
        if prior.shape != (n,) or np.any(prior < 0) or prior.sum() <= 0:
            raise ValueError(f"prior: expected {n} non-negative values with a positive sum")
        check_level_switch(self.switch, "switch")
        with np.errstate(divide="ignore"):
            self.log_post = np.log(prior / prior.sum())

    def update(self, state: int, action: int) -> None:
        """Multiply in ``pi_k[state, action]`` for every level and renormalise.

        With ``switch > 0``, then carry the posterior one step on (class doc).
        """
        lik = np.array([max(float(p[state, action]), self.floor) for p in self.policies])
        lp = self.log_post + np.log(lik)
        self.log_post = lp - np.logaddexp.reduce(lp)
        n = len(self.policies)
        if self.switch > 0.0 and n > 1:
            p = np.exp(self.log_post)
            p = (1.0 - self.switch) * p + self.switch * (1.0 - p) / (n - 1)
            self.log_post = np.log(p / p.sum())

    @property
    def probs(self) -> np.ndarray:
        """Posterior ``P(K[j])`` per level index ``j`` (sums to 1)."""
        return np.exp(self.log_post)

    @property
    def map_level(self) -> int:
        """Most probable level value (ties: lowest)."""
        assert self.levels is not None
        return self.levels[int(np.argmax(self.log_post))]
