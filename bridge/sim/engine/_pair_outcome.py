"""A controlled pair's interaction so far: its metrics, collisions, end and summary row.

:class:`ActivePair` is a pair under control with what its ``interactions.csv`` row
accumulates; :func:`assess` judges one observation of it (the game's transition, gaps,
time to collision, collisions of the pair and its neighbours, whether the interaction
ends) and :meth:`ActivePair.tally` adds that to the pair; :func:`summary` is the row.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.mapping import GridMap, heading_from_sumo_angle
from bridge.sim.engine._merge_pairs import PairSpec
from bridge.sim.engine._outlines import Outline, colliding_pairs, time_to_collision
from bridge.sim.engine._pair_observation import PairObservation, sumo_outline
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.engine._takeover import Car
from bridge.sim.runinfo import CoSimSettings, PairControl
from qlk.games.merge import MergeConfig

__all__ = ["ActivePair", "Assessment", "assess", "pair_outlines", "summary"]


@dataclass(frozen=True)
class Assessment:
    """What one observation of a pair says about its interaction (:func:`assess`)."""

    on_grid: int | str
    """1 if the state is the game's successor of the last step's command, 0 if not, ``""``
    at the first step."""
    off_grid: str
    """The grid coordinates that differ from the expected successor (``""``: none)."""
    gap: float
    """Distance of the two cars' outlines in the merge frame [m]."""
    ttc: float | None
    """Time to collision [s] when the cars overlap laterally (``None``: they do not)."""
    merged: bool
    """The merger is on the target lane's cell."""
    merged_for: int
    """Steps the merge has been complete, this one included."""
    hits: tuple[tuple[str, str], ...]
    """Overlapping outlines that involve a pair car."""
    reason: str | None
    """Why the interaction ends now (``None``: it goes on)."""

    @property
    def hit_ids(self) -> set[str]:
        """The cars of :attr:`hits`."""
        return {vid for p in self.hits for vid in p}


@dataclass
class ActivePair:
    """A pair under control and what its interaction summary accumulates."""

    pid: str
    merger: Car
    target: Car
    control: PairControl
    spec: PairSpec | None
    start_time: float
    max_steps: int
    dt: float
    step: int = 0
    merge_step: int | None = None
    merge_order: str = "none"
    merged_for: int = 0
    min_gap: float = math.inf
    ttc_min: float = math.inf
    collision: bool = False
    pair_collision: bool = False
    collided_with: set[str] = field(default_factory=set)
    cleared: tuple[str, ...] = ()
    expected: int | None = None
    """The game's successor state the last step's command aimed at."""
    prev: tuple[float, float] | None = None
    """``(s1, s2)`` [m] observed at the previous step (speed levels from displacements)."""
    off_grid_steps: int = 0
    commanded: int = 0  # car-steps with a command applied
    overridden: int = 0  # of them, changed by the safety layer

    @property
    def vids(self) -> tuple[str, str]:
        """Vehicle ids of the merger and the target car."""
        return (self.merger.vid, self.target.vid)

    def tally(self, obs: PairObservation, a: Assessment) -> None:
        """Add one step's observation and assessment to the interaction's summary."""
        m, g = obs.merger, obs.target
        self.prev = (m.s, g.s)
        if isinstance(a.on_grid, int):
            self.off_grid_steps += 1 - a.on_grid
        self.min_gap = min(self.min_gap, a.gap)
        if a.ttc is not None:
            self.ttc_min = min(self.ttc_min, a.ttc)
        if a.merged and self.merge_step is None:
            self.merge_step = self.step
            self.merge_order = "merger_first" if m.s > g.s else "target_first"
        self.merged_for = a.merged_for
        if a.hits:
            self.collision = True
            self.pair_collision = self.pair_collision or tuple(sorted(self.vids)) in a.hits
            self.collided_with.update(a.hit_ids - set(self.vids))


def pair_outlines(
    conn: SumoConnection, ap: ActivePair, obs: PairObservation
) -> dict[str, Outline]:
    """The outlines of the pair cars (their set sizes) and of their neighbours (SUMO's)."""
    m, g = obs.merger, obs.target
    outlines = {
        m.vid: Outline(m.x, m.y, heading_from_sumo_angle(m.angle), ap.merger.length,
                       ap.merger.width),
        g.vid: Outline(g.x, g.y, heading_from_sumo_angle(g.angle), ap.target.length,
                       ap.target.width),
    }  # fmt: skip
    for n in obs.neighbours:
        outlines[n.vid] = sumo_outline(conn, n.vid, n.x, n.y, n.angle)
    return outlines


def assess(
    ap: ActivePair,
    obs: PairObservation,
    outlines: dict[str, Outline],
    *,
    cfg: MergeConfig,
    grid: GridMap,
    terminal: np.ndarray,
    release_after: int,
) -> Assessment:
    """Judge a pair's observation: transition, gaps, collisions and the end of control.

    The interaction ends if the grid state is terminal, the merge has been complete for
    more than ``release_after`` steps, or ``ap.max_steps`` were driven.
    """
    m, g = obs.merger, obs.target
    on_grid: int | str = ""
    off_grid = ""
    if ap.expected is not None:
        off_grid = grid.check_transition(ap.expected, obs.state)
        on_grid = int(not off_grid)
    # metrics (merge frame; car 2 on the target-lane centre)
    lm, lg = ap.merger, ap.target
    gap_lon = max(abs(m.s - g.s) - (lg.length if g.s > m.s else lm.length), 0.0)
    gap_lat = max(abs(g.lat - m.lat) - (lm.width + lg.width) / 2, 0.0)
    ttc: float | None = None
    if gap_lat == 0.0:
        if g.s >= m.s:
            ttc = time_to_collision(g.s, g.speed, m.s, m.speed, lg.length)
        else:
            ttc = time_to_collision(m.s, m.speed, g.s, g.speed, lm.length)
    merged = bool(obs.cells[1] == cfg.n_y1 - 1)
    merged_for = ap.merged_for + 1 if merged else 0
    hits = tuple(p for p in colliding_pairs(outlines) if m.vid in p or g.vid in p)
    reason: str | None = None
    if terminal[obs.state]:
        reason = "terminal"
    elif merged and merged_for > release_after:
        reason = "merged"
    elif ap.step >= ap.max_steps:
        reason = "max_steps"
    return Assessment(on_grid, off_grid, math.hypot(gap_lon, gap_lat), ttc, merged,
                      merged_for, hits, reason)  # fmt: skip


def summary(ap: ActivePair, settings: CoSimSettings, reason: str) -> dict[str, Any]:
    """The ``interactions.csv`` row of a pair whose control ended for ``reason``."""
    beliefs = ap.control.beliefs
    maps: tuple[Any, Any] = (
        (beliefs[0].map_level, beliefs[1].map_level) if beliefs else ("", "")
    )
    assigned = ap.control.levels
    if ap.control.level_source in ("online", "belief"):
        lv = maps
    else:
        lv = tuple("" if a is None else a for a in assigned)  # type: ignore[assignment]
    labels = ap.spec.labels if ap.spec is not None else {}
    order = ap.merge_order
    return {
        "run_id": settings.run_id,
        "interaction_id": ap.pid,
        "algorithm": settings.algorithm,
        "mode": settings.mode,
        "merger_id": ap.merger.vid,
        "target_id": ap.target.vid,
        "start_time": ap.start_time,
        "n_steps": ap.step,
        "end_reason": reason,
        "level_merger": lv[0],
        "level_target": lv[1],
        "level_source": ap.control.level_source,
        "map_level_merger": maps[0],
        "map_level_target": maps[1],
        "merge_order": order,
        "merger_decision": {"merger_first": "merge_ahead", "target_first": "merge_behind"}.get(
            order, "none"
        ),
        "target_decision": {"merger_first": "yield", "target_first": "not_yield"}.get(
            order, "none"
        ),
        "merge_time": "" if ap.merge_step is None else ap.merge_step * ap.dt,
        "min_gap": ap.min_gap,
        "collision": int(ap.collision),
        "pair_collision": int(ap.pair_collision),
        "collided_with": ";".join(sorted(ap.collided_with)),
        "ttc_min": ap.ttc_min,
        "cleared_vehicles": ";".join(ap.cleared),
        "off_grid_steps": ap.off_grid_steps,
        "safety_overrides": ap.overridden,
        "commanded_car_steps": ap.commanded,
        "override_share": ap.overridden / ap.commanded if ap.commanded else 0.0,
        "recorded_merger_decision": labels.get("merger_decision", ""),
        "recorded_target_decision": labels.get("target_decision", ""),
        "merger_length": ap.merger.length,  # not in interactions.csv: for ssm_pairs.csv
        "target_length": ap.target.length,
    }
