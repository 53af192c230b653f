"""Putting a car under the bridge's control and giving it back to SUMO.

:func:`take_control` switches off SUMO's own speed and lane-change control of a
:class:`Car` (speedMode 32, lane-change mode 0, fast sublane moves), :func:`release_car`
gives a car back to SUMO's default modes (:data:`DEFAULT_SPEED_MODE`,
:data:`DEFAULT_LANE_CHANGE_MODE`), :func:`save_control` / :func:`restore_control` undo the
take-over of a live SUMO car with its own settings, and :func:`end_lateral_request`
cancels the bridge's last lateral request on a car being given back.
:mod:`._cosim_engine` calls them when it takes a pair over and releases it;
:mod:`._control_step` commands the cars in between.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.safety import CONTROLLED_SPEED_MODE

__all__ = [
    "DEFAULT_LANE_CHANGE_MODE",
    "DEFAULT_SPEED_MODE",
    "Car",
    "end_lateral_request",
    "release_car",
    "restore_control",
    "save_control",
    "take_control",
]

DEFAULT_SPEED_MODE = 31
DEFAULT_LANE_CHANGE_MODE = 1621


@dataclass
class Car:
    """A controlled car: SUMO id and size [m]."""

    vid: str
    length: float
    width: float


def take_control(conn: SumoConnection, car: Car) -> None:
    """Put a car under external control (speedMode 32, lane-change mode 0, fast sublanes)."""
    v = conn.vehicle
    v.setSpeedMode(car.vid, CONTROLLED_SPEED_MODE)
    v.setLaneChangeMode(car.vid, 0)
    v.setMaxSpeedLat(car.vid, 5.0)
    v.setParameter(car.vid, "laneChangeModel.lcAccelLat", "50")
    # a slow or standing car may still move a lateral cell per step, as in the game
    v.setParameter(car.vid, "laneChangeModel.lcMaxSpeedLatStanding", "5")


def release_car(conn: SumoConnection, car: Car, present: set[str]) -> None:
    """Give a car back to SUMO's models (if it is still in the network)."""
    if car.vid not in present:
        return
    v = conn.vehicle
    v.setSpeed(car.vid, -1)
    v.setSpeedMode(car.vid, DEFAULT_SPEED_MODE)
    v.setLaneChangeMode(car.vid, DEFAULT_LANE_CHANGE_MODE)


def end_lateral_request(conn: SumoConnection, car: Car, present: set[str]) -> None:
    """Cancel the bridge's last ``changeSublane`` request on a car being given back.

    SUMO keeps a TraCI lateral request until it is done; one it cannot finish (a move
    toward the road edge, the lane drifting under the car on a taper) outlives the release
    and overrides the car's own lane changing: a released merger then stood at the end of
    its ending lane for good and jammed the merge (DEVELOPERS.md). A request of 0 m is done
    at once.
    """
    if car.vid in present:
        conn.vehicle.changeSublane(car.vid, 0.0)


_LC_PARAMS = ("laneChangeModel.lcAccelLat", "laneChangeModel.lcMaxSpeedLatStanding")


def save_control(conn: SumoConnection, car: Car) -> tuple[Any, ...]:
    """What :func:`take_control` changes on a car (``""``: a parameter not set)."""
    v = conn.vehicle
    params = []
    for name in _LC_PARAMS:
        try:
            params.append(v.getParameter(car.vid, name))
        except conn.exceptions:
            params.append("")
    return (v.getSpeedMode(car.vid), v.getLaneChangeMode(car.vid), v.getMaxSpeedLat(car.vid),
            *params)  # fmt: skip


def restore_control(conn: SumoConnection, car: Car, saved: tuple[Any, ...]) -> None:
    """Undo :func:`take_control` with what :func:`save_control` read."""
    v = conn.vehicle
    speed_mode, lc_mode, max_lat, *params = saved
    v.setSpeed(car.vid, -1)
    v.setSpeedMode(car.vid, int(speed_mode))
    v.setLaneChangeMode(car.vid, int(lc_mode))
    v.setMaxSpeedLat(car.vid, float(max_lat))
    for name, value in zip(_LC_PARAMS, params, strict=True):
        if value != "":
            v.setParameter(car.vid, name, str(value))
