"""Merge pairs: recorded ones to insert (replay) and ones that form in SUMO traffic (live).

Coordinates: the *merge frame* of the scenario, ``frame.to_merge_frame(x, y) -> (s, lat,
lane_id)`` (``sumo_scenarios.merge_zone``): ``s`` [m] along the carriageway with 0 at the
end of the ending lane, ``lat`` [m] from the ending-lane centre toward the target lane.
Positions are front-bumper centres (SUMO's ``getPosition``, the merge game's ``x``).

Live pair rule (ours; the paper gives none): an uncontrolled car in the ending lane within
car 1's grid range upstream of the lane end, and the uncontrolled target-lane car inside
car 2's grid range that is longitudinally nearest to it (front bumpers), if that distance
is at most ``max_gap`` (``bridge.data.pairs.nearest_partner``, the partner rule of the
recorded data too). Each car is taken over at most once per run. With a merge zone
that names its SUMO lanes (``ending_lanes``, ``target_lanes``) the lanes are SUMO's and
``s`` is estimated from the lane position (``._cosim_engine``); otherwise
:func:`find_live_pairs` decides from the merge frame (ending lane: ``lat < lane_width /
2``; target lane: ``|lat - lane_width| < lane_width / 2``).

The rest differs from the recorded data's rule (``bridge.data.pairs``) because live traffic
has no future: a recording's merger is known by its completed crossing into the target
lane, and its partner is chosen at that moment; a live pair is taken over while the merger
is still on its ending lane, before it has crossed, so a merger is any car on that lane near
its end, and mergers are paired in id order, each with the nearest target left over.

The game puts car 2 upright on the target-lane centre. A target-lane car whose footprint
(its outline's corners in the merge frame) reaches more than ``TARGET_CENTRE_TOLERANCE``
beyond the upright car on its lane's centre toward the ending lane (SUMO's sublane model: a
car still finishing its lane change from the ending lane, or one standing astride the lane
line), or that is turned (``bridge.sim.safety.turned``: a car SUMO turned in a lane
change at low speed, its rear still in the lane it came from) is not taken over until it is
where the game puts it (:func:`target_on_centre`). The bridge leaves a target car's lateral
position to SUMO, so such a car stays as it was taken, where the game does not see it: a
merger one cell over touched it, a car in the lane it came from drove into its rear (traced,
DEVELOPERS.md).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

import numpy as np

from bridge.data.pairs import nearest_partner
from bridge.sim.safety import turned

__all__ = [
    "CarState",
    "grid_box",
    "lane_end_s",
    "live_pairs_by_lane",
    "MergeFrame",
    "PairSpec",
    "RecordedTrack",
    "find_live_pairs",
    "insert_car",
    "pair_spec",
    "target_on_centre",
]

TARGET_CENTRE_TOLERANCE = 0.5  # [m] how far a target car's outline may be off the game's car 2


class MergeFrame(Protocol):
    """The scenario's merge frame (``sumo_scenarios.merge_zone``)."""

    def to_merge_frame(self, x: float, y: float) -> tuple[float, float, str]:
        """``(s [m], lat [m], lane_id)`` of a network position."""
        ...


@dataclass(frozen=True)
class CarState:
    """A car's state in network coordinates (front-bumper centre)."""

    x: float
    """Network x [m]."""
    y: float
    """Network y [m]."""
    speed: float
    """Speed [m/s] >= 0."""

    def __post_init__(self) -> None:
        for name in ("x", "y", "speed"):
            v = getattr(self, name)
            if not isinstance(v, int | float) or not math.isfinite(v):
                raise ValueError(f"CarState.{name}: expected a finite number, got {v!r}")
        if self.speed < 0:
            raise ValueError(f"CarState.speed: expected >= 0, got {self.speed}")


@dataclass(frozen=True)
class RecordedTrack:
    """A recorded pair trajectory on the step grid (both cars, network frame).

    Arrays are ``[T + 1]`` over steps ``t = 0..T`` of ``STEP = 0.5 s``.
    """

    x1: np.ndarray
    """Merger front-bumper network x [m]."""
    y1: np.ndarray
    """Merger front-bumper network y [m]."""
    v1: np.ndarray
    """Merger speed [m/s]."""
    x2: np.ndarray
    """Target-lane car x [m]."""
    y2: np.ndarray
    """Target-lane car y [m]."""
    v2: np.ndarray
    """Target-lane car speed [m/s]."""
    states: np.ndarray | None = None
    """Recorded grid states ``[T + 1]`` (int), if known."""
    actions: np.ndarray | None = None
    """Recorded joint actions ``[T, 2]`` (int), if known."""

    def __post_init__(self) -> None:
        n = None
        for name in ("x1", "y1", "v1", "x2", "y2", "v2"):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.ndim != 1 or arr.size == 0:
                raise ValueError(f"RecordedTrack.{name}: expected a non-empty 1-d array")
            if not np.all(np.isfinite(arr)):
                raise ValueError(f"RecordedTrack.{name}: non-finite value")
            if n is not None and arr.size != n:
                raise ValueError(f"RecordedTrack.{name}: expected {n} steps, got {arr.size}")
            n = arr.size
            object.__setattr__(self, name, arr)
        assert n is not None
        if self.states is not None:
            st = np.asarray(self.states, dtype=np.int64)
            if st.shape != (n,):
                raise ValueError(f"RecordedTrack.states: expected shape ({n},), got {st.shape}")
            object.__setattr__(self, "states", st)
        if self.actions is not None:
            ac = np.asarray(self.actions, dtype=np.int64)
            if ac.shape != (n - 1, 2):
                raise ValueError(
                    f"RecordedTrack.actions: expected shape ({n - 1}, 2), got {ac.shape}"
                )
            object.__setattr__(self, "actions", ac)

    @property
    def n_steps(self) -> int:
        """Number of transitions T."""
        return int(self.x1.size - 1)


@dataclass(frozen=True)
class PairSpec:
    """A pair to insert in replay mode (its recorded initial state and record)."""

    interaction_id: str
    """Interaction id (vehicle ids become ``<id>.merger`` and ``<id>.target``)."""
    start_time: float
    """Simulation time at which the pair is inserted [s] (a multiple of the step)."""
    merger: CarState
    """Merger's recorded initial state."""
    target: CarState
    """Target-lane car's recorded initial state."""
    max_steps: int
    """Steps after which control is released in any case."""
    record: RecordedTrack | None = field(default=None, compare=False)
    """The recorded trajectory (for scripted replay, LF and analysis)."""
    labels: dict[str, str] = field(default_factory=dict, compare=False)
    """Recorded decision labels (``target_decision``, ``merger_decision``)."""
    start_step: int = 0
    """Recorded step at which the pair is inserted: the end of the replay's history."""
    prev_s: tuple[float, float] | None = None
    """``(s1, s2)`` [m] recorded one step before ``start_step`` (``None`` at step 0): the
    speed levels of the first observed state come from the displacement, as in the record."""

    def __post_init__(self) -> None:
        if not self.interaction_id or any(c in self.interaction_id for c in " ,\n"):
            raise ValueError(
                f"interaction_id: expected a non-empty id without spaces or commas, "
                f"got {self.interaction_id!r}"
            )
        if not math.isfinite(self.start_time) or self.start_time < 0:
            raise ValueError(f"start_time: expected a finite time >= 0, got {self.start_time}")
        if int(self.max_steps) < 1:
            raise ValueError(f"max_steps: expected >= 1, got {self.max_steps}")


def _route_from(conn: Any, edge: str) -> str:
    """Id of a route that starts at ``edge`` and follows an existing route (created once)."""
    rid = f"qlk_from_{edge}"
    if rid in conn.route.getIDList():
        return rid
    for other in sorted(conn.route.getIDList()):
        edges = list(conn.route.getEdges(other))
        if edge in edges:
            conn.route.add(rid, edges[edges.index(edge) :])
            return rid
    raise ValueError(f"no route of the scenario passes edge {edge!r}")


def insert_car(
    conn: Any, vid: str, car: CarState, *, type_id: str, exact: bool = False
) -> None:
    """Insert a car now at its network position and speed (``add`` + ``moveTo``).

    The car exists at once (before the next step) at the position's projection on the
    nearest lane (SUMO's ``convertRoad``), on the lane centre. A position on a junction's
    internal lane is moved to the start of the lane it leads to (internal lanes on a
    straight road are short: 0.1 m on DR_CHN_Merging_ZS). It is put under external control
    (speedMode 32, lane-change mode 0).

    With ``exact``, ``moveToXY`` also places it at exactly ``(x, y)``, its lateral offset
    included (a merger in the middle of its lane change), with speed ``speed``: SUMO applies
    this at the end of the *next* step, so insert one step ahead of the car's first
    observation.

    Raises:
        ValueError: if the position is not on a road with a route through it.
    """
    edge, pos, lane_index = conn.simulation.convertRoad(car.x, car.y)
    if edge.startswith(":"):
        links = conn.lane.getLinks(f"{edge}_{lane_index}")
        if links:
            nxt = links[0][0]
            edge, pos, lane_index = conn.lane.getEdgeID(nxt), 0.0, int(nxt.rsplit("_", 1)[1])
    if not edge or edge.startswith(":"):
        raise ValueError(f"{vid}: position ({car.x:.2f}, {car.y:.2f}) is not on a normal edge")
    route = _route_from(conn, edge)
    conn.vehicle.add(
        vid, route, typeID=type_id, depart="now", departLane=str(lane_index),
        departPos=f"{pos:.6f}", departSpeed=f"{car.speed:.6f}",
    )  # fmt: skip
    conn.vehicle.moveTo(vid, f"{edge}_{lane_index}", float(pos))
    if exact:
        conn.vehicle.moveToXY(vid, edge, int(lane_index), float(car.x), float(car.y), keepRoute=1)
    conn.vehicle.setSpeedMode(vid, 32)
    conn.vehicle.setLaneChangeMode(vid, 0)
    conn.vehicle.setSpeed(vid, float(car.speed))


def find_live_pairs(
    positions: dict[str, tuple[float, float]],
    frame: MergeFrame,
    *,
    exclude: set[str],
    lane_width: float,
    merger_range: tuple[float, float],
    target_range: tuple[float, float],
    max_gap: float,
    box: tuple[float, float, float, float] | None = None,
) -> list[tuple[str, str]]:
    """Pairs ``(merger_id, target_id)`` forming at the lane drop (rule in the module doc).

    Args:
        positions: front-bumper network position of every car, by id.
        frame: the merge frame.
        exclude: ids that may not be taken (controlled now or before).
        lane_width: centre-to-centre distance ending lane -> target lane [m].
        merger_range: ``[s_min, s_max)`` of the merger's front bumper [m].
        target_range: ``[s_min, s_max)`` of the target car's front bumper [m].
        max_gap: largest longitudinal distance between the two front bumpers [m].
        box: optional ``(x_min, y_min, x_max, y_max)`` [m]; cars outside are skipped
            before projecting (a cheap pre-filter; it must contain the grid ranges).

    Returns:
        Pairs sorted by merger id; every car appears at most once.
    """
    mergers: list[tuple[str, float]] = []
    targets: list[tuple[str, float]] = []
    ids = [vid for vid in sorted(positions) if vid not in exclude]
    if box is not None:
        x0, y0, x1, y1 = box
        ids = [v for v in ids if x0 <= positions[v][0] <= x1 and y0 <= positions[v][1] <= y1]
    if not ids:
        return []
    project = getattr(frame, "project", None)
    if project is not None:
        sl = project(np.array([positions[vid] for vid in ids], dtype=np.float64))
    else:
        sl = np.array([frame.to_merge_frame(*positions[vid])[:2] for vid in ids])
    for vid, (s, lat) in zip(ids, sl):
        if lat < lane_width / 2 and merger_range[0] <= s < merger_range[1]:
            mergers.append((vid, s))
        elif abs(lat - lane_width) < lane_width / 2 and target_range[0] <= s < target_range[1]:
            targets.append((vid, s))
    return _paired(mergers, targets, max_gap)


def _paired(mergers: Sequence[tuple[str, float]], targets: Sequence[tuple[str, float]],
            max_gap: float) -> list[tuple[str, str]]:
    """Each merger ``(id, s)`` in turn with the nearest target not yet paired (``max_gap``)."""
    pairs: list[tuple[str, str]] = []
    taken: set[str] = set()
    for mid, s1 in mergers:
        near = nearest_partner(s1, [t for t in targets if t[0] not in taken], max_gap=max_gap)
        if near is not None:
            taken.add(near[0])
            pairs.append((mid, near[0]))
    return pairs


def target_on_centre(lo: float, hi: float, width: float, lane_width: float) -> bool:
    """Whether a target-lane car is where the game puts car 2 (module doc).

    Args:
        lo: smallest merge-frame ``lat`` of the car's footprint [m].
        hi: largest ``lat`` of its footprint [m].
        width: the car's width [m].
        lane_width: the ``lat`` of the target-lane centre beside the car [m].

    Its footprint reaches at most ``TARGET_CENTRE_TOLERANCE`` beyond the upright car on the
    target-lane centre toward the ending lane, and it is not turned
    (:func:`bridge.sim.safety.turned`). Off the centre away from the ending lane is no
    conflict with the merger.
    """
    tol = TARGET_CENTRE_TOLERANCE
    return lo >= lane_width - width / 2 - tol and not turned(lo, hi, width)


def lane_end_s(conn: Any, frame: Any, lanes: Sequence[str]) -> dict[str, tuple[float, float]]:
    """Per lane: merge-frame ``s`` [m] of its end, and its length [m] (live detection)."""
    out = {}
    for lane in lanes:
        x, y = conn.lane.getShape(lane)[-1]
        if hasattr(frame, "project"):
            s_end = float(frame.project(np.array([[x, y]]))[0][0])
        else:
            s_end = float(frame.to_merge_frame(x, y)[0])
        out[lane] = (s_end, float(conn.lane.getLength(lane)))
    return out


def live_pairs_by_lane(
    conn: Any,
    ending_lanes: Sequence[str],
    target_lanes: Sequence[str],
    end_s: dict[str, tuple[float, float]],
    taken: set[str],
    merger_range: tuple[float, float],
    target_range: tuple[float, float],
    max_gap: float,
) -> list[tuple[str, str]]:
    """Live pairs from SUMO's lanes (the rule of :mod:`._merge_pairs`, lane-based).

    A merger is an untaken car on an ending lane, a target an untaken car on a target
    lane; ``s`` [m] of each is estimated from its lane position (``s`` of the lane's end
    minus the distance to it along the lane), which needs no projection. Each merger (in
    id order) is paired with the nearest untaken target within ``max_gap``.
    """
    lane = conn.lane
    veh = conn.vehicle

    def on(lanes: Sequence[str], lo: float, hi: float) -> list[tuple[str, float]]:
        out = []
        for ln in lanes:
            s_end, length = end_s[ln]
            for vid in lane.getLastStepVehicleIDs(ln):
                if vid not in taken:
                    s = s_end - (length - veh.getLanePosition(vid))
                    if lo <= s < hi:
                        out.append((vid, s))
        return sorted(out)

    mergers = on(ending_lanes, *merger_range)
    if not mergers:
        return []
    return _paired(mergers, on(target_lanes, *target_range), max_gap)


def grid_box(frame: Any, cfg: Any, lane_spacing: float) -> tuple[float, float, float, float] | None:
    """Bounding box [m] of the grid's road section (10 m margins), for a cheap pre-filter.

    ``lane_spacing`` [m]: the merge's target-lane ``lat`` (:class:`bridge.mapping.GridMap`).
    """
    if not hasattr(frame, "from_merge_frame"):
        return None
    s_lo = min(cfg.x1_min, cfg.x2_min) - 10.0
    s_hi = max(cfg.x1_max, cfg.x2_max) + 10.0
    pts = [
        frame.from_merge_frame(float(s), float(lat))[:2]
        for s in np.linspace(s_lo, s_hi, 16)
        for lat in (-lane_spacing, 2.0 * lane_spacing)
    ]
    xs, ys = [p[0] for p in pts], [p[1] for p in pts]
    margin = 10.0
    return (min(xs) - margin, min(ys) - margin, max(xs) + margin, max(ys) + margin)


def pair_spec(
    interaction_id: str,
    frame: Any,
    *,
    s1: np.ndarray,
    lat1: np.ndarray,
    v1: np.ndarray,
    s2: np.ndarray,
    lat2: np.ndarray,
    v2: np.ndarray,
    start_time: float,
    states: np.ndarray | None = None,
    actions: np.ndarray | None = None,
    labels: dict[str, str] | None = None,
    max_steps: int | None = None,
    start: int = 0,
    visible: int | None = None,
) -> PairSpec:
    """A replay pair from a recorded merge-frame trajectory (front bumpers, ``[T + 1]``).

    The network positions come from ``frame.from_merge_frame``. The pair is inserted at its
    recorded state at step ``start`` (the end of a replay's history); its
    :attr:`PairSpec.record` holds steps ``0..visible`` only (``None``: all), so the models
    that drive it can read nothing after them.
    """
    end = len(s1) if visible is None else int(visible) + 1
    if not 0 <= start < len(s1) or not start < end <= len(s1):
        raise ValueError(f"{interaction_id}: start step {start} and visible steps {visible} do "
                         f"not fit a record of {len(s1) - 1} steps")
    xy1 = [frame.from_merge_frame(float(s), float(la))[:2] for s, la in zip(s1[:end], lat1[:end])]
    xy2 = [frame.from_merge_frame(float(s), float(la))[:2] for s, la in zip(s2[:end], lat2[:end])]
    rec = RecordedTrack(
        x1=np.array([p[0] for p in xy1]), y1=np.array([p[1] for p in xy1]),
        v1=np.asarray(v1[:end]), x2=np.array([p[0] for p in xy2]),
        y2=np.array([p[1] for p in xy2]), v2=np.asarray(v2[:end]),
        states=None if states is None else states[:end],
        actions=None if actions is None else actions[: end - 1],
    )  # fmt: skip
    n = rec.n_steps
    return PairSpec(
        interaction_id=interaction_id,
        start_time=start_time,
        merger=CarState(float(rec.x1[start]), float(rec.y1[start]), float(rec.v1[start])),
        target=CarState(float(rec.x2[start]), float(rec.y2[start]), float(rec.v2[start])),
        max_steps=max_steps if max_steps is not None else max(n - start, 1),
        record=rec,
        labels=dict(labels or {}),
        start_step=start,
        prev_s=None if start == 0 else (float(s1[start - 1]), float(s2[start - 1])),
    )
