"""What the safety layer takes and gives back: a pair's commands and the layer's overrides.

:func:`bridge.sim.safety.bound_pair` takes a pair's intended commands for one step as a
:class:`PairCommand` and returns the command to apply with each change it made as an
:class:`Override` (:data:`BOUNDS` names the bounds). :func:`log_fields` turns one car's
overrides into its ``steps.csv`` fields (``safety_override``, ``safety_speed_cut``,
``safety_lat_held``). The bridge's step (:mod:`bridge.sim.engine`) builds the commands
and logs the overrides; the layer's rules are in :mod:`._pair_bounds`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

__all__ = ["BOUNDS", "Override", "PairCommand", "log_fields"]

BOUNDS = ("follow", "rear", "lane_gap", "side", "lane_end", "partner", "drift", "exited")
"""Names of the layer's bounds (:attr:`Override.bound`)."""
_SPEED_BOUNDS = ("follow", "rear", "lane_end", "partner", "drift", "exited")  # bounds of a speed


@dataclass(frozen=True)
class PairCommand:
    """The commands of one pair for the next step."""

    speed1: float
    """Merger's speed after the step [m/s]."""
    speed2: float
    """Target-lane car's speed after the step [m/s]."""
    lat1: float
    """Merger's lateral offset after the step [m] (the centre of the chosen cell)."""
    lat1_keep: float
    """Merger's lateral offset if its lateral move is held [m] (centre of its cell)."""
    lat1_hold: float = math.inf
    """Largest lateral offset [m] at which the merger is still on its SUMO lane (its centre
    inside the lane; ``inf`` on the target lane): where a held merger waits."""


@dataclass(frozen=True)
class Override:
    """One change the layer made to a pair's commands."""

    role: str
    """``merger`` or ``target``."""
    bound: str
    """``follow`` (speed lowered), ``rear`` (speed raised), ``lane_gap`` (a lateral move's
    start held), ``side`` (a lateral step cut short), ``lane_end`` (speed lowered to stop
    before the end of the ending lane; no obstacle id), ``partner`` (speed lowered
    behind the partner when the layer slowed the partner in the same step), ``drift``
    (speed lowered so that the taper's drift does not carry the merger into a car beside
    it or into its partner) or ``exited`` (speed lowered behind a partner that has left the
    game's road)."""
    obstacle: str
    """Vehicle id of the car the bound protects."""
    amount: float
    """``follow``, ``lane_end``, ``partner``, ``exited``: speed taken off the command
    [m/s]; ``rear``: speed added [m/s]; ``lane_gap``, ``side``: lateral move held [m]."""


def log_fields(overrides: Sequence[Override], role: str) -> tuple[str, float, float]:
    """``steps.csv`` fields of one car's overrides.

    Returns ``(safety_override, safety_speed_cut [m/s], safety_lat_held [m])``:
    ``safety_override`` joins ``bound:obstacle`` of the car's overrides with ``;`` (empty:
    the model's command was applied unchanged); ``safety_speed_cut`` is the speed taken off
    the command (negative when the ``rear`` bound raised it).
    """
    mine = [o for o in overrides if o.role == role]
    text = ";".join(f"{o.bound}:{o.obstacle}" for o in mine)
    cut = sum(-o.amount if o.bound == "rear" else o.amount
              for o in mine if o.bound in _SPEED_BOUNDS)  # fmt: skip
    held = sum(o.amount for o in mine if o.bound in ("lane_gap", "side"))
    return text, cut, held
