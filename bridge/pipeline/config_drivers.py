"""The known-driver sections: ``[experiment.drivers]`` and ``[experiment.switching]``.

Part of :mod:`bridge.pipeline.config` (which re-exports both classes); declared here to
keep that module small.
"""

from __future__ import annotations

from typing import Annotated, Any, ClassVar

from pydantic import AfterValidator, Field, StrictInt, model_validator

from bridge.settings import Settings, setting
from bridge.sim.driver_settings import Finite

__all__ = ["DriversConfig", "SwitchingConfig"]

Positive = Annotated[Finite, Field(gt=0.0)]
NonNegative = Annotated[Finite, Field(ge=0.0)]
Count = Annotated[StrictInt, Field(ge=0)]


def _unique(items: tuple[Any, ...]) -> tuple[Any, ...]:
    if len(set(items)) != len(items):
        raise ValueError(f"duplicate entries in {list(items)}")
    return items


_LIST = (Field(min_length=1), AfterValidator(_unique))
CountList = Annotated[tuple[Count, ...], *_LIST]


def _weights(value: Any) -> Any:
    ok = isinstance(value, list | tuple) and all(
        isinstance(w, list | tuple) and w and all(
            isinstance(x, int | float) and not isinstance(x, bool) and x == x and abs(x) != float(
                "inf") for x in w) for w in value)  # fmt: skip
    if not ok:
        raise ValueError(f"expected one list of numbers per car, got {value!r}")
    return tuple(tuple(float(x) for x in w) for w in value)


def _level_pairs(value: Any) -> Any:
    ok = isinstance(value, list | tuple) and value and all(
        isinstance(p, list | tuple) and len(p) == 2
        and all(isinstance(k, int) and not isinstance(k, bool) and k >= 0 for k in p)
        for p in value)  # fmt: skip
    if not ok:
        raise ValueError(f"expected a non-empty list of [merger, target] level pairs, got "
                         f"{value!r}")
    return tuple((int(p[0]), int(p[1])) for p in value)


class DriversConfig(Settings):
    """``[experiment.drivers]``: known ql-k drivers that make the recording (ground truth).

    When ``weights`` is set, the ``recording`` stage writes the true model (the experiment's
    grid, these weights, ``rationality`` and ``levels``) and records SUMO traffic in which
    merge pairs are taken over by its ql-k drivers, one recording per entry of
    ``level_pairs`` (seed from ``seeds``); the truth is also simulated (model ``true``) and
    the report gives weight and level recovery (``recovery.csv``) and the round trip's
    fidelity (``fidelity.csv``).
    """

    SECTION: ClassVar[str] = "experiment.drivers"
    weights: Annotated[Any, AfterValidator(_weights)] = setting(
        (), "True reward weights per car (progress, comfort, safety; with `[experiment.grid] "
        "crash_feature` optionally a fourth, the crash price, else 0); empty = no known "
        "drivers.")
    rationality: Positive = setting(1.0, "True lambda of both cars.")
    levels: CountList = setting((0, 1, 2), "The true model's level set.")
    level_pairs: Annotated[Any, AfterValidator(_level_pairs)] = setting(
        ((0, 1), (1, 2), (2, 1), (1, 1)), "`[merger, target]` levels of each recording.")
    seeds: CountList = setting((21, 22, 23, 24), "SUMO and demand seed of each recording "
                                  "(one per level pair).")
    duration: Positive = setting(300.0, "Recorded time of each recording.", unit="s")
    warmup: NonNegative = setting(60.0, "Warm-up before recording.", unit="s")
    level_switch: Finite = setting(
        0.0, "The drivers' own level dynamics: each step each car leaves its level with this "
        "probability for another of `levels` (its own seeded chain from its `level_pairs` "
        "level; `qlk-sumo record --level-switch`); 0: each car keeps its level.",
        ge=0.0, lt=1.0)

    @model_validator(mode="after")
    def _consistent(self) -> Any:
        if len(self.seeds) != len(self.level_pairs):
            raise ValueError(f"seeds: expected one seed per level pair ({len(self.level_pairs)})"
                             f", got {len(self.seeds)}")
        if self.weights and len(self.weights) != 2:
            raise ValueError(f"weights: expected 2 cars, got {len(self.weights)}")
        if any(k not in self.levels for p in self.level_pairs for k in p):
            raise ValueError(f"level_pairs: levels must be in {list(self.levels)}")
        return self

    @property
    def enabled(self) -> bool:
        """Whether the recording is made by known drivers."""
        return bool(self.weights)

    def dynamics(self) -> dict[str, Any]:
        """This section as a manifest entry, without ``level_switch`` at its default (0)."""
        out = self.to_dict()
        if self.level_switch == 0.0:
            out.pop("level_switch", None)
        return out  # type: ignore[no-any-return]


class SwitchingConfig(Settings):
    """``[experiment.switching]``: known drivers with and without level changes, both models.

    With ``recordings`` set, ``qlk-sumo run`` runs :mod:`bridge.pipeline.switching`: per
    entry the known drivers of ``[experiment.drivers]`` are recorded with that switch
    probability, and ours is learned on the recording twice, with fixed levels and with the
    level dynamics of ``[experiment.learner] level_switch``; recovery, Table I and the
    per-step level posteriors of the four are written side by side.
    """

    SECTION: ClassVar[str] = "experiment.switching"
    recordings: Annotated[tuple[Annotated[Finite, Field(ge=0.0, lt=1.0)], ...],
                          AfterValidator(_unique)] = setting(
        (), "The drivers' switch probability of each recording set (`[experiment.drivers] "
        "level_switch`); empty = not a switching experiment.")  # fmt: skip

    @property
    def enabled(self) -> bool:
        """Whether the experiment is a switching one."""
        return bool(self.recordings)
