"""Data of a co-simulation run: settings, a pair's controllers, the result, log columns.

See :mod:`bridge.sim.engine` for the step loop that uses them.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

from pydantic import AfterValidator, Field, Strict, StrictBool, StrictInt

from bridge.settings import Settings, setting
from bridge.sim.driver_settings import DriverSettings, Finite, Mode, OnOff
from bridge.sim.drivers._controllers import Controller, LevelBelief
from bridge.sim.engine._merge_pairs import PairSpec

__all__ = [
    "MODES",
    "ControllerFactory",
    "CoSimResult",
    "CoSimSettings",
    "PairControl",
    "step_columns",
]

MODES = tuple(m.value for m in Mode)


def _run_id(value: str) -> str:
    if not value or "," in value:
        raise ValueError(f"expected a non-empty id without commas, got {value!r}")
    return value


def _shared(name: str) -> Any:
    """A field of :class:`~bridge.sim.driver_settings.DriverSettings` (declared once, there)."""
    return DriverSettings.model_fields[name]


class CoSimSettings(Settings):
    """Settings of one co-simulation run (validated on construction; errors name the field).

    ``mode`` and ``replay_clearance`` are the run's :class:`DriverSettings`; ``safety`` is
    its ``safety`` switch as the engine reads it (``True`` for ``on``).
    """

    run_id: Annotated[str, Strict(), AfterValidator(_run_id)] = setting(
        "run", "Run id written into every log row.")
    algorithm: str = setting("qlk", "Algorithm of the model driving the pairs (logged).")
    mode: Mode = _shared("mode")
    end_time: Annotated[Finite, Field(gt=0.0)] | None = setting(
        None, "Simulation time at which the run stops; replay default: all pairs done "
        "(`run_cosim` needs it in live mode; a step listener runs as long as the user's "
        "simulation).", unit="s")
    release_after: Annotated[StrictInt, Field(ge=1)] = setting(
        4, "Steps the merge must be complete before control is released.")
    neighbour_radius: Annotated[Finite, Field(gt=0.0)] = setting(
        30.0, "Background cars within this distance of a pair car are logged and checked.",
        unit="m")
    insert_type: str | None = setting(
        None, "vType of inserted (replay) cars (default: `controlled` if the scenario "
        "defines it, else SUMO's `DEFAULT_VEHTYPE`).")
    live_max_gap: Annotated[Finite, Field(gt=0.0)] = setting(
        15.0, "Live mode: largest front-bumper distance of a new pair.", unit="m")
    live_max_steps: Annotated[StrictInt, Field(ge=1)] = setting(
        120, "Live mode: steps after which a pair is released in any case.")
    live_max_pairs: Annotated[StrictInt, Field(ge=1)] = setting(
        1_000_000, "Live mode: most pairs taken over in one run.")
    replay_clearance: Finite = _shared("replay_clearance")
    safety: StrictBool = setting(
        DriverSettings.model_fields["safety"].default == OnOff.ON,
        "Bound the controlled cars' commands by the non-partner traffic (`bridge.sim.safety`); "
        "`False` applies the model's commands unchanged.")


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
    (``log_fields`` of ``bridge/sim/safety/_override_log.py``: ``safety_override`` =
    ``bound:obstacle`` or empty,
    ``safety_speed_cut`` [m/s], ``safety_lat_held`` [m]; empty for neighbours), and the
    observer's posterior ``p_level_k`` over the level set after this step's action (eq. 5,
    carried one step on with a level switch, :class:`bridge.sim.drivers.LevelBelief`;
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
