"""The one mapping between continuous traffic and the merge game's grid, in both directions.

Every user of "where is this car on the grid" imports it: extraction of recordings
(:mod:`bridge.data`), the co-simulation's control, its online level inference and its logs
(:mod:`bridge.sim`). It sits below both (it imports only :mod:`qlk`), so the layering is one
way. The grid arithmetic itself (cells, transition table) belongs to
:class:`qlk.games.merge.MergeGrid`; this module fixes how traffic is read onto it and how a
game action is turned back into traffic.

Traffic -> grid (observation):

* **Reference point.** A car is placed by its *front-bumper centre*, the point SUMO's
  ``vehicle.getPosition`` returns and the game's ``x`` means. Track files (INTERACTION
  layout) give the box centre and the heading ``psi``; :func:`front_bumper` recovers the
  front bumper as ``centre + length / 2 * (cos psi, sin psi)``, the exact inverse of
  :func:`centre_from_front` that the recorder applies to SUMO's positions. Using the
  centre's lateral offset instead lags during a sublane move, when the car is yawed.
* **Coordinates.** ``(s, lat)`` [m] is the front bumper in the scenario's merge frame
  (``sumo_scenarios.MergeZone.project``): ``s`` along the carriageway (0 at the end of the
  ending lane), ``lat`` from the ending-lane centre toward the target lane.
* **Lateral unit.** The game's lateral coordinate counts in lane spacings: ``lat`` [m] at a
  merge whose target-lane centre is at ``lat = lane_spacing`` (its zone's
  ``lane_offset``) is the game's ``lat * lane_width / lane_spacing``, so the game's lateral
  cells (``n_y1`` of them from one lane centre to the other) fit every merge, and a model
  learned at one merge drives at another (:attr:`GridMap.lane_spacing`; without it the
  merge is taken to have the game's own ``lane_width``).
* **Snapping.** Positions go to their nearest cell and ``lat`` to its nearest lateral
  cell, clipped at the grid's edges (:meth:`GridMap.cells`). The speed level is the game's
  own speed, the *cell displacement* over the last step (the game moves a car at level
  ``j`` by ``j`` cells per step, ``x' = x + v' * STEP``): ``j[t] = r[t] - r[t - 1]`` with
  ``r`` the unclipped position cell, clipped to the levels. At the first step of an
  interaction (take-over, or the first sample of an extracted one) there is no previous
  step, and the level nearest to the measured speed is used. The same rule serves the
  controller and extraction (:meth:`GridMap.encode_track` for whole trajectories).
* **The target car's lateral position** is not a grid coordinate: the game keeps car 2 on
  its lane's centre line, ``lat = lane_width``. :meth:`GridMap.target_offset` measures how
  far a real target car is from it (in lateral cells); a target more than half a cell away
  is off the grid (``lat2``). ``extract`` reports the share of target samples near it; the
  co-simulation leaves the target's lateral position to SUMO.
* **Actions.** The joint action between two grid states is the game's
  (:meth:`qlk.games.merge.MergeGrid.infer_action`); a pair of states no action connects
  has none.

Game -> traffic (control, :meth:`GridMap.command`): from the pair's grid state and the
chosen joint action, the game's successor state fixes each car's next speed level ``j'``
and car 1's next lateral cell. The commanded speed is ``j' * dv`` plus a bounded position
correction: the car is steered toward the position cell of the successor, with its offset
from the cell centre shrunk by at most ``CENTRE_PULL`` of a cell per step, so SUMO's Euler
update ``x' = x + v' * STEP`` lands in the successor's cell even on a curved road (where a
lane's arc length and the frame's ``s`` differ slightly) and the measured speed stays
within ``CENTRE_PULL * dv`` (plus that curvature term) of the level. Car 1's lateral
target is the centre of its next lateral cell. A car in its exit cell (past the modelled
section) just gets the level's speed.

What SUMO may still change is detected, not assumed: :meth:`GridMap.check_transition`
compares the state observed after a step with the game's successor and names the
coordinates that differ.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from qlk.games.merge import MergeConfig, MergeGrid

__all__ = [
    "CENTRE_PULL",
    "COORDINATES",
    "Command",
    "GridMap",
    "centre_from_front",
    "front_bumper",
    "heading_from_sumo_angle",
]

COORDINATES: tuple[str, ...] = ("x1", "lat1", "x2", "v1", "v2")
"""Names of the continuous coordinates, in the grid's cell order ``(c1, y1, c2, j1, j2)``."""

CENTRE_PULL = 0.2  # [cells per step] largest correction of a car's offset from its cell centre


def heading_from_sumo_angle(angle_deg: Any) -> Any:
    """Heading [rad, 0 = +x, counter-clockwise] of SUMO's angle [deg, 0 = north, clockwise]."""
    if isinstance(angle_deg, float | int):
        return math.radians(90.0 - angle_deg)
    return np.radians(90.0 - np.asarray(angle_deg, dtype=np.float64))


def front_bumper(xc: Any, yc: Any, psi: Any, length: Any) -> tuple[Any, Any]:
    """Front-bumper centre ``(x, y)`` [m] of boxes with centre ``(xc, yc)``, heading ``psi``."""
    half = np.asarray(length, dtype=np.float64) / 2.0
    return xc + half * np.cos(psi), yc + half * np.sin(psi)


def centre_from_front(xf: Any, yf: Any, psi: Any, length: Any) -> tuple[Any, Any]:
    """Box centre ``(x, y)`` [m] of cars with front bumper ``(xf, yf)`` (:func:`front_bumper`)."""
    half = np.asarray(length, dtype=np.float64) / 2.0
    return xf - half * np.cos(psi), yf - half * np.sin(psi)


@dataclass(frozen=True)
class Command:
    """What a controlled pair is told to do for one step."""

    v1: float
    """Car 1's commanded speed [m/s] (``setSpeed``)."""
    v2: float
    """Car 2's commanded speed [m/s]."""
    lat1: float
    """Car 1's lateral target in the merge frame [m] (centre of its next lateral cell)."""
    next_state: int
    """The game's successor state the command aims at."""


@dataclass(frozen=True, eq=False)
class GridMap:
    """The continuous <-> grid mapping of one merge grid (rules in the module docstring).

    Args:
        grid: the merge grid (its configuration and transition table).
    """

    grid: MergeGrid
    """The merge game's grid."""
    lane_spacing: float | None = None
    """The merge's centre-to-centre distance from the ending lane to the target lane [m]
    (``MergeZone.lane_offset``); ``None``: the game's ``lane_width`` (:attr:`target_lat`
    is the one in use)."""
    _lane: float = field(init=False, repr=False)
    _origin: tuple[float, ...] = field(init=False, repr=False)
    _spacing: tuple[float, ...] = field(init=False, repr=False)
    _changes: tuple[tuple[int, ...], tuple[int, ...]] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        if not isinstance(self.grid, MergeGrid):
            raise TypeError(f"grid: expected a MergeGrid, got {type(self.grid).__name__}")
        cfg = self.grid.config
        spacing = cfg.lane_width if self.lane_spacing is None else float(self.lane_spacing)
        if not (math.isfinite(spacing) and spacing > 0):
            raise ValueError(f"lane_spacing: expected a positive distance [m], got "
                             f"{self.lane_spacing}")  # fmt: skip
        object.__setattr__(self, "_lane", spacing)
        object.__setattr__(self, "_origin", (cfg.x1_min, 0.0, cfg.x2_min, 0.0, 0.0))
        object.__setattr__(self, "_spacing", (cfg.dx1, self.dy1, cfg.dx2, cfg.dv1, cfg.dv2))
        object.__setattr__(self, "_changes", (cfg.level_changes(1), cfg.level_changes(2)))

    @property
    def config(self) -> MergeConfig:
        """The grid's configuration."""
        return self.grid.config

    @property
    def dy1(self) -> float:
        """Width of car 1's lateral cell at this merge [m]."""
        return self._lane / (self.config.n_y1 - 1)

    @property
    def target_lat(self) -> float:
        """``lat`` of the target lane's centre at this merge [m] (the lane spacing)."""
        return self._lane

    def decode(self, states: Any) -> tuple[Any, ...]:
        """``(x1, lat1, x2, v1, v2)`` of grid states, ``lat1`` in this merge's metres."""
        x1, y1, x2, v1, v2 = self.grid.decode(states)
        return x1, y1 * (self.target_lat / self.config.lane_width), x2, v1, v2

    # ---- traffic -> grid -------------------------------------------------------------
    def cells(
        self,
        x1: float,
        lat1: float,
        x2: float,
        v1: float,
        v2: float,
        *,
        prev: tuple[float, float] | None = None,
    ) -> tuple[int, tuple[int, int, int, int, int]]:
        """Grid state and cells ``(c1, y1, c2, j1, j2)`` of one continuous state.

        Args:
            x1: car 1's front-bumper ``s`` [m].
            lat1: car 1's front-bumper ``lat`` [m].
            x2: car 2's front-bumper ``s`` [m].
            v1: car 1's measured speed [m/s] (used without ``prev``).
            v2: car 2's measured speed [m/s] (used without ``prev``).
            prev: ``(x1, x2)`` one step earlier [m]: the speed levels are then the cell
                displacements (module docstring).

        Without ``prev`` the same numbers as :meth:`MergeGrid.encode` (Python's ``round``
        rounds half to even like ``np.rint``), without numpy overhead: the co-simulation
        calls it per step.

        Raises:
            ValueError: on a non-finite value (names the coordinate).
        """
        shape = self.config.shape
        raw = []
        for name, v, o, d in zip(COORDINATES, (x1, lat1, x2, v1, v2), self._origin, self._spacing):
            q = (float(v) - o) / d
            if not math.isfinite(q):
                raise ValueError(f"{name}: non-finite value")
            raw.append(round(q))
        if prev is not None:
            for k, j, xp in ((0, 3, prev[0]), (2, 4, prev[1])):  # x1 -> j1, x2 -> j2
                q = (float(xp) - self._origin[k]) / self._spacing[k]
                if not math.isfinite(q):
                    raise ValueError(f"prev: non-finite value of {COORDINATES[k]}")
                raw[j] = raw[k] - round(q)
        c1, y1, c2, j1, j2 = (min(max(r, 0), n - 1) for r, n in zip(raw, shape))
        state = (((c1 * shape[1] + y1) * shape[2] + c2) * shape[3] + j1) * shape[4] + j2
        return state, (c1, y1, c2, j1, j2)

    def encode_track(
        self, x1: np.ndarray, lat1: np.ndarray, x2: np.ndarray, v1: np.ndarray, v2: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`cells` along one trajectory (speed levels from the displacements after step 0).

        Args:
            x1: car 1's front-bumper ``s`` per step ``[T + 1]`` [m].
            lat1: car 1's front-bumper ``lat`` ``[T + 1]`` [m].
            x2: car 2's front-bumper ``s`` ``[T + 1]`` [m].
            v1: car 1's measured speed ``[T + 1]`` [m/s].
            v2: car 2's measured speed ``[T + 1]`` [m/s].

        Returns:
            ``(states[T + 1], cells[T + 1, 5], error[T + 1, 5])``: the error is the
            absolute distance of each coordinate from its cell's value (x1, lat1, x2 [m];
            v1, v2 [m/s]: the level against the measured speed), 0 in ``x`` for a car
            beyond its exit cell (it has left the grid, which is what the cell says).

        Raises:
            ValueError: arrays of different lengths, empty, or non-finite (names it).
        """
        cfg = self.config
        cols = [np.asarray(c, dtype=np.float64) for c in (x1, lat1, x2, v1, v2)]
        n = cols[0].shape
        for name, c in zip(COORDINATES, cols):
            if c.ndim != 1 or c.shape != n or c.size == 0:
                raise ValueError(f"{name}: expected a 1-D array of the same length >= 1")
            if not np.all(np.isfinite(c)):
                raise ValueError(f"{name}: non-finite value")
        raw = [
            np.rint((c - o) / d).astype(np.int64)
            for c, o, d in zip(cols, self._origin, self._spacing)
        ]
        for k, j in ((0, 3), (2, 4)):
            raw[j][1:] = np.diff(raw[k])
        cells = np.stack([np.clip(r, 0, m - 1) for r, m in zip(raw, cfg.shape)], axis=1)
        states = np.asarray(self.grid.cell_index(*cells.T), dtype=np.int64)
        err = np.abs(np.stack(self.decode(states), axis=1) - np.stack(cols, axis=1))
        for k, x0, dx, nx in (
            (0, cfg.x1_min, cfg.dx1, cfg.n_x1),
            (2, cfg.x2_min, cfg.dx2, cfg.n_x2),
        ):
            err[(cells[:, k] == nx - 1) & (cols[k] >= x0 + (nx - 1) * dx), k] = 0.0
        return states, cells, err

    def offsets(self, x1: Any, lat1: Any, x2: Any, v1: Any, v2: Any) -> np.ndarray:
        """Signed distance of each coordinate from its nearest grid value, in steps ``[..., 5]``.

        Unlike :meth:`encode`'s errors these are not clipped at the grid's edges: a value
        beyond the last cell is measured from the nearest cell it would have.
        """
        vals = [np.asarray(v, dtype=np.float64) for v in (x1, lat1, x2, v1, v2)]
        vals = list(np.broadcast_arrays(*vals))
        out = [(v - o) / d for v, o, d in zip(vals, self._origin, self._spacing)]
        return np.stack([q - np.rint(q) for q in out], axis=-1)

    def target_offset(self, lat2: Any) -> Any:
        """Signed distance of car 2's ``lat`` [m] from its lane centre, in lateral cells.

        The game keeps car 2 on the target lane's centre (:attr:`target_lat`);
        ``|offset| > 0.5`` is off the grid.
        """
        return (np.asarray(lat2, dtype=np.float64) - self.target_lat) / self.dy1

    def action_between(self, state: int, next_state: int) -> tuple[int, int] | None:
        """The game's joint action from ``state`` to ``next_state`` (``None`` if none)."""
        return self.grid.infer_action(int(state), int(next_state))

    def successor(self, state: int, a1: int, a2: int) -> int:
        """The game's successor of ``state`` under the joint action ``(a1, a2)``."""
        return int(self.grid.next_state[int(state), int(a1), int(a2)])

    def exited(self, state: int) -> tuple[bool, bool]:
        """Whether car 1 / car 2 is in its exit cell in ``state``.

        The game's rule (:mod:`qlk.games.merge`): a car in the last position cell of its
        axis has left the modelled road section and is no obstacle for the other car there.
        """
        cfg = self.config
        c1, _, c2, _, _ = (int(v) for v in self.grid.cells(int(state)))
        return c1 == cfg.n_x1 - 1, c2 == cfg.n_x2 - 1

    def check_transition(self, expected: int, observed: int) -> str:
        """``""`` if the observed state is the expected one, else the coordinates that differ.

        Returns:
            E.g. ``"x1;v1"`` (names of :data:`COORDINATES`, ``;``-separated).
        """
        if int(expected) == int(observed):
            return ""
        a = self.grid.cells(int(expected))
        b = self.grid.cells(int(observed))
        return ";".join(n for n, u, v in zip(COORDINATES, a, b) if int(u) != int(v))

    # ---- grid -> traffic -------------------------------------------------------------
    def command(
        self,
        state: int,
        a1: int,
        a2: int,
        *,
        x1: float,
        x2: float,
    ) -> Command:
        """The commands that take a pair from ``state`` to its successor under ``(a1, a2)``.

        Args:
            state: the pair's grid state now.
            a1: car 1's action (``lon * 2 + lat``).
            a2: car 2's action.
            x1: car 1's measured front-bumper ``s`` now [m] (for the position correction).
            x2: car 2's measured front-bumper ``s`` now [m].

        Returns:
            The :class:`Command` (speeds [m/s], lateral target [m], successor state).
        """
        cfg = self.config
        nxt = self.successor(state, a1, a2)
        c1n, y1n, c2n, j1n, j2n = (int(v) for v in self.grid.cells(nxt))
        c1, _, c2, _, _ = (int(v) for v in self.grid.cells(int(state)))
        v1 = self._speed(x1, c1, c1n, j1n, cfg.x1_min, cfg.dx1, cfg.dv1, cfg.n_x1)
        v2 = self._speed(x2, c2, c2n, j2n, cfg.x2_min, cfg.dx2, cfg.dv2, cfg.n_x2)
        return Command(v1=v1, v2=v2, lat1=y1n * self.dy1, next_state=nxt)

    def _speed(
        self, x: float, c: int, c_next: int, j_next: int, x0: float, dx: float, dv: float, n: int
    ) -> float:  # [m/s]
        """Speed [m/s] that moves a car from ``x`` into cell ``c_next`` at level ``j_next``."""
        v = j_next * dv
        if c_next >= n - 1 or c >= n - 1 or j_next == 0:
            return v  # exit cell (no position to hold) or standing (no correction backwards)
        offset = x - (x0 + c * dx)  # [m] from the current cell's centre
        pull = max(-CENTRE_PULL * dx, min(CENTRE_PULL * dx, offset))
        target = x0 + c_next * dx + offset - pull
        return max((target - x) / self.config.step, 0.0)
