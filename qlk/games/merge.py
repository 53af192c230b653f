"""The two-car merge game of the paper on a grid, and the continuous <-> grid mapping.

This module assembles the game (:func:`make_merge_game`) and re-exports the public names
of its parts: the configuration (:mod:`qlk.games.merge_config`), the grid mapping
(:mod:`qlk.games.merge_grid`), the state tables (:mod:`qlk.games.merge_tables`) and the
weights the learners fix or compare (:mod:`qlk.games.merge_weights`).

Tian, Tomizuka and Sun (IROS 2021), Sec. V-B: car 1 drives in a lane that ends and
must merge into the target lane, where car 2 drives. Dynamics
``[x1', y1', x2', v1', v2'] = [v1, w1, v2, a1, a2]`` sampled every ``STEP = 0.5 s``.

Coordinates (shared with ``bridge/``, see DEVELOPERS.md):

* ``x`` [m]: longitudinal position of the *front bumper* along the carriageway,
  ``x = lane_end`` (default 0) at the end of the ending lane, negative upstream.
* ``lat1`` [m]: lateral offset of car 1 from the centre of the ending lane toward the
  target lane; ``lat1 = lane_width`` is the centre of the target lane. Grid cell
  ``y1 = 0`` is the ending-lane centre, ``y1 = n_y1 - 1`` the target-lane centre.
  Car 2 always drives on the target-lane centre.
* ``v`` [m/s]: speed, ``v = j * dv`` for speed level ``j = 0 .. n_v - 1``,
  ``dv = v_max / (n_v - 1)``.

Grid design (chosen so that snapped recordings are reproducible by some action):

* ``dx_i = dv_i * STEP``: a car at speed level ``j`` moves exactly ``j`` cells per step.
* Positions use the *new* speed, as SUMO's Euler update does:
  ``x' = x + v' * STEP`` (cell ``c' = c + j'``).
* Every acceleration is an integer multiple of ``dv / STEP``, i.e. changes the speed
  level by an integer per step (speeds saturate at ``0`` and ``v_max``).
* Defaults: ``dv = 3 m/s`` (``v`` in {0, 3, 6, 9, 12} m/s: dense, slow urban-expressway
  traffic; the DR_CHN_Merging_ZS recordings are slow), ``dx = 1.5 m``, 50 cells = 73.5 m
  from ``x = -60 m`` to ``x = 13.5 m``: the last 60 m of the about 118 m ending lane and
  the start of the two-lane section. ``lane_width = 4.0 m``: centre-to-centre distance
  of the ending lane (mean width 4.6 m) and the middle lane (mean 3.47 m), i.e.
  (4.6 + 3.47) / 2 = 4.04 m. ``n_y1 = 4`` lateral cells of 4/3 m.
* The last position cell of each car is its *exit* cell: a car there has left the
  modelled road section; it stays there, and it is no obstacle for the other car.

Actions: car 1 has ``len(accelerations) * 2`` actions ``a1 = lon * 2 + lat`` (``lon``
indexes :attr:`MergeConfig.accelerations`, ``lat`` = 0 keep lateral cell, 1 move one
lateral cell toward the target lane, saturating there); car 2 has
``len(accelerations)`` actions. With the defaults 10 x 5, the paper's joint action set.
The stationary action ("what a ql-0 agent assumes of the other") is zero acceleration
and keeping the lateral cell.

Terminal states: a collision (outlines overlap: ``|x1 - x2| < car_length`` and the
lateral centre distance ``< car_width``, neither car exited); car 1 running out of its
lane (``x1 > lane_end`` while not yet fully in the target lane, ``y1 < n_y1 - 1``); both
cars in their exit cells.

What a terminal state is worth (:attr:`MergeConfig.terminal_reward`). The core
:class:`~qlk.game.Game` pays the reward for *entering* a state and nothing after a
terminal one. With ``"once"`` (the default, the paper's game) a terminal state pays its
reward one time and the game is over: every later step is worth 0. Then linear rewards
are not shift-invariant: a feature that is nearly constant over the visited states (car
1's safety feature on the paper run's demonstrations: its lane-end term is 1 in every
visited state) acts as a per-step bias, and a negative bias makes ending the game early
better than driving on (``/work/shared/notes/numerics.md``). With ``"absorbing"`` a
terminal state is an absorbing state that keeps paying its own reward at every later
step: its features are stored multiplied by ``1 / (1 - gamma)``, so that entering it
pays ``sum_t gamma**t R(s) = R(s) / (1 - gamma)``. A level ``k >= 1`` solved against
given policies of the others then gets the same ``c / (1 - gamma)`` added to every action
value by a constant reward ``c``, however the game ends, and keeps its policy (tested).
ql-0, which looks one step ahead only, still weighs a terminal successor ``1 / (1 -
gamma)`` times as much as a live one, so the whole hierarchy is not shift-invariant. The
Bellman equations, their gradients and the backends are untouched (only the feature
table changes), and every algorithm (ql-k, PR2, LF, the synthetic ground truth) sees the
same game. It is not the
default: relearned on the paper run it did not remove the learned pairs' collisions
(README, "Why learned pairs collide").

Features (per car, ``phi[s, f]`` with ``f`` = progress, comfort, safety; paper Sec. V-B).
All features are raw, non-negative "magnitudes"; the *weights* carry the signs. The
convention, identical for every algorithm (ql-k, PR2, LF) and for the ground truth of
the synthetic experiment: progress and safety are goods (positive true weights),
comfort is a cost (negative true weight).

* progress: car 1 ``(v1 / v_max)**2 + (lat1 / lane_width)**2``; car 2 ``(v2 / v_max)**2``
  (car 2's lateral term would be the constant 1, which would only act as a survival
  bonus; it is left out).
* comfort: the paper's ``(a / a_max)**2`` depends on the action, but a
  :class:`~qlk.game.Game` rewards only the *entered* state and the previous speed is not
  part of the state (keeping it would multiply the grid by 25). We use the state-only
  analogue ``(a_req / a_max)**2`` with ``a_req = min(v**2 / (2 * gap), a_max)``, the
  deceleration the car would need to stop before the nearest obstacle ahead of it (the
  lane end for car 1 while not merged; the other car when it is ahead and laterally
  overlapping; ``gap`` is bumper to bumper, ``a_req = 0`` without obstacle or at rest).
  It is the braking effort the state commits the driver to, it is not collinear with
  progress (``v**2``) or safety (distance only), and it is exactly recoverable from the
  state, so the weight-recovery experiment is honest.
* safety: ``sum_o (min(d_o, d_safe) / d_safe)**2`` over obstacles ``o``: the other car
  (``d`` = Euclidean gap between the outlines; no obstacle, i.e. ``d = d_safe``, once
  either car has exited) and, for car 1 while not merged, the lane end
  (``d = max(lane_end - x1, 0)``; ``d_safe`` once merged).

* crash (only with :attr:`MergeConfig.crash_feature`, then the fourth feature of both
  cars): 1 in a *failure* state, a collision or car 1 running out of its lane (both
  terminal, see above), 0 everywhere else (live states and both cars exited). Its weight
  is the price of a failure in reward units; it is paid
  on top of the state's ordinary reward (progress, comfort and safety keep their values
  there), so a crash weight of 0 is exactly the 3-feature game (tested). Both cars pay it for
  either failure: car 2 did not leave the road when car 1 ran out of its lane, but the
  interaction failed all the same, and a car 2 that paid nothing would be indifferent to
  blocking the merger until it runs out. Its weight is learned, or fixed by
  :attr:`MergeConfig.crash_weight` (below).

In terminal states the stored features are these values times ``1 / (1 - gamma)`` when
``terminal_reward = "absorbing"`` (see above).

Learned or fixed crash weight (:attr:`MergeConfig.crash_weight`). Demonstrations of
drivers that never crash cannot tell the learner what a crash costs. For a ql-0 driver
(one step of look-ahead) crash-free demonstrations push the weight down only; for level
``k >= 1`` the weight also enters the value of every state from which a failure can
still happen, and a positive weight then rewards the risky states the demonstrations do
visit (SUMO's mergers drive on toward the lane end): on the paper run ours learned +2.2
for car 1 and its ql-0 pairs entered crash states more often than without the feature
(README, "Why learned pairs collide"). The weight is not identified, not even its sign.
``crash_weight = c`` (``c <= 0``) therefore fixes it for both cars: the price of a
failure is then a modelling assumption in reward units (at rationality ``lambda`` the
odds of a ql-0 driver's action into a failure against any action into a live state are
``exp(lambda c)`` times what they are without it), held by all three learners
(:func:`fixed_weights`); the other weights are learned as before. The gradients stay
exact (the fixed weight is left out of the optimised vector; the features, the Bellman
equations and the backends are untouched).
Weight recovery (PCC/SCC after per-car normalisation) is over the three original
features only (:func:`recovery_weights`): the crash weight is either not identified or
not learned, and its size would dominate the norm.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from qlk.game import Game
from qlk.games.merge_config import (
    AGENT_NAMES,
    CRASH_FEATURE,
    FEATURE_NAMES,
    STEP,
    TERMINAL_REWARDS,
    MergeConfig,
    feature_names,
    small_merge_config,
)
from qlk.games.merge_grid import MergeGrid
from qlk.games.merge_tables import terminal_and_features, transitions
from qlk.games.merge_weights import fixed_weights, recovery_weights

__all__ = [
    "AGENT_NAMES",
    "CRASH_FEATURE",
    "FEATURE_NAMES",
    "STEP",
    "TERMINAL_REWARDS",
    "MergeConfig",
    "MergeGame",
    "MergeGrid",
    "feature_names",
    "fixed_weights",
    "make_merge_game",
    "recovery_weights",
    "small_merge_config",
]


@dataclass(frozen=True, eq=False)
class MergeGame:
    """The merge game: the core :class:`~qlk.game.Game`, its grid and configuration."""

    game: Game
    """The grid game (states in :class:`MergeGrid` order, agents car1 and car2)."""
    grid: MergeGrid
    """Continuous <-> grid mapping."""
    config: MergeConfig
    """The configuration it was built from."""
    collision: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=bool))
    """``[S]`` (bool, read-only): the collision states (outlines overlap, neither car exited)."""
    ran_out: np.ndarray = field(repr=False, default_factory=lambda: np.zeros(0, dtype=bool))
    """``[S]`` (bool, read-only): car 1 past the lane end, not in the target lane."""


def make_merge_game(config: MergeConfig | None = None) -> MergeGame:
    """Build the merge game for ``config`` (default: the paper's 50 x 4 x 50 x 5 x 5 grid).

    Raises:
        TypeError: if ``config`` is not a :class:`MergeConfig`.
    """
    cfg = MergeConfig() if config is None else config
    if not isinstance(cfg, MergeConfig):
        raise TypeError(f"config: expected MergeConfig, got {type(cfg).__name__}")
    terminal, phi1, phi2, collision, ran_out = terminal_and_features(cfg)
    ns = transitions(cfg, terminal)
    stat_lon = cfg.accelerations.index(0.0)
    grid = MergeGrid(cfg, ns)
    names1, names2 = grid.action_names()
    game = Game(
        next_state=ns,
        terminal=terminal,
        features=(phi1, phi2),
        gamma=cfg.gamma,
        stationary_actions=(2 * stat_lon, stat_lon),
        name=cfg.name,
        agent_names=AGENT_NAMES,
        feature_names=(cfg.feature_names, cfg.feature_names),
        action_names=(names1, names2),
    )
    # Share the Game's read-only table with the grid (no second copy of a large array).
    object.__setattr__(grid, "next_state", game.next_state)
    return MergeGame(game=game, grid=grid, config=cfg, collision=collision, ran_out=ran_out)
