"""Data of a co-simulation run: settings, a pair's controllers, the result, log columns.

See :mod:`bridge.sim.cosim` for the step loop that uses them.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from bridge.sim.controller import Controller, LevelBelief
from bridge.sim.pairs import PairSpec

__all__ = [
    "MODES",
    "ControllerFactory",
    "CoSimResult",
    "CoSimSettings",
    "PairControl",
    "step_columns",
]

MODES = ("replay", "live")


@dataclass(frozen=True, kw_only=True)
class CoSimSettings:
    """Settings of one co-simulation run (validated on construction)."""

    run_id: str = "run"
    """Run id written into every log row."""
    algorithm: str = "qlk"
    """Algorithm of the model driving the pairs (logged)."""
    mode: str = "replay"
    """``"replay"`` (insert recorded pairs) or ``"live"`` (take over pairs in traffic)."""
    end_time: float | None = None
    """Simulation time at which the run stops [s]; replay default: all pairs done
    (:func:`bridge.sim.cosim.run_cosim` needs it in live mode; a step listener runs as
    long as the user's simulation)."""
    release_after: int = 4
    """Steps the merge must be complete before control is released."""
    neighbour_radius: float = 30.0
    """Background cars within this distance [m] of a pair car are logged and checked."""
    insert_type: str | None = None
    """vType of inserted (replay) cars (default: ``controlled`` if the scenario defines it,
    else SUMO's ``DEFAULT_VEHTYPE``)."""
    live_max_gap: float = 15.0
    """Live mode: largest front-bumper distance of a new pair [m]."""
    live_max_steps: int = 120
    """Live mode: steps after which a pair is released in any case."""
    live_max_pairs: int = 1_000_000
    """Live mode: most pairs taken over in one run."""
    replay_clearance: float = 1.0
    """Replay mode: time headway [s] kept free around an inserted pair. At insertion, a
    background car in the lane band of a pair car whose bumper-to-bumper gap to it is below
    ``2.5 m + replay_clearance * (speed of the rear car)`` is removed (logged as
    ``cleared_vehicles``): a recorded pair placed into other traffic would otherwise start
    overlapping or on a car's bumper. ``0`` keeps every background car."""
    safety: bool = True
    """Bound the controlled cars' commands by the non-partner traffic
    (:mod:`bridge.sim.safety`); ``False`` applies the model's commands unchanged."""

    def __post_init__(self) -> None:
        if self.mode not in MODES:
            raise ValueError(f"mode: expected one of {MODES}, got {self.mode!r}")
        if not self.run_id or "," in self.run_id:
            raise ValueError(f"run_id: expected a non-empty id without commas, got {self.run_id!r}")
        if self.end_time is not None and not (math.isfinite(self.end_time) and self.end_time > 0):
            raise ValueError(f"end_time: expected a positive time, got {self.end_time}")
        for name in ("release_after", "live_max_steps", "live_max_pairs"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"{name}: expected >= 1, got {getattr(self, name)}")
        for name in ("neighbour_radius", "live_max_gap"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name}: expected > 0, got {getattr(self, name)}")
        if not (math.isfinite(self.replay_clearance) and self.replay_clearance >= 0):
            raise ValueError(
                f"replay_clearance: expected a headway >= 0 [s], got {self.replay_clearance}"
            )


@dataclass
class PairControl:
    """The controllers of one pair and the observer's level beliefs."""

    merger: Controller
    target: Controller
    beliefs: tuple[LevelBelief, LevelBelief] | None = None
    """Level posteriors of car 1 and car 2 (``None``: no level inference)."""
    levels: tuple[int | None, int | None] = (None, None)
    """Assigned levels (logged; ``None`` when not a fixed-level driver)."""
    level_source: str = "fixed"
    """``"fixed"``, ``"prior"`` or ``"common"`` (assigned levels: given or from the recorded
    trajectory, drawn from the model's population, or its most common levels) or
    ``"online"`` or ``"belief"`` (logged: MAP of the posterior)."""
    observe: bool = False
    """SUMO drives the pair (the ``sumo`` baseline of a live experiment): the pair is
    detected, checked for collisions and logged like a learned one, but never taken over
    (its controllers are not asked; actions are logged as -1)."""


ControllerFactory = Callable[[str, PairSpec | None], PairControl]
"""``factory(interaction_id, spec_or_None_in_live_mode) -> PairControl``."""


@dataclass
class CoSimResult:
    """Everything a run produced (in memory; :mod:`.logs` writes it)."""

    step_rows: list[tuple[Any, ...]]
    """Rows of ``steps.csv`` in :func:`step_columns` order."""
    interactions: list[dict[str, Any]]
    """One summary per controlled pair (``interactions.csv``)."""
    n_levels: int
    """Number of level-posterior columns."""
    n_steps: int
    """SUMO steps simulated."""
    sumo_version: str


def step_columns(n_levels: int) -> tuple[str, ...]:
    """Column names of ``steps.csv``.

    One row per step (``time`` [s], the observation at the start of the step) and car of
    each controlled pair and each background neighbour within ``neighbour_radius``:
    ``role`` (``merger`` / ``target`` / ``background-neighbour``), ``controlled`` (0/1),
    ``x, y`` network front-bumper position [m], ``s, lat`` merge frame [m], ``speed``
    [m/s], ``acceleration`` [m/s^2], SUMO ``lane``, the pair's grid ``state``, the car's
    chosen ``action`` (-1 at the step control ends), the ``level`` it acted at, our
    outline ``collision`` flag, ``on_grid`` (1 if ``state`` is the game's successor of the
    previous step's state and joint action, 0 if not, empty at take-over and for
    neighbours), ``off_grid`` (the coordinates ``x1;lat1;x2;v1;v2`` that differ from it),
    the safety layer's changes to the car's command at this step
    (:func:`bridge.sim.overrides.log_fields`: ``safety_override`` = ``bound:obstacle`` or empty,
    ``safety_speed_cut`` [m/s], ``safety_lat_held`` [m]; empty for neighbours), and the
    observer's posterior ``p_level_k`` over the level set after this step's action (eq. 5,
    carried one step on with a level switch, :class:`bridge.sim.controller.LevelBelief`;
    empty for neighbours and for LF drivers). The ``action`` is the model's choice, also
    when the safety layer changed the command, and the posterior is updated with it
    (:mod:`bridge.sim.safety`).
    """
    base = (
        "run_id", "interaction_id", "time", "vehicle_id", "role", "controlled", "x", "y",
        "s", "lat", "speed", "acceleration", "lane", "state", "action", "level", "collision",
        "on_grid", "off_grid", "safety_override", "safety_speed_cut", "safety_lat_held",
    )  # fmt: skip
    return base + tuple(f"p_level_{k}" for k in range(n_levels))
