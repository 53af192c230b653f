"""Merge pairs in track data: lanes in the merge frame, and the pairing rule.

Positions are mapped to the merge frame of ``sumo_scenarios.merge_zone`` (``s`` along the
target lane's centre line, 0 at the end of the ending lane, negative upstream; ``lat`` from
the ending lane's centre line toward the target lane, ``lat = lane_offset`` on the target
lane's centre line). Lanes are assigned from ``lat`` (vectorised; the zone's per-point
``lane_id`` is exact but costs milliseconds per point):

* ``target``: ``|lat - lane_offset| <= w_t(s) / 2``, ``w_t(s)`` the width of the SUMO
  target lane at ``s``;
* ``ending``: ``s <= 0`` and ``lane_offset - w_t(s)/2 - w_e(s) <= lat < lane_offset -
  w_t(s)/2`` (the lane right of the target lane, ``w_e(s)`` its width);
* ``other``: anything else (the median lane, the other carriageway, outside the map).

The pairing rule (ours; the paper does not give one), :func:`find_merge_pairs`:

1. A *merger* is a vehicle whose first sample in the ending or target lane is in the
   ending lane and that is later in the target lane. Its merge time ``t_m`` is the first
   target-lane sample after its last ending-lane sample (the completed crossing of the
   lane boundary by its centre).
2. Its *partner* is, among the vehicles in the target lane at ``t_m``, the nearest one
   ahead or behind (centre distance along ``s``), if that distance is at most
   ``max_gap``. Pedestrians and bicycles never take part.
3. The interaction runs on the 0.5 s grid of absolute time (timestamps that are multiples
   of 500 ms): from *first contact*, the earliest step not more than ``window`` before the
   merge step (the first step at or after ``t_m``) from which on, up to the merge step, both
   cars are present, inside the grid's longitudinal range, within ``contact_gap`` of each
   other, the merger in the ending or target lane and the partner in the target lane; to
   ``post_steps`` steps after the merge step (fewer if a track ends). Pairs with fewer
   than ``min_steps_before`` steps before the merge step are dropped.
4. Labels, from the order at the last step: the merger ends up in front -> merger
   ``merge-ahead``, partner ``yield``; otherwise ``merge-behind`` and ``not-yield``.

Step 2's choice, the nearest car along ``s`` within ``max_gap`` (the first of equals), is
:func:`nearest_partner`, which the live pairs of the co-simulation
(``bridge.sim.engine._merge_pairs``) use too. The rest is the recorded data's own: a
recording knows where each car goes, so a merger is found by its completed crossing and the
interaction is cut around it; live traffic has no future, and a pair is taken over while
the merger is still on its ending lane.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pandas as pd

from bridge.mapping import front_bumper

__all__ = [
    "AGENT_KEY",
    "LANE_ENDING",
    "LANE_OTHER",
    "LANE_TARGET",
    "STEP_MS",
    "MergePair",
    "PairingConfig",
    "PairSearch",
    "find_merge_pairs",
    "map_to_merge_frame",
    "merge_time_ms",
    "nearest_partner",
]

STEP_MS = 500  # [ms] the merge game's step (0.5 s)
AGENT_KEY: tuple[str, str, str] = ("source", "case_id", "track_id")
"""Columns that identify one agent in the reader's frame."""
LANE_ENDING, LANE_TARGET, LANE_OTHER = "ending", "target", "other"
_BBOX_MARGIN = 10.0  # [m] rows farther than this (plus a lane width) from every lane are dropped


@dataclass(frozen=True, kw_only=True)
class PairingConfig:
    """Hyperparameters of the pairing rule (module docstring)."""

    max_gap: float = 30.0
    """[m] largest centre distance along ``s`` between merger and partner at ``t_m``."""
    contact_gap: float = 40.0
    """[m] largest centre distance along ``s`` during the interaction before the merge."""
    window: float = 10.0
    """[s] longest time from first contact to the merge step."""
    post_steps: int = 4
    """Steps of 0.5 s kept after the merge step."""
    min_steps_before: int = 2
    """Fewest steps from first contact to the merge step."""
    x_min: float = -60.0
    """[m] front-bumper ``s`` below which a car is outside the grid (grid's ``x_min``)."""
    x_max: float = 13.5
    """[m] front-bumper ``s`` of the grid's exit cell (a car beyond has left the grid)."""

    def __post_init__(self) -> None:
        for f in ("max_gap", "contact_gap", "window"):
            v = float(getattr(self, f))
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{f}: expected a positive number, got {getattr(self, f)}")
        for f in ("post_steps", "min_steps_before"):
            v = getattr(self, f)
            if isinstance(v, bool) or not isinstance(v, int) or v < 0:
                raise ValueError(f"{f}: expected an int >= 0, got {v!r}")
        if not self.x_min < self.x_max:
            raise ValueError(f"x_min: expected x_min < x_max, got {self.x_min}, {self.x_max}")


@dataclass(frozen=True)
class MergePair:
    """One merger and its partner in the target lane, with the interaction's step times."""

    source: str
    """Track file of both cars."""
    case_id: int
    """Case of both cars (-1 in the raw layout)."""
    merger: str
    """Track id of the merging car (car 1 of the game)."""
    target: str
    """Track id of the target-lane car (car 2)."""
    merge_ms: int
    """Timestamp of the merge ``t_m`` [ms] (centre crosses into the target lane)."""
    start_ms: int
    """First step of the interaction [ms] (multiple of 500)."""
    merge_step_ms: int
    """The merge step [ms] (first step at or after ``merge_ms``)."""
    end_ms: int
    """Last step of the interaction [ms]."""
    merger_ahead: bool
    """Whether the merger is in front of the partner at ``end_ms``."""

    def __post_init__(self) -> None:
        for f in ("start_ms", "merge_step_ms", "end_ms"):
            if int(getattr(self, f)) % STEP_MS:
                raise ValueError(
                    f"{f}: expected a multiple of {STEP_MS} ms, got {getattr(self, f)}"
                )
        if not self.start_ms < self.merge_step_ms <= self.end_ms:
            raise ValueError(
                f"start_ms < merge_step_ms <= end_ms violated: "
                f"{self.start_ms}, {self.merge_step_ms}, {self.end_ms}"
            )

    @property
    def merger_decision(self) -> str:
        """``merge-ahead`` or ``merge-behind``."""
        return "merge-ahead" if self.merger_ahead else "merge-behind"

    @property
    def target_decision(self) -> str:
        """``yield`` (the merger ends up in front) or ``not-yield``."""
        return "yield" if self.merger_ahead else "not-yield"

    @property
    def n_steps(self) -> int:
        """Number of 0.5 s transitions from ``start_ms`` to ``end_ms``."""
        return (self.end_ms - self.start_ms) // STEP_MS


@dataclass(frozen=True)
class PairSearch:
    """Result of :func:`find_merge_pairs`."""

    pairs: tuple[MergePair, ...]
    """The pairs, sorted by source, case and merge time."""
    mergers: int
    """Vehicles that merged from the ending into the target lane."""
    dropped: dict[str, int] = field(default_factory=dict)
    """Mergers without a pair, by reason."""


def _lane_widths(zone: Any, lane_ids: tuple[str, ...]) -> tuple[np.ndarray, np.ndarray]:
    """Piecewise-constant width of a chain of SUMO lanes along ``s``: (s_end[k], width[k])."""
    by_id = {lane.id: lane for lane in zone.lanes}
    ends, widths = [], []
    for lid in lane_ids:
        lane = by_id.get(lid)
        if lane is None:
            continue
        s = zone.project(np.asarray(lane.shape[-1:], dtype=float))[0, 0]
        ends.append(float(s))
        widths.append(float(lane.width))
    if not ends:
        raise ValueError("zone: no lane geometry for its own lanes")
    return np.asarray(ends), np.asarray(widths)


def _width_at(s: np.ndarray, table: tuple[np.ndarray, np.ndarray]) -> np.ndarray:
    ends, widths = table
    k = np.clip(np.searchsorted(ends, s, side="left"), 0, len(ends) - 1)
    return widths[k]


def map_to_merge_frame(tracks: pd.DataFrame, zone: Any) -> pd.DataFrame:
    """Vehicle rows of ``tracks`` with the merge frame added.

    Args:
        tracks: the readers' frame (:data:`bridge.data.tracks.TRACK_FRAME_COLUMNS`).
        zone: a ``sumo_scenarios.MergeZone`` (``project``, ``lanes``, ``lane_offset``,
            ``ending_lanes``, ``target_lanes``).

    Returns:
        The vehicle rows near the zone's lanes (inside their bounding box widened by a lane
        width + 10 m) with columns ``s`` (the box centre's, [m]; lanes and the pairing rule
        use the centre), ``s_front`` and ``lat`` (the front bumper's, [m]: the game's
        coordinates, :func:`bridge.mapping.front_bumper` from the centre and ``psi_rad``),
        ``lane`` (``ending``/``target``/``other``, from the centre) and ``t_ms`` (timestamp).
    """
    veh = tracks[tracks["is_vehicle"].astype(bool)]
    # rows far from the merge's lanes cannot be in them: skip their (costly) projection
    pts = np.concatenate([np.asarray(lane.shape, dtype=float) for lane in zone.lanes])
    pad = max(float(lane.width) for lane in zone.lanes) + _BBOX_MARGIN
    x, y = veh["x"].to_numpy(dtype=float), veh["y"].to_numpy(dtype=float)
    near = (
        (x >= pts[:, 0].min() - pad)
        & (x <= pts[:, 0].max() + pad)
        & (y >= pts[:, 1].min() - pad)
        & (y <= pts[:, 1].max() + pad)
    )
    veh = veh[near].copy()
    if veh.empty:
        return veh.assign(s=[], s_front=[], lat=[], lane=[], t_ms=[])
    xc, yc = veh["x"].to_numpy(dtype=float), veh["y"].to_numpy(dtype=float)
    xf, yf = front_bumper(
        xc, yc, veh["psi_rad"].to_numpy(dtype=float), veh["length"].to_numpy(dtype=float)
    )
    sl = zone.project(np.stack([np.concatenate([xc, xf]), np.concatenate([yc, yf])], axis=1))
    n = len(veh)
    s, lat = sl[:n, 0], sl[:n, 1]
    w_t = _width_at(s, _lane_widths(zone, tuple(zone.target_lanes)))
    w_e = _width_at(s, _lane_widths(zone, tuple(zone.ending_lanes)))
    off = float(zone.lane_offset)
    boundary = off - w_t / 2.0
    lane = np.full(len(veh), LANE_OTHER, dtype=object)
    lane[np.abs(lat - off) <= w_t / 2.0] = LANE_TARGET
    lane[(s <= 0.0) & (lat < boundary) & (lat >= boundary - w_e)] = LANE_ENDING
    veh["s"] = s
    veh["s_front"] = sl[n:, 0]
    veh["lat"] = sl[n:, 1]
    veh["lane"] = lane
    veh["t_ms"] = veh["timestamp_ms"].astype(np.int64)
    return veh


def merge_time_ms(g: pd.DataFrame) -> int | None:
    """Merge timestamp of one agent's rows (sorted by time), or None if it is no merger."""
    lanes = g["lane"].to_numpy()
    in_two = np.flatnonzero((lanes == LANE_ENDING) | (lanes == LANE_TARGET))
    if in_two.size == 0 or lanes[in_two[0]] != LANE_ENDING:
        return None
    last_end = np.flatnonzero(lanes == LANE_ENDING)[-1]
    after = np.flatnonzero(lanes[last_end + 1 :] == LANE_TARGET)
    if after.size == 0:
        return None
    return int(g["t_ms"].to_numpy()[last_end + 1 + after[0]])


def nearest_partner(
    s: float, candidates: Iterable[tuple[str, float]], *, max_gap: float
) -> tuple[str, float] | None:
    """The partner of a merger at ``s`` [m]: the candidate nearest along ``s``, if close enough.

    Args:
        s: the merger's position along the road [m].
        candidates: ``(id, s)`` of the target-lane cars that may be its partner.
        max_gap: largest distance along ``s`` [m].

    Returns:
        ``(id, distance)`` of the nearest candidate (the first of equally near ones), or
        ``None`` when there is none or it is farther than ``max_gap``.
    """
    best: tuple[str, float] | None = None
    for cid, cs in candidates:
        d = abs(cs - s)
        if best is None or d < best[1]:
            best = (cid, d)
    return best if best is not None and best[1] <= max_gap else None


def find_merge_pairs(mapped: pd.DataFrame, *, config: PairingConfig | None = None) -> PairSearch:
    """Find merge pairs by the rule of the module docstring.

    Args:
        mapped: :func:`map_to_merge_frame` output.
        config: pairing hyperparameters (default :class:`PairingConfig`).

    Returns:
        The pairs and counts of mergers dropped, by reason.
    """
    cfg = PairingConfig() if config is None else config
    pairs: list[MergePair] = []
    dropped: Counter[str] = Counter()
    n_mergers = 0
    if mapped.empty:
        return PairSearch((), 0, {})
    for (source, case_id), scene in mapped.groupby(["source", "case_id"], sort=True):
        scene = scene.sort_values(["track_id", "t_ms"], kind="stable")
        by_agent = {str(k): g for k, g in scene.groupby("track_id", sort=True)}
        at = scene.set_index(["track_id", "t_ms"])
        for tid, g in by_agent.items():
            t_m = merge_time_ms(g)
            if t_m is None:
                continue
            n_mergers += 1
            pair, reason = _pair_for(str(source), int(case_id), tid, t_m, scene, at, cfg)
            if pair is None:
                dropped[reason] += 1
            else:
                pairs.append(pair)
    pairs.sort(key=lambda p: (p.source, p.case_id, p.merge_ms, p.merger))
    return PairSearch(tuple(pairs), n_mergers, dict(sorted(dropped.items())))


def _pair_for(
    source: str,
    case_id: int,
    merger: str,
    t_m: int,
    scene: pd.DataFrame,
    at: pd.DataFrame,
    cfg: PairingConfig,
) -> tuple[MergePair | None, str]:
    now = scene[scene["t_ms"] == t_m]
    me = now[now["track_id"] == merger].iloc[0]
    others = now[(now["track_id"] != merger) & (now["lane"] == LANE_TARGET)]
    if others.empty:
        return None, "no target-lane car at the merge"
    near = nearest_partner(float(me["s"]), zip(others["track_id"].astype(str),
                                               others["s"].astype(float)), max_gap=cfg.max_gap)
    if near is None:
        return None, "nearest target-lane car beyond max_gap"
    partner = near[0]

    def state(tid: str, t: int) -> pd.Series | None:
        key = (tid, t)
        if key not in at.index:
            return None
        row = at.loc[key]
        return row.iloc[0] if isinstance(row, pd.DataFrame) else row

    def in_grid(row: pd.Series) -> bool:
        return bool(cfg.x_min - 1e-9 <= float(row["s_front"]) <= cfg.x_max + 1e-9)

    merge_step = int(math.ceil(t_m / STEP_MS) * STEP_MS)
    a, b = state(merger, merge_step), state(partner, merge_step)
    if a is None or b is None:
        return None, "a track ends at the merge step"
    if not (in_grid(a) and in_grid(b)):
        return None, "outside the grid at the merge step"
    start = merge_step
    earliest = merge_step - int(round(cfg.window * 1000 / STEP_MS)) * STEP_MS
    t = merge_step - STEP_MS
    while t >= earliest:
        a, b = state(merger, t), state(partner, t)
        if a is None or b is None or not (in_grid(a) and in_grid(b)):
            break
        if a["lane"] not in (LANE_ENDING, LANE_TARGET) or b["lane"] != LANE_TARGET:
            break
        if abs(float(a["s"]) - float(b["s"])) > cfg.contact_gap:
            break
        start = t
        t -= STEP_MS
    if (merge_step - start) // STEP_MS < max(cfg.min_steps_before, 1):
        return None, "too few steps before the merge"
    end = merge_step
    for k_post in range(1, cfg.post_steps + 1):
        t = merge_step + k_post * STEP_MS
        if state(merger, t) is None or state(partner, t) is None:
            break
        end = t
    a, b = state(merger, end), state(partner, end)
    assert a is not None and b is not None
    pair = MergePair(
        source=source,
        case_id=case_id,
        merger=merger,
        target=partner,
        merge_ms=t_m,
        start_ms=start,
        merge_step_ms=merge_step,
        end_ms=end,
        merger_ahead=bool(float(a["s"]) > float(b["s"])),
    )
    return pair, ""
