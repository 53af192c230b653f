"""Configuration of the merge grid (:class:`MergeConfig`), its constants and a small grid.

The meaning of every field (coordinates, grid design, features, terminal states, the
crash weight) is described in :mod:`qlk.games.merge`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = [
    "AGENT_NAMES",
    "CRASH_FEATURE",
    "FEATURE_NAMES",
    "STEP",
    "TERMINAL_REWARDS",
    "MergeConfig",
    "feature_names",
    "small_merge_config",
]

STEP = 0.5  # [s] sampling period of the merge game (and of SUMO)

FEATURE_NAMES: tuple[str, ...] = ("progress", "comfort", "safety")
"""The three features of the paper (every configuration has them, in this order)."""
CRASH_FEATURE = "crash"
"""Name of the optional fourth feature (:attr:`MergeConfig.crash_feature`)."""
AGENT_NAMES: tuple[str, ...] = ("car1", "car2")
"""Names of the two cars (merger, then target-lane car)."""
TERMINAL_REWARDS: tuple[str, ...] = ("absorbing", "once")
"""Values of :attr:`MergeConfig.terminal_reward` (see :mod:`qlk.games.merge`)."""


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
