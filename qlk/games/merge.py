"""The two-car merge game of the paper on a grid, and the continuous <-> grid mapping.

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

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from qlk.game import Game

__all__ = [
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

STEP = 0.5  # [s] sampling period of the merge game (and of SUMO)

FEATURE_NAMES: tuple[str, ...] = ("progress", "comfort", "safety")
"""The three features of the paper (every configuration has them, in this order)."""
CRASH_FEATURE = "crash"
"""Name of the optional fourth feature (:attr:`MergeConfig.crash_feature`)."""
AGENT_NAMES: tuple[str, ...] = ("car1", "car2")
_LATERAL = ("keep", "merge")
TERMINAL_REWARDS: tuple[str, ...] = ("absorbing", "once")
"""Values of :attr:`MergeConfig.terminal_reward` (see the module doc)."""


@dataclass(frozen=True, kw_only=True)
class MergeConfig:
    """Configuration of the merge grid (all lengths in m, speeds in m/s, time in s).

    Validation happens on construction; ``ValueError`` names the bad field.
    """

    n_x1: int = 50
    """Number of longitudinal cells of car 1 (the last one is the exit cell)."""
    n_y1: int = 4
    """Number of lateral cells of car 1 (0 = ending-lane centre, n_y1-1 = target lane)."""
    n_x2: int = 50
    """Number of longitudinal cells of car 2 (the last one is the exit cell)."""
    n_v1: int = 5
    """Number of speed levels of car 1 (0 .. v_max)."""
    n_v2: int = 5
    """Number of speed levels of car 2 (0 .. v_max)."""
    x1_min: float = -60.0
    """Position of car 1's first cell [m] (front bumper; lane end at ``lane_end``)."""
    x2_min: float = -60.0
    """Position of car 2's first cell [m]."""
    lane_end: float = 0.0
    """Longitudinal position of the end of the ending lane [m]."""
    lane_width: float = 4.0
    """Centre-to-centre lateral distance from the ending lane to the target lane [m]."""
    v_max: float = 12.0
    """Top speed level [m/s]; speed levels are ``j * v_max / (n_v - 1)``."""
    accelerations: tuple[float, ...] = (-12.0, -6.0, 0.0, 6.0, 12.0)
    """Longitudinal accelerations of both cars [m/s^2]; integer multiples of
    ``dv / step`` of each car, must contain 0."""
    a_max: float = 6.0
    """Scale of the comfort feature [m/s^2] (required deceleration at which it is 1)."""
    d_safe: float = 10.0
    """Safety distance [m]: gaps at or beyond it count as fully safe."""
    car_length: float = 5.0
    """Length of both cars [m]."""
    car_width: float = 1.8
    """Width of both cars [m]."""
    step: float = STEP
    """Sampling period [s]."""
    gamma: float = 0.9
    """Discount factor of the game."""
    terminal_reward: str = "once"
    """What a terminal state is worth: ``"once"`` (its reward once, then 0: the paper's game
    and the default) or ``"absorbing"`` (it keeps paying its reward at every later step:
    its features are stored times ``1 / (1 - gamma)``). See the module doc."""
    crash_feature: bool = False
    """Add a fourth feature per car, ``crash``: 1 in collision and ran-out states, 0
    elsewhere (dimensionless), so that a failure has a learned price of its own. ``False``
    (the default, the paper's three features) is also what a model file or extraction
    without this key means. See the module doc."""
    crash_weight: float | None = None
    """With ``crash_feature``: ``None`` (default) = the crash weight is learned like every
    other weight; a number ``<= 0`` = both cars' crash weight is fixed at this value
    [reward units per failure state, the units of the quantal policy ``exp(lambda Q)``] and
    the learners keep it there (:func:`fixed_weights`). See the module doc."""
    name: str = "merge"
    """Name of this configuration (persisted with learned models)."""

    def __post_init__(self) -> None:
        for f in ("n_x1", "n_x2", "n_y1", "n_v1", "n_v2"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int | np.integer):
                raise TypeError(f"{f}: expected an int, got {type(v).__name__}")
            if v < 2:
                raise ValueError(f"{f}: expected >= 2, got {v}")
        for f in ("x1_min", "x2_min", "lane_end"):
            if not math.isfinite(float(getattr(self, f))):
                raise ValueError(f"{f}: expected a finite number, got {getattr(self, f)}")
        for f in ("lane_width", "v_max", "a_max", "d_safe", "car_length", "car_width", "step"):
            v = float(getattr(self, f))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: expected a positive finite number, got {getattr(self, f)}")
        if not 0.0 <= float(self.gamma) < 1.0:
            raise ValueError(f"gamma: expected 0 <= gamma < 1, got {self.gamma}")
        acc = tuple(float(a) for a in self.accelerations)
        object.__setattr__(self, "accelerations", acc)
        if len(acc) == 0 or len(set(acc)) != len(acc):
            raise ValueError(f"accelerations: expected distinct values, got {acc}")
        if 0.0 not in acc:
            raise ValueError(f"accelerations: must contain 0 (the stationary action), got {acc}")
        for car, nv in ((1, self.n_v1), (2, self.n_v2)):
            unit = self.v_max / (nv - 1) / self.step
            for a in acc:
                if abs(a / unit - round(a / unit)) > 1e-9:
                    raise ValueError(
                        f"accelerations: {a} m/s^2 is not an integer multiple of car {car}'s "
                        f"speed-level change per step dv/step = {unit:g} m/s^2"
                    )
        if not self.x1_min <= self.lane_end <= self.x1_max:
            raise ValueError(
                f"lane_end: {self.lane_end} m is outside car 1's grid "
                f"[{self.x1_min}, {self.x1_max}] m"
            )
        if not self.name:
            raise ValueError("name: expected a non-empty string")
        if not isinstance(self.crash_feature, bool | np.bool_):
            raise TypeError(
                f"crash_feature: expected true or false, got {type(self.crash_feature).__name__}"
            )
        object.__setattr__(self, "crash_feature", bool(self.crash_feature))
        if self.crash_weight is not None:
            cw = self.crash_weight
            if isinstance(cw, bool) or not isinstance(cw, int | float | np.floating):
                raise TypeError(f"crash_weight: expected a number or None, got {cw!r}")
            if not (math.isfinite(float(cw)) and float(cw) <= 0):
                raise ValueError(f"crash_weight: expected a finite number <= 0, got {cw}")
            if not self.crash_feature:
                raise ValueError("crash_weight: needs crash_feature = true")
            object.__setattr__(self, "crash_weight", float(cw))
        if self.terminal_reward not in TERMINAL_REWARDS:
            raise ValueError(
                f"terminal_reward: expected one of {TERMINAL_REWARDS}, got {self.terminal_reward!r}"
            )

    # ----------------------------------------------------------- derived sizes
    @property
    def dv1(self) -> float:
        """Speed-level spacing of car 1 [m/s]."""
        return self.v_max / (self.n_v1 - 1)

    @property
    def dv2(self) -> float:
        """Speed-level spacing of car 2 [m/s]."""
        return self.v_max / (self.n_v2 - 1)

    @property
    def dx1(self) -> float:
        """Cell length of car 1 [m] (= dv1 * step: level j moves j cells per step)."""
        return self.dv1 * self.step

    @property
    def dx2(self) -> float:
        """Cell length of car 2 [m]."""
        return self.dv2 * self.step

    @property
    def dy1(self) -> float:
        """Lateral cell width of car 1 [m]."""
        return self.lane_width / (self.n_y1 - 1)

    @property
    def x1_max(self) -> float:
        """Position of car 1's exit cell [m]."""
        return self.x1_min + (self.n_x1 - 1) * self.dx1

    @property
    def x2_max(self) -> float:
        """Position of car 2's exit cell [m]."""
        return self.x2_min + (self.n_x2 - 1) * self.dx2

    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        """Grid shape ``(n_x1, n_y1, n_x2, n_v1, n_v2)`` (C order of the state index)."""
        return (self.n_x1, self.n_y1, self.n_x2, self.n_v1, self.n_v2)

    @property
    def n_states(self) -> int:
        """Number of grid states."""
        return int(np.prod(self.shape))

    @property
    def feature_names(self) -> tuple[str, ...]:
        """Feature names of each car: :data:`FEATURE_NAMES`, then ``"crash"`` if enabled."""
        return feature_names(self)

    def level_changes(self, car: int) -> tuple[int, ...]:
        """Speed-level change per step of each acceleration for car 1 or 2."""
        unit = (self.dv1 if car == 1 else self.dv2) / self.step
        return tuple(int(round(a / unit)) for a in self.accelerations)


def feature_names(config: MergeConfig) -> tuple[str, ...]:
    """Feature names of each car of a merge game with ``config`` (same for both cars)."""
    return FEATURE_NAMES + ((CRASH_FEATURE,) if config.crash_feature else ())


def fixed_weights(config: MergeConfig) -> dict[int, float]:
    """Flat weight index -> value of the weights the learners hold fixed.

    Indices in ``Game.join_weights`` order (car 1's features, then car 2's): both crash
    weights when :attr:`MergeConfig.crash_weight` is set, else none.
    """
    if not config.crash_feature or config.crash_weight is None:
        return {}
    n_f = len(config.feature_names)
    crash = config.feature_names.index(CRASH_FEATURE)
    return {car * n_f + crash: config.crash_weight for car in range(len(AGENT_NAMES))}


def recovery_weights(
    weights: Sequence[Sequence[float] | np.ndarray],
    names: Sequence[Sequence[str]] | None = None,
) -> list[np.ndarray]:
    """Each car's weights over the original :data:`FEATURE_NAMES` only, for weight recovery.

    The crash price is left out of PCC/SCC and of the per-car normalisation: crash-free
    demonstrations do not identify it (module doc), and its size would dominate the norm.

    Args:
        weights: per-car weight vectors (3 weights, or 4 with the crash feature).
        names: per-car feature names (default: :data:`FEATURE_NAMES`, then ``"crash"`` for
            a fourth weight).

    Raises:
        ValueError: if a car lacks one of :data:`FEATURE_NAMES` or has an unknown feature.
    """
    known = (*FEATURE_NAMES, CRASH_FEATURE)
    out = []
    for i, w in enumerate(weights):
        arr = np.asarray(w, dtype=np.float64).reshape(-1)
        nm = tuple(names[i]) if names else known[: arr.size]
        if len(nm) != arr.size or not set(nm) <= set(known) or not set(FEATURE_NAMES) <= set(nm):
            raise ValueError(f"weights[{i}]: expected the features {FEATURE_NAMES} "
                             f"(and optionally {CRASH_FEATURE!r}), got {nm}")  # fmt: skip
        out.append(np.array([arr[nm.index(f)] for f in FEATURE_NAMES]))
    return out


def small_merge_config(**overrides: object) -> MergeConfig:
    """A 10 x 4 x 10 x 3 x 3 merge grid (3600 states, 6 x 3 actions) for fast tests.

    ``v`` in {0, 3, 6} m/s, ``dx = 1.5 m``, x from -12 m to 1.5 m, lane end at 0.
    """
    kw: dict[str, object] = dict(
        n_x1=10, n_y1=4, n_x2=10, n_v1=3, n_v2=3, x1_min=-12.0, x2_min=-12.0,
        v_max=6.0, accelerations=(-6.0, 0.0, 6.0), d_safe=6.0, name="merge-small",
    )
    kw.update(overrides)
    return MergeConfig(**kw)  # type: ignore[arg-type]


@dataclass(frozen=True, eq=False)
class MergeGrid:
    """Mapping between continuous merge states and grid states.

    A grid state is the C-order flat index of the cell ``(c1, y1, c2, j1, j2)`` in the
    grid of shape :attr:`MergeConfig.shape` (``c`` position cells, ``y1`` lateral cell,
    ``j`` speed levels).
    """

    config: MergeConfig
    """The grid's configuration."""
    next_state: np.ndarray = field(repr=False)
    """Joint transition table ``[S, A_1, A_2]`` (int32), shared with the Game."""

    def cell_index(self, c1: object, y1: object, c2: object, j1: object, j2: object) -> np.ndarray:
        """Flat state index(es) of cell(s) ``(c1, y1, c2, j1, j2)`` (arrays broadcast).

        Raises:
            ValueError: if a cell index is out of range.
        """
        cells = [np.asarray(c) for c in (c1, y1, c2, j1, j2)]
        for name, c, n in zip(("c1", "y1", "c2", "j1", "j2"), cells, self.config.shape):
            if np.any((c < 0) | (c >= n)):
                raise ValueError(f"{name}: cell index out of range [0, {n})")
        return np.ravel_multi_index(tuple(cells), self.config.shape)  # type: ignore[arg-type]

    def cells(self, state: object) -> tuple[np.ndarray, ...]:
        """Inverse of :meth:`cell_index`: ``(c1, y1, c2, j1, j2)`` of flat state(s).

        Raises:
            ValueError: if a state index is out of range.
        """
        s = np.asarray(state)
        if np.any((s < 0) | (s >= self.config.n_states)):
            raise ValueError(f"state: out of range [0, {self.config.n_states})")
        return tuple(np.unravel_index(s, self.config.shape))

    def encode(
        self, x1: object, lat1: object, x2: object, v1: object, v2: object
    ) -> tuple[np.ndarray, np.ndarray]:
        """Snap continuous state(s) to the nearest grid cell(s).

        Args:
            x1: Car 1 front-bumper position [m].
            lat1: Car 1 lateral offset from the ending-lane centre toward the target lane [m].
            x2: Car 2 front-bumper position [m].
            v1: Car 1 speed [m/s].
            v2: Car 2 speed [m/s].

        Returns:
            ``(state, snap_error)``: flat state index (int64, broadcast shape of the
            inputs) and the absolute snapping error per coordinate, shape ``(..., 5)`` in
            order ``(x1 [m], lat1 [m], x2 [m], v1 [m/s], v2 [m/s])``. Values outside the
            grid are clipped to its edge (the error then shows how far outside they were).

        Raises:
            ValueError: on non-finite input.
        """
        cfg = self.config
        raw = (x1, lat1, x2, v1, v2)
        vals = np.broadcast_arrays(*(np.asarray(v, dtype=np.float64) for v in raw))
        for name, v in zip(("x1", "lat1", "x2", "v1", "v2"), vals):
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{name}: non-finite value")
        origin = (cfg.x1_min, 0.0, cfg.x2_min, 0.0, 0.0)
        spacing = (cfg.dx1, cfg.dy1, cfg.dx2, cfg.dv1, cfg.dv2)
        cells = []
        errs = []
        for v, o, d, n in zip(vals, origin, spacing, cfg.shape):
            c = np.clip(np.rint((v - o) / d), 0, n - 1).astype(np.int64)
            cells.append(c)
            errs.append(np.abs(v - (o + c * d)))
        state = np.ravel_multi_index(tuple(cells), cfg.shape)
        return np.asarray(state, dtype=np.int64), np.stack(errs, axis=-1)

    def decode(self, state: object) -> tuple[np.ndarray, ...]:
        """Continuous values ``(x1 [m], lat1 [m], x2 [m], v1 [m/s], v2 [m/s])`` of state(s)."""
        cfg = self.config
        c1, y1, c2, j1, j2 = self.cells(state)
        return (
            cfg.x1_min + c1 * cfg.dx1,
            y1 * cfg.dy1,
            cfg.x2_min + c2 * cfg.dx2,
            j1 * cfg.dv1,
            j2 * cfg.dv2,
        )

    def action_cost_order(self) -> np.ndarray:
        """Joint actions ``(a1, a2)`` rows, ordered by preference for :meth:`infer_action`.

        Smallest total ``|acceleration|`` first, then keeping the lateral cell before
        merging; ties by index. Shape ``[A_1 * A_2, 2]``.
        """
        acc = np.abs(np.asarray(self.config.accelerations))
        n_acc = len(acc)
        rows = []
        for a1 in range(2 * n_acc):
            for a2 in range(n_acc):
                rows.append((acc[a1 // 2] + acc[a2], a1 % 2, a1, a2))
        rows.sort()
        return np.array([(r[2], r[3]) for r in rows], dtype=np.int64)

    def infer_action(self, s: int, s_next: int) -> tuple[int, int] | None:
        """The joint action ``(a1, a2)`` whose transition from ``s`` reproduces ``s_next``.

        When several actions reproduce it (saturated speeds, a car in its exit cell,
        car 1 already in the target lane, a terminal ``s``), the one with the smallest
        total ``|acceleration|``, keeping the lateral cell, is returned.
        Returns ``None`` if no action reproduces ``s_next``.

        Raises:
            ValueError: if a state index is out of range.
        """
        n = self.config.n_states
        for name, v in (("s", s), ("s_next", s_next)):
            if not 0 <= int(v) < n:
                raise ValueError(f"{name}: state {v} out of range [0, {n})")
        order = self._order
        hits = self.next_state[int(s)][order[:, 0], order[:, 1]] == int(s_next)
        idx = np.flatnonzero(hits)
        if idx.size == 0:
            return None
        a1, a2 = order[idx[0]]
        return int(a1), int(a2)

    def track(
        self, x1: object, lat1: object, x2: object, v1: object, v2: object
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Follow a recorded trajectory with grid transitions only (greedy tracking).

        An alternative to snapping every sample independently: start at the nearest cell
        of sample 0, then at each step take the joint action whose successor is nearest
        to the next sample (distance in cell units, summed over the five coordinates;
        ties as in :meth:`infer_action`). Every step is reproducible by construction; the
        returned errors show how far the grid path drifts from the recording.

        Args:
            x1: Car 1 positions ``[T]`` [m].
            lat1: Car 1 lateral offsets ``[T]`` [m].
            x2: Car 2 positions ``[T]`` [m].
            v1: Car 1 speeds ``[T]`` [m/s].
            v2: Car 2 speeds ``[T]`` [m/s].

        Returns:
            ``(states[T], actions[T-1, 2], error[T, 5])``: grid states, joint actions
            ``(a1, a2)``, and absolute errors per coordinate (units as in :meth:`encode`).

        Raises:
            ValueError: if the inputs are not 1-D arrays of one length >= 1, or non-finite.
        """
        cfg = self.config
        cols = [np.asarray(v, dtype=np.float64) for v in (x1, lat1, x2, v1, v2)]
        n = cols[0].shape
        for name, c in zip(("x1", "lat1", "x2", "v1", "v2"), cols):
            if c.ndim != 1 or c.shape != n or c.size == 0:
                raise ValueError(f"{name}: expected a 1-D array of the same length >= 1")
            if not np.all(np.isfinite(c)):
                raise ValueError(f"{name}: non-finite value")
        rec = np.stack(cols, axis=1)  # [T, 5]
        scale = np.array([cfg.dx1, cfg.dy1, cfg.dx2, cfg.dv1, cfg.dv2])
        order = self._order
        n_t = rec.shape[0]
        states = np.empty(n_t, dtype=np.int64)
        actions = np.empty((max(n_t - 1, 0), 2), dtype=np.int64)
        states[0] = self.encode(*rec[0])[0]
        for t in range(1, n_t):
            cand = self.next_state[states[t - 1]][order[:, 0], order[:, 1]]
            vals = np.stack(self.decode(cand), axis=1)
            cost = np.abs((vals - rec[t]) / scale).sum(axis=1)
            k = int(np.argmin(cost))  # first minimum = preferred action on ties
            states[t] = cand[k]
            actions[t - 1] = order[k]
        err = np.abs(np.stack(self.decode(states), axis=1) - rec)
        return states, actions, err

    @property
    def _order(self) -> np.ndarray:
        cached = self.__dict__.get("_order_cache")
        if cached is None:
            cached = self.action_cost_order()
            object.__setattr__(self, "_order_cache", cached)
        return cached

    def action_names(self) -> tuple[tuple[str, ...], tuple[str, ...]]:
        """Names of car 1's and car 2's actions, e.g. ``"a-6/keep"``, ``"a+0/merge"``."""
        acc = self.config.accelerations
        n1 = tuple(f"a{a:+g}/{lat}" for a in acc for lat in _LATERAL)
        n2 = tuple(f"a{a:+g}" for a in acc)
        return n1, n2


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


def _cell_values(cfg: MergeConfig) -> dict[str, np.ndarray]:
    """Per-cell continuous values, broadcastable over the grid shape ``[c1, y1, c2, j1, j2]``."""
    c1 = np.arange(cfg.n_x1).reshape(-1, 1, 1, 1, 1)
    y1 = np.arange(cfg.n_y1).reshape(1, -1, 1, 1, 1)
    c2 = np.arange(cfg.n_x2).reshape(1, 1, -1, 1, 1)
    j1 = np.arange(cfg.n_v1).reshape(1, 1, 1, -1, 1)
    j2 = np.arange(cfg.n_v2).reshape(1, 1, 1, 1, -1)
    return dict(
        c1=c1, y1=y1, c2=c2, j1=j1, j2=j2,
        x1=cfg.x1_min + c1 * cfg.dx1, lat1=y1 * cfg.dy1, x2=cfg.x2_min + c2 * cfg.dx2,
        v1=j1 * cfg.dv1, v2=j2 * cfg.dv2,
    )


def _required_decel(v: np.ndarray, gap: np.ndarray, a_max: float) -> np.ndarray:
    """``min(v**2 / (2 gap), a_max)``; 0 at rest; ``a_max`` at zero gap with ``v > 0``."""
    with np.errstate(divide="ignore", invalid="ignore"):
        a = np.where(v > 0, v * v / (2.0 * gap), 0.0)
    return np.minimum(np.nan_to_num(a, nan=0.0, posinf=a_max), a_max)


def _terminal_and_features(
    cfg: MergeConfig,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Terminal flags, features, collision and ran-out flags of every state (module doc).

    Returns ``terminal[S]``, ``phi_1[S, F]``, ``phi_2[S, F]`` (``F = 3``, or 4 with
    :attr:`MergeConfig.crash_feature`), ``collision[S]`` and ``ran_out[S]``.
    """
    g = _cell_values(cfg)
    shape = cfg.shape
    exited1 = g["c1"] == cfg.n_x1 - 1
    exited2 = g["c2"] == cfg.n_x2 - 1
    merged = g["y1"] == cfg.n_y1 - 1
    either_exited = exited1 | exited2
    dlon = np.abs(g["x1"] - g["x2"])
    dlat = np.abs(cfg.lane_width - g["lat1"])
    overlap_lat = dlat < cfg.car_width
    collision = (dlon < cfg.car_length) & overlap_lat & ~either_exited
    ran_out = ~merged & (g["x1"] > cfg.lane_end)
    terminal = collision | ran_out | (exited1 & exited2)

    inf = np.inf
    gap_lon = np.maximum(dlon - cfg.car_length, 0.0)
    gap_lat = np.maximum(dlat - cfg.car_width, 0.0)
    d12 = np.where(either_exited, inf, np.hypot(gap_lon, gap_lat))
    d_end = np.where(merged, inf, np.maximum(cfg.lane_end - g["x1"], 0.0))

    def safe(d: np.ndarray) -> np.ndarray:
        return (np.minimum(d, cfg.d_safe) / cfg.d_safe) ** 2

    safety1 = safe(d12) + safe(d_end)
    safety2 = safe(d12)

    ahead2 = (g["x2"] > g["x1"]) & overlap_lat & ~either_exited  # car 2 ahead of car 1
    ahead1 = (g["x1"] > g["x2"]) & overlap_lat & ~either_exited
    gap1 = np.minimum(d_end, np.where(ahead2, gap_lon, inf))
    gap2 = np.where(ahead1, gap_lon, inf)
    comfort1 = (_required_decel(g["v1"], gap1, cfg.a_max) / cfg.a_max) ** 2
    comfort2 = (_required_decel(g["v2"], gap2, cfg.a_max) / cfg.a_max) ** 2

    progress1 = (g["v1"] / cfg.v_max) ** 2 + (g["lat1"] / cfg.lane_width) ** 2
    progress2 = (g["v2"] / cfg.v_max) ** 2

    def flat(*arrs: np.ndarray) -> np.ndarray:
        return np.stack([np.broadcast_to(a, shape).reshape(-1) for a in arrs], axis=1).astype(
            np.float64
        )

    term = np.broadcast_to(terminal, shape).reshape(-1).copy()
    cols1, cols2 = [progress1, comfort1, safety1], [progress2, comfort2, safety2]
    if cfg.crash_feature:  # the same failure indicator for both cars
        failure = (collision | ran_out).astype(np.float64)
        cols1.append(failure)
        cols2.append(failure)
    phi1, phi2 = flat(*cols1), flat(*cols2)
    if cfg.terminal_reward == "absorbing":  # R(s) / (1 - gamma): the reward kept for ever
        for phi in (phi1, phi2):
            phi[term] /= 1.0 - cfg.gamma
    masks = [np.broadcast_to(m, shape).reshape(-1).copy() for m in (collision, ran_out)]
    for m in masks:
        m.setflags(write=False)
    return term, phi1, phi2, masks[0], masks[1]


def _transitions(cfg: MergeConfig, terminal: np.ndarray) -> np.ndarray:
    """Joint transition table ``next_state[s, a1, a2]`` (int32), built vectorised.

    Broadcast dims: ``[c1, y1, c2, j1, j2, lon1, lat1, lon2]``; ``a1 = lon1 * 2 + lat1``.
    Terminal states are absorbing.
    """
    n_acc = len(cfg.accelerations)
    d1 = np.asarray(cfg.level_changes(1)).reshape(1, 1, 1, 1, 1, -1, 1, 1)
    d2 = np.asarray(cfg.level_changes(2)).reshape(1, 1, 1, 1, 1, 1, 1, -1)
    lat = np.arange(2).reshape(1, 1, 1, 1, 1, 1, -1, 1)
    c1 = np.arange(cfg.n_x1, dtype=np.int32).reshape(-1, 1, 1, 1, 1, 1, 1, 1)
    y1 = np.arange(cfg.n_y1, dtype=np.int32).reshape(1, -1, 1, 1, 1, 1, 1, 1)
    c2 = np.arange(cfg.n_x2, dtype=np.int32).reshape(1, 1, -1, 1, 1, 1, 1, 1)
    j1 = np.arange(cfg.n_v1, dtype=np.int32).reshape(1, 1, 1, -1, 1, 1, 1, 1)
    j2 = np.arange(cfg.n_v2, dtype=np.int32).reshape(1, 1, 1, 1, -1, 1, 1, 1)
    j1n = np.clip(j1 + d1, 0, cfg.n_v1 - 1)
    j2n = np.clip(j2 + d2, 0, cfg.n_v2 - 1)
    c1n = np.minimum(c1 + j1n, cfg.n_x1 - 1)  # Euler with the new speed: x' = x + v' dt
    c2n = np.minimum(c2 + j2n, cfg.n_x2 - 1)
    y1n = np.minimum(y1 + lat, cfg.n_y1 - 1)
    _, n_y1, n_x2, n_v1, n_v2 = cfg.shape
    s_next = (((c1n * n_y1 + y1n) * n_x2 + c2n) * n_v1 + j1n) * n_v2 + j2n
    full = (*cfg.shape, n_acc, 2, n_acc)
    ns = np.broadcast_to(s_next, full).astype(np.int32).reshape(cfg.n_states, 2 * n_acc, n_acc)
    if terminal.any():
        t = np.flatnonzero(terminal)
        ns[t] = t.astype(np.int32)[:, None, None]
    return ns


def make_merge_game(config: MergeConfig | None = None) -> MergeGame:
    """Build the merge game for ``config`` (default: the paper's 50 x 4 x 50 x 5 x 5 grid).

    Raises:
        TypeError: if ``config`` is not a :class:`MergeConfig`.
    """
    cfg = MergeConfig() if config is None else config
    if not isinstance(cfg, MergeConfig):
        raise TypeError(f"config: expected MergeConfig, got {type(cfg).__name__}")
    terminal, phi1, phi2, collision, ran_out = _terminal_and_features(cfg)
    ns = _transitions(cfg, terminal)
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
