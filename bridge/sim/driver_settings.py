"""The settings of a co-simulation run, declared once (:mod:`bridge.settings`).

:class:`DriverSettings` holds what the experiment TOML's ``[experiment.simulation]``
(``bridge.pipeline.config.SimulationConfig``), the ``qlk-sumo simulate`` flags and the job
(:class:`bridge.sim.jobs.SimulationJob`) share: how the pairs are chosen and driven and what
a replay is given. The closed sets of names are enums; their values are what users type.
"""

from __future__ import annotations

import enum
import math
from typing import Annotated, Any

from pydantic import AllowInfNan, Strict, field_validator, model_validator

from bridge.settings import Settings, setting

__all__ = [
    "STEP",
    "Action",
    "Backend",
    "DriverSettings",
    "Finite",
    "HistoryLevels",
    "LevelRule",
    "LfFollower",
    "Mode",
    "OnOff",
    "check_history",
]

STEP = 0.5  # [s] the merge game's sampling period (one control step)

Finite = Annotated[float, Strict(), AllowInfNan(False)]
"""A finite number (an integer is accepted, a boolean or a string is not)."""


class Mode(enum.StrEnum):
    """Which pairs a run drives."""

    REPLAY = "replay"
    """Every recorded test interaction, inserted into SUMO traffic."""
    LIVE = "live"
    """Pairs that form in SUMO's traffic, taken over."""


class Action(enum.StrEnum):
    """How a driver picks its action from its policy."""

    SAMPLE = "sample"
    ARGMAX = "argmax"


class LevelRule(enum.StrEnum):
    """Where a ql-k driver's level comes from (:func:`bridge.sim.drivers.make_factory`)."""

    AUTO = "auto"
    """``history`` in replay, ``online`` in live traffic."""
    HISTORY = "history"
    PRIOR = "prior"
    ONLINE = "online"
    FIXED = "fixed"
    COMMON = "common"
    BELIEF = "belief"


class HistoryLevels(enum.StrEnum):
    """``levels = history``: the MAP level pair of the history's posterior, or a draw."""

    MAP = "map"
    SAMPLE = "sample"


class LfFollower(enum.StrEnum):
    """What an LF follower answers."""

    POLICY = "policy"
    """The leader's policy (what the model says the leader does)."""
    RECORDED = "recorded"
    """The other car's recorded trajectory: the paper's variant, which reads the future."""


class Backend(enum.StrEnum):
    """A Bellman backend of :mod:`qlk.backends`."""

    FAST = "fast"
    """numba."""
    REFERENCE = "reference"
    """plain numpy (the yardstick)."""


class OnOff(enum.StrEnum):
    """A switch."""

    ON = "on"
    OFF = "off"


def check_history(history: float, step: float = STEP) -> float:
    """``history`` [s] if it is a finite, non-negative multiple of ``step``.

    Raises:
        ValueError: ``history: expected a non-negative multiple of the 0.5 s step, got ...``.
    """
    h = float(history)
    if not math.isfinite(h) or h < 0 or abs(h / step - round(h / step)) > 1e-9:
        raise ValueError(f"history: expected a non-negative multiple of the {step:g} s step, "
                         f"got {history!r}")
    return h


class DriverSettings(Settings):
    """How a run's pairs are chosen and driven, and what a replay is given."""

    mode: Mode = setting(Mode.REPLAY, "Pair selection: `replay` every recorded test "
                         "interaction, or `live` take-over of pairs that form in SUMO traffic.")
    action: Action = setting(Action.SAMPLE, "Drivers sample their policy with the run's "
                             "generator (`sample`) or take the most likely action (`argmax`).")
    levels: LevelRule = setting(
        LevelRule.AUTO, "Where a ql-k driver's level comes from. `auto`: `history` in replay, "
        "`online` live. `history`: the MAP (or a draw, `history_levels`) of the level "
        "posterior of the pair's recorded history (paper eq. 5, the model's population of "
        "level pairs as the prior), held fixed. `prior`: drawn from that population. "
        "`common`: each car's most common level of the population. `online`: one above the "
        "other car's level inferred from its actions so far. `belief`: the quantal best "
        "response to that posterior. `fixed`: the MAP of the whole recorded trajectory "
        "(reads the future it is scored on).")
    history: Finite = setting(
        1.0, "Replay: the first `history` seconds of each test interaction are given to the "
        "models and not scored; each pair is inserted at its recorded state at their end "
        "(a multiple of 0.5 s, shorter than every test interaction; 0: from the start).",
        unit="s")
    history_levels: HistoryLevels = setting(
        HistoryLevels.MAP, "`levels = history`: drive at the MAP level pair of the history's "
        "posterior (`map`) or at one drawn from it (`sample`).")
    lf_follower: LfFollower = setting(
        LfFollower.POLICY, "LF: the follower answers the leader's policy (`policy`), or the "
        "other car's recorded trajectory (`recorded`, the paper's variant, which reads the "
        "future it is scored on; its rows have `uses_future = 1`).")
    level_switch: Finite = setting(
        0.0, "`online`/`belief`: the probability that the other car's level changes between "
        "steps, in each car's level belief (a hidden Markov level; 0: the paper's fixed "
        "level).", ge=0.0, lt=1.0)
    replay_clearance: Finite = setting(
        1.0, "Replay: time headway cleared of background cars around each inserted pair; 0 "
        "keeps every background car.", unit="s", ge=0.0)
    safety: OnOff = setting(
        OnOff.ON, "The safety layer around the learned pairs (`bridge.sim.safety`): `on` "
        "bounds their commands by the other traffic; `off` applies the model's commands "
        "unchanged.")

    @field_validator("history")
    @classmethod
    def _history_on_the_step(cls, v: float) -> float:
        check_history(v)
        return v

    @model_validator(mode="after")
    def _replay_only(self) -> Any:
        if self.mode == Mode.LIVE and self.levels == LevelRule.HISTORY:
            raise ValueError("levels: 'history' needs replay mode (live traffic has no record)")
        if self.mode == Mode.LIVE and self.lf_follower == LfFollower.RECORDED:
            raise ValueError("lf_follower: 'recorded' needs replay mode (live traffic has no "
                             "record)")
        return self

    @property
    def resolved_levels(self) -> LevelRule:
        """The level rule with ``auto`` resolved: ``history`` in replay, ``online`` live."""
        if self.levels != LevelRule.AUTO:
            return self.levels
        return LevelRule.HISTORY if self.mode == Mode.REPLAY else LevelRule.ONLINE

    @property
    def history_steps(self) -> int:
        """The history in steps (replay; 0 in live mode)."""
        return round(self.history / STEP) if self.mode == Mode.REPLAY else 0

    def uses_future(self, algorithm: str) -> bool:
        """Whether a model of ``algorithm`` (``qlk``, ``true``, ``pr2``, ``lf``) reads the future.

        The rules that read the recorded future a replay is scored on: ``fixed`` levels of a
        ql-k model, the LF follower of the recorded trajectory (labelled in Table I).
        """
        if self.mode != Mode.REPLAY:
            return False
        if algorithm == "lf":
            return self.lf_follower == LfFollower.RECORDED
        return algorithm in ("qlk", "true") and self.resolved_levels == LevelRule.FIXED
