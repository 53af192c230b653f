"""The co-simulation step loop: learned drivers take over merge pairs in SUMO traffic.

At every step (``STEP = 0.5 s``), for each controlled pair (sorted by interaction id, so
the run's generator is drawn in a fixed order):

1. read both cars (front-bumper position, speed, heading) and map them into the merge
   frame and onto the merge game's grid state (:meth:`MergeGrid.encode`). Values are
   read with direct getter calls, not subscriptions: with libsumo a call costs about
   1 us, and subscription results would arrive one step late;
2. check collisions of the pair and its neighbours from outlines (:mod:`.collision`);
3. end the interaction if the grid state is terminal, the merge has been complete for
   ``release_after`` steps, a car left the network, or ``max_steps`` were driven;
4. otherwise ask each car's controller for its action, update the observer's level
   posterior (paper eq. 5) and apply the action as the game's transition
   (:meth:`bridge.mapping.GridMap.command`): each car's speed is set to its next speed
   level (plus a bounded correction toward its next position cell) by ``setSpeed`` under
   speedMode 32 (SUMO's Euler update then moves the car by ``v' * STEP``, the merge game's
   ``x' = x + v' * STEP``), and the merger's lateral position by ``changeSublane`` to the
   centre of its next lateral cell (sublane model); with
   ``settings.safety`` the commands first pass the safety layer (:mod:`.safety`), which
   bounds them by the traffic other than the partner and reports its overrides;
5. log one row per pair car and per background neighbour (in memory; written by
   :mod:`.logs` at the end of the run). ``on_grid`` says whether the state observed at
   this step is the game's successor of the previous step's state and actions;
   ``off_grid`` names the coordinates that differ when it is not.

So every controlled transition is meant to be the game's; what SUMO still changes (e.g. a
lateral move it does not complete) shows in ``on_grid``. On release the cars go back to SUMO
(``setSpeed(-1)``, speedMode 31, lane-change mode 1621). Background cars keep SUMO's
models and react to the controlled cars.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bridge.mapping import GridMap, heading_from_sumo_angle
from bridge.sim.collision import Outline, colliding_pairs, time_to_collision
from bridge.sim.connection import SumoConnection
from bridge.sim.controller import Controller, Observation
from bridge.sim.frame import fast_frame
from bridge.sim.pairs import (
    CarState,
    MergeFrame,
    PairSpec,
    find_live_pairs,
    grid_box,
    insert_car,
    lane_end_s,
    live_pairs_by_lane,
)
from bridge.sim.runinfo import (
    MODES,
    ControllerFactory,
    CoSimResult,
    CoSimSettings,
    PairControl,
    step_columns,
)
from bridge.sim.safety import FrameCar, PairCommand, bound_pair, log_fields

__all__ = [
    "MODES",
    "CoSimEngine",
    "CoSimResult",
    "CoSimSettings",
    "PairControl",
    "ControllerFactory",
    "run_cosim",
    "step_columns",
]

DEFAULT_SPEED_MODE = 31
DEFAULT_LANE_CHANGE_MODE = 1621
CLEAR_MIN_GAP = 2.5  # [m] SUMO's default minGap: the standstill part of the clearance
CLEAR_LAT_MARGIN = 0.3  # [m] lateral margin of a pair car's lane band


@dataclass
class _Car:
    vid: str
    length: float
    width: float


@dataclass
class _Active:
    pid: str
    merger: _Car
    target: _Car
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


def _clear_around(
    conn: SumoConnection,
    frame: MergeFrame,
    cars: Sequence[tuple[_Car, CarState]],
    exclude: set[str],
    headway: float,
) -> tuple[str, ...]:
    """Remove the background cars too close to just-inserted pair cars; return their ids.

    A background car ``B`` conflicts with a pair car ``C`` when their lateral distance in
    the merge frame is below half their widths plus :data:`CLEAR_LAT_MARGIN` and the
    bumper-to-bumper gap is below ``CLEAR_MIN_GAP + headway * v_rear`` (``v_rear`` the speed
    of the car behind).
    """
    if headway <= 0.0:
        return ()
    veh = conn.vehicle
    others = [vid for vid in sorted(veh.getIDList()) if vid not in exclude]
    if not others:
        return ()
    pos = {vid: veh.getPosition(vid) for vid in others}
    reach = 100.0  # [m] nothing farther can conflict at the grid's speeds
    near = [
        vid for vid in others
        if min(math.hypot(pos[vid][0] - st.x, pos[vid][1] - st.y) for _, st in cars) <= reach
    ]  # fmt: skip
    sl = _frame_sl(frame, [(st.x, st.y) for _, st in cars] + [pos[v] for v in near])
    removed = []
    for vid, (sb, lb) in zip(near, sl[len(cars):], strict=True):
        length, width, vb = veh.getLength(vid), veh.getWidth(vid), veh.getSpeed(vid)
        for (car, st), (sc, lc) in zip(cars, sl, strict=False):
            if abs(lb - lc) >= (width + car.width) / 2 + CLEAR_LAT_MARGIN:
                continue
            gap, v_rear = (sb - length - sc, st.speed) if sb >= sc else (sc - car.length - sb, vb)
            if gap < CLEAR_MIN_GAP + headway * v_rear:
                removed.append(vid)
                break
    for vid in removed:
        veh.remove(vid)
    return tuple(removed)


def _frame_sl(frame: MergeFrame, xy: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """``(s, lat)`` of network points (one vectorised ``project`` when the frame has one)."""
    project = getattr(frame, "project", None)
    if project is not None:
        return [(float(s), float(la)) for s, la in project(np.array(xy, dtype=np.float64))]
    return [frame.to_merge_frame(x, y)[:2] for x, y in xy]


def _read(conn: SumoConnection, vid: str) -> tuple[float, float, float, float, float, str]:
    v = conn.vehicle
    x, y = v.getPosition(vid)
    return (x, y, v.getSpeed(vid), v.getAcceleration(vid), v.getAngle(vid), v.getLaneID(vid))


def _take_control(conn: SumoConnection, car: _Car) -> None:
    v = conn.vehicle
    v.setSpeedMode(car.vid, 32)
    v.setLaneChangeMode(car.vid, 0)
    v.setMaxSpeedLat(car.vid, 5.0)
    v.setParameter(car.vid, "laneChangeModel.lcAccelLat", "50")
    # a slow or standing car may still move a lateral cell per step, as in the game
    v.setParameter(car.vid, "laneChangeModel.lcMaxSpeedLatStanding", "5")


def _release(conn: SumoConnection, car: _Car, present: set[str]) -> None:
    if car.vid not in present:
        return
    v = conn.vehicle
    v.setSpeed(car.vid, -1)
    v.setSpeedMode(car.vid, DEFAULT_SPEED_MODE)
    v.setLaneChangeMode(car.vid, DEFAULT_LANE_CHANGE_MODE)


_LC_PARAMS = ("laneChangeModel.lcAccelLat", "laneChangeModel.lcMaxSpeedLatStanding")


def _save_control(conn: SumoConnection, car: _Car) -> tuple[Any, ...]:
    """What :func:`_take_control` changes on a car (``""``: a parameter not set)."""
    v = conn.vehicle
    params = []
    for name in _LC_PARAMS:
        try:
            params.append(v.getParameter(car.vid, name))
        except conn.exceptions:
            params.append("")
    return (v.getSpeedMode(car.vid), v.getLaneChangeMode(car.vid), v.getMaxSpeedLat(car.vid),
            *params)  # fmt: skip


def _restore_control(conn: SumoConnection, car: _Car, saved: tuple[Any, ...]) -> None:
    """Undo :func:`_take_control` with what :func:`_save_control` read."""
    v = conn.vehicle
    speed_mode, lc_mode, max_lat, *params = saved
    v.setSpeed(car.vid, -1)
    v.setSpeedMode(car.vid, int(speed_mode))
    v.setLaneChangeMode(car.vid, int(lc_mode))
    v.setMaxSpeedLat(car.vid, float(max_lat))
    for name, value in zip(_LC_PARAMS, params, strict=True):
        if value != "":
            v.setParameter(car.vid, name, str(value))


class CoSimEngine:
    """The co-simulation as a stateful engine: one :meth:`step` per SUMO step.

    :func:`run_cosim` is a loop over it (``step`` then ``conn.step()``);
    :class:`bridge.sim.listener.LearnedDrivers` calls it from a step listener of a
    simulation the user owns. Each :meth:`step` does, at the current SUMO time ``t``
    (before SUMO's next step): insert the replay pairs due at ``t``, take over the live
    pairs that formed (live mode), and observe, log, decide and act for every controlled
    pair (module doc), releasing the pairs whose interaction ended.

    Args:
        conn: the open connection (:func:`bridge.sim.connection.open_sumo` or
            :func:`bridge.sim.connection.attach`).
        frame: the scenario's merge frame.
        merge: the merge game (``.game``, ``.grid``, ``.config``).
        pairs: replay mode: the pairs to insert at their ``start_time``.
        factory: builds the controllers of each pair.
        settings: run settings (``end_time`` is the caller's loop's business).
        rng: the run's generator (the only randomness of the bridge).
        n_levels: number of level-posterior columns of ``steps.csv``.
        restore: on release, give a live car back the speed mode, lane-change mode,
            lateral speed and lateral acceleration it had at take-over (``False``:
            SUMO's defaults, as :func:`run_cosim` does).
        exclude: vehicles never taken over in live mode (a predicate on the id).

    Raises:
        ValueError: SUMO's step length differs from the game's, or ids are not unique.
    """

    def __init__(
        self,
        conn: SumoConnection,
        frame: MergeFrame,
        merge: Any,
        *,
        pairs: Sequence[PairSpec] = (),
        factory: ControllerFactory,
        settings: CoSimSettings,
        rng: np.random.Generator,
        n_levels: int = 0,
        restore: bool = False,
        exclude: Callable[[str], bool] | None = None,
    ) -> None:
        cfg = merge.config
        self.conn, self.merge, self.cfg = conn, merge, cfg
        self.factory, self.settings, self.rng = factory, settings, rng
        self.n_levels = n_levels
        self.restore, self.exclude = restore, exclude
        self.grid = GridMap(merge.grid)
        self.frame = frame = fast_frame(frame)
        self.box = grid_box(frame, cfg)
        zone = getattr(frame, "zone", None) or frame
        self.ending_lanes = tuple(getattr(zone, "ending_lanes", ()))
        self.target_lanes = tuple(getattr(zone, "target_lanes", ()))
        self.lane_ends = lane_ends = lane_end_s(conn, frame, self.ending_lanes + self.target_lanes)
        self.m_range, self.t_range = (cfg.x1_min, cfg.lane_end), (cfg.x2_min, cfg.x2_max)

        def overlapping(lanes: tuple[str, ...], lo: float, hi: float) -> tuple[str, ...]:
            """Lanes whose ``s`` extent meets ``[lo, hi)`` (5 m margins)."""
            return tuple(
                ln for ln in lanes
                if lane_ends[ln][0] >= lo - 5.0 and lane_ends[ln][0] - lane_ends[ln][1] < hi + 5.0
            )  # fmt: skip

        self.live_ending = overlapping(self.ending_lanes, *self.m_range)
        self.live_target = overlapping(self.target_lanes, *self.t_range)
        self.dt = dt = conn.step_length()
        if abs(dt - cfg.step) > 1e-9:
            raise ValueError(f"step: SUMO's step {dt} s differs from the merge game's {cfg.step} s")
        insert_type = settings.insert_type
        if insert_type is None and pairs:
            insert_type = (
                "controlled" if "controlled" in conn.vehicletype.getIDList() else "DEFAULT_VEHTYPE"
            )
        self.insert_type = insert_type
        self.pending = deque(sorted(pairs, key=lambda p: (p.start_time, p.interaction_id)))
        if len({p.interaction_id for p in pairs}) != len(pairs):
            raise ValueError("pairs: interaction ids must be unique")
        self.active: dict[str, _Active] = {}
        self.arriving: dict[str, _Active] = {}  # inserted one step ahead (exact placement)
        self.rows: list[tuple[Any, ...]] = []
        self.summaries: list[dict[str, Any]] = []
        self.taken: set[str] = set()
        self.gone: set[str] = set()  # removed this step: SUMO drops them at the next step
        self.saved: dict[str, tuple[Any, ...]] = {}  # restore: control state at take-over
        self.n_live = 0
        self.blank_levels = ("",) * n_levels
        self.sumo_version = conn.version()

    @property
    def idle(self) -> bool:
        """Replay mode with nothing left to insert or control (the run is over)."""
        return (
            self.settings.mode == "replay"
            and not self.pending
            and not self.active
            and not self.arriving
        )

    def step(self, t: float | None = None) -> None:
        """Insert, take over, control and release at SUMO time ``t`` (default: now)."""
        if t is None:
            t = self.conn.time()
        self.insert_due(t)
        present, positions = self._take_live(t)
        if self.active:
            self._control(t, present, positions)
        self.gone.clear()

    def observe(self, pid: str) -> tuple[int, tuple[float, float, float, float, float]] | None:
        """Grid state and ``(s1, lat1, s2, v1, v2)`` of a controlled pair now.

        Read and mapped as the control step reads them (``None``: a car has left).
        """
        ap = self.active[pid]
        present = set(self.conn.vehicle.getIDList()) - self.gone
        if ap.merger.vid not in present or ap.target.vid not in present:
            return None
        x1, y1, v1, *_ = _read(self.conn, ap.merger.vid)
        x2, y2, v2, *_ = _read(self.conn, ap.target.vid)
        (s1, lat1), (s2, _) = _frame_sl(self.frame, [(x1, y1), (x2, y2)])
        state, _ = self.grid.cells(s1, lat1, s2, v1, v2, prev=ap.prev)
        return int(state), (s1, lat1, s2, v1, v2)

    def insert_due(self, t: float) -> None:
        """Insert the replay pairs due at ``t + dt`` and take them over (part of :meth:`step`).

        A pair is inserted one step before its start time, placed by ``moveToXY`` so that it
        stands at exactly its recorded position (lateral offset included) when it is first
        observed, at its start time (:func:`~bridge.sim.pairs.insert_car`). A pair due at
        the very first step of a run is inserted at once, on its lane's centre.
        """
        conn, cfg, active = self.conn, self.cfg, self.active
        for pid in sorted(self.arriving):
            if self.arriving[pid].start_time <= t + 1e-9:  # placed: clear around, take over
                ap = active[pid] = self.arriving.pop(pid)
                ap.cleared = self._clear(ap)
        while self.pending and self.pending[0].start_time <= t + self.dt + 1e-9:
            spec = self.pending.popleft()
            ahead = spec.start_time > t + 1e-9
            m = _Car(f"{spec.interaction_id}.merger", cfg.car_length, cfg.car_width)
            g = _Car(f"{spec.interaction_id}.target", cfg.car_length, cfg.car_width)
            for car, state in ((m, spec.merger), (g, spec.target)):
                insert_car(conn, car.vid, state, type_id=str(self.insert_type), exact=ahead)
                conn.vehicle.setLength(car.vid, car.length)
                conn.vehicle.setWidth(car.vid, car.width)
                _take_control(conn, car)
                self.taken.add(car.vid)
            ap = _Active(
                spec.interaction_id, m, g, self.factory(spec.interaction_id, spec), spec,
                max(spec.start_time, t), spec.max_steps, self.dt,
            )  # fmt: skip
            if ahead:
                self.arriving[spec.interaction_id] = ap
            else:
                active[spec.interaction_id] = ap
                ap.cleared = self._clear(ap)

    def _clear(self, ap: _Active) -> tuple[str, ...]:
        """Remove the background cars too close to a pair at its start (``replay_clearance``)."""
        assert ap.spec is not None
        pairs = (*self.active.values(), *self.arriving.values())
        controlled = {ap.merger.vid, ap.target.vid}.union(
            *({a.merger.vid, a.target.vid} for a in pairs)
        )  # released pair cars are background again
        cleared = _clear_around(
            self.conn, self.frame, ((ap.merger, ap.spec.merger), (ap.target, ap.spec.target)),
            controlled, self.settings.replay_clearance,
        )  # fmt: skip
        self.gone.update(cleared)
        return cleared

    def _take_live(
        self, t: float
    ) -> tuple[set[str] | None, dict[str, tuple[float, float]] | None]:
        """Live mode: take over the pairs that formed; return what it read of the network."""
        conn, settings, cfg = self.conn, self.settings, self.cfg
        present: set[str] | None = None
        positions: dict[str, tuple[float, float]] | None = None
        if settings.mode != "live" or self.n_live >= settings.live_max_pairs:
            return present, positions
        blocked = self.taken
        if self.exclude is not None:
            blocked = blocked | {v for v in conn.vehicle.getIDList() if self.exclude(v)}
        if self.ending_lanes and self.target_lanes:
            found = live_pairs_by_lane(
                conn, self.live_ending, self.live_target, self.lane_ends, blocked, self.m_range,
                self.t_range, settings.live_max_gap,
            )  # fmt: skip
        else:
            present = set(conn.vehicle.getIDList())
            cand_pos = {vid: conn.vehicle.getPosition(vid) for vid in sorted(present)}
            found = find_live_pairs(
                cand_pos, self.frame, exclude=blocked, lane_width=cfg.lane_width,
                merger_range=self.m_range, target_range=self.t_range,
                max_gap=settings.live_max_gap, box=self.box,
            )  # fmt: skip
        for mid, tid in found[: settings.live_max_pairs - self.n_live]:
            pid = f"live{self.n_live:05d}"
            self.n_live += 1
            m = _Car(mid, conn.vehicle.getLength(mid), conn.vehicle.getWidth(mid))
            g = _Car(tid, conn.vehicle.getLength(tid), conn.vehicle.getWidth(tid))
            control = self.factory(pid, None)
            for car in (m, g):
                if control.observe:  # the sumo baseline: SUMO keeps driving the pair
                    self.taken.add(car.vid)
                    continue
                if self.restore:
                    self.saved[car.vid] = _save_control(conn, car)
                _take_control(conn, car)
                self.taken.add(car.vid)
            self.active[pid] = _Active(
                pid, m, g, control, None, t, settings.live_max_steps, self.dt
            )
        return present, positions

    def _control(
        self,
        t: float,
        present: set[str] | None,
        positions: dict[str, tuple[float, float]] | None,
    ) -> None:
        conn, active = self.conn, self.active
        if present is None:
            present = set(conn.vehicle.getIDList()) - self.gone
        if positions is None:
            positions = {vid: conn.vehicle.getPosition(vid) for vid in sorted(present)}
        for pid in sorted(active):
            ap = active[pid]
            done = _control_pair(
                conn, ap, self.frame, self.cfg, self.grid, self.merge.game.terminal,
                present, positions, self.rows, self.rng, self.settings, self.blank_levels, t,
            )  # fmt: skip
            if done is not None:
                self._release_pair(ap, present)
                self.summaries.append(_summary(ap, self.settings, done))
                del active[pid]

    def _release_pair(self, ap: _Active, present: set[str]) -> None:
        if ap.control.observe:  # never taken over
            return
        for car in (ap.merger, ap.target):
            saved = self.saved.pop(car.vid, None)
            if saved is None:
                _release(self.conn, car, present)
            elif car.vid in present:
                _restore_control(self.conn, car, saved)

    def release_all(self) -> None:
        """Give every controlled pair back to SUMO (end reason ``end_of_run``)."""
        present = set(self.conn.vehicle.getIDList())
        for pid in sorted(self.active):
            ap = self.active.pop(pid)
            self._release_pair(ap, present)
            self.summaries.append(_summary(ap, self.settings, "end_of_run"))

    def result(self, n_steps: int) -> CoSimResult:
        """What the run produced so far; pairs still controlled count as ``end_of_run``."""
        summaries = self.summaries + [
            _summary(self.active[pid], self.settings, "end_of_run") for pid in sorted(self.active)
        ]
        summaries.sort(key=lambda d: (d["start_time"], d["interaction_id"]))
        return CoSimResult(list(self.rows), summaries, self.n_levels, n_steps, self.sumo_version)


def run_cosim(
    conn: SumoConnection,
    frame: MergeFrame,
    merge: Any,
    *,
    pairs: Sequence[PairSpec] = (),
    factory: ControllerFactory,
    settings: CoSimSettings,
    rng: np.random.Generator,
    n_levels: int = 0,
    on_step: Callable[[CoSimEngine], None] | None = None,
) -> CoSimResult:
    """Run the co-simulation on an open SUMO connection (a loop over :class:`CoSimEngine`).

    Args:
        conn: the open connection (:func:`bridge.sim.connection.open_sumo`).
        frame: the scenario's merge frame.
        merge: the merge game (:class:`qlk.games.merge.MergeGame`: ``.game``, ``.grid``,
            ``.config``).
        pairs: replay mode: the pairs to insert at their ``start_time``.
        factory: builds the controllers of each pair.
        settings: run settings.
        rng: the run's generator (the only randomness of the bridge).
        n_levels: number of level-posterior columns of ``steps.csv``.
        on_step: called with the engine after each control step, before SUMO's step
            (e.g. :func:`bridge.sim.gui.paint`; it must not change the simulation).

    Returns:
        The :class:`CoSimResult`.

    Raises:
        SumoError: SUMO failed during the run (nothing has been written).
        ValueError: a pair cannot be inserted (message names it), or live mode without
            ``end_time``.
    """
    if settings.mode == "live" and settings.end_time is None:
        raise ValueError("end_time: required in live mode")
    engine = CoSimEngine(
        conn, frame, merge, pairs=pairs, factory=factory, settings=settings, rng=rng,
        n_levels=n_levels,
    )  # fmt: skip
    n_steps = 0
    while True:
        t = conn.time()
        if settings.end_time is not None and t >= settings.end_time - 1e-9:
            break
        if engine.idle:
            break
        engine.step(t)
        if on_step is not None:
            on_step(engine)
        if engine.idle:
            break
        conn.step()
        n_steps += 1
    engine.release_all()
    return engine.result(n_steps)


def _control_pair(
    conn: SumoConnection,
    ap: _Active,
    frame: MergeFrame,
    cfg: Any,
    grid: GridMap,
    terminal: np.ndarray,
    present: set[str],
    positions: dict[str, tuple[float, float]],
    rows: list[tuple[Any, ...]],
    rng: np.random.Generator,
    settings: CoSimSettings,
    blank_levels: tuple[str, ...],
    t: float,
) -> str | None:
    """Observe, log, decide and act for one pair at time ``t``; return an end reason."""
    m, g = ap.merger, ap.target
    if m.vid not in present or g.vid not in present:
        return "left_network"
    x1, y1, v1, acc1, ang1, lane1 = _read(conn, m.vid)
    x2, y2, v2, acc2, ang2, lane2 = _read(conn, g.vid)
    r = settings.neighbour_radius
    neighbours = [
        vid for vid in sorted(positions)
        if vid != m.vid and vid != g.vid
        and min(math.hypot(positions[vid][0] - x1, positions[vid][1] - y1),
                math.hypot(positions[vid][0] - x2, positions[vid][1] - y2)) <= r
    ]  # fmt: skip
    nb = [_read(conn, vid) for vid in neighbours]
    sl = _frame_sl(frame, [(x1, y1), (x2, y2), *((n[0], n[1]) for n in nb)])
    (s1, lat1), (s2, lat2) = sl[0], sl[1]
    state, cells = grid.cells(s1, lat1, s2, v1, v2, prev=ap.prev)
    ap.prev = (s1, s2)
    merged = cells[1] == cfg.n_y1 - 1
    on_grid: Any = ""
    off_grid = ""
    if ap.expected is not None:
        off_grid = grid.check_transition(ap.expected, state)
        on_grid = int(not off_grid)
        ap.off_grid_steps += 1 - on_grid

    # metrics (merge frame; car 2 on the target-lane centre)
    gap_lon = max(abs(s1 - s2) - (g.length if s2 > s1 else m.length), 0.0)
    dlat = abs(lat2 - lat1)
    gap_lat = max(dlat - (m.width + g.width) / 2, 0.0)
    ap.min_gap = min(ap.min_gap, math.hypot(gap_lon, gap_lat))
    if gap_lat == 0.0:
        if s2 >= s1:
            ttc = time_to_collision(s2, v2, s1, v1, g.length)
        else:
            ttc = time_to_collision(s1, v1, s2, v2, m.length)
        ap.ttc_min = min(ap.ttc_min, ttc)
    if merged and ap.merge_step is None:
        ap.merge_step = ap.step
        ap.merge_order = "merger_first" if s1 > s2 else "target_first"
    ap.merged_for = ap.merged_for + 1 if merged else 0

    # collisions: pair cars against each other and against neighbours
    outlines = {
        m.vid: Outline(x1, y1, heading_from_sumo_angle(ang1), m.length, m.width),
        g.vid: Outline(x2, y2, heading_from_sumo_angle(ang2), g.length, g.width),
    }
    nb_rows = []
    veh = conn.vehicle
    for vid, (nx, ny, nv, na, nang, nlane), (ns, nlat) in zip(neighbours, nb, sl[2:]):
        outlines[vid] = Outline(
            nx, ny, heading_from_sumo_angle(nang), veh.getLength(vid), veh.getWidth(vid)
        )
        nb_rows.append((vid, nx, ny, ns, nlat, nv, na, nlane))
    hits = [p for p in colliding_pairs(outlines) if m.vid in p or g.vid in p]
    hit_ids = {vid for p in hits for vid in p}
    if hits:
        ap.collision = True
        ap.pair_collision = ap.pair_collision or tuple(sorted((m.vid, g.vid))) in hits
        ap.collided_with.update(hit_ids - {m.vid, g.vid})

    reason: str | None = None
    if terminal[state]:
        reason = "terminal"
    elif merged and ap.merged_for > settings.release_after:
        reason = "merged"
    elif ap.step >= ap.max_steps:
        reason = "max_steps"

    a1 = a2 = -1
    overrides: tuple[Any, ...] = ()
    levels = ap.control.levels
    act_levels: tuple[Any, Any] = ("", "")
    beliefs = ap.control.beliefs
    if reason is None and not ap.control.observe:
        maps = (beliefs[0].map_level, beliefs[1].map_level) if beliefs else (0, 0)
        obs = Observation(ap.step, state, (s1, lat1, s2, v1, v2), maps)
        a1 = ap.control.merger.choose(obs, rng)
        a2 = ap.control.target.choose(obs, rng)
        act_levels = (
            _acting_level(ap.control.merger, obs, levels[0]),
            _acting_level(ap.control.target, obs, levels[1]),
        )
        if beliefs:
            beliefs[0].update(state, a1)
            beliefs[1].update(state, a2)
        cmd = grid.command(state, a1, a2, x1=s1, x2=s2)
        applied = PairCommand(cmd.v1, cmd.v2, cmd.lat1, int(cells[1]) * cfg.dy1)
        if settings.safety:  # bridge.sim.safety: bound by the non-partner traffic
            near = [FrameCar(r[0], r[3], r[4], r[5], outlines[r[0]].length, outlines[r[0]].width)
                    for r in nb_rows]  # fmt: skip
            applied, overrides = bound_pair(
                conn, FrameCar(m.vid, s1, lat1, v1, m.length, m.width),
                FrameCar(g.vid, s2, lat2, v2, g.length, g.width), applied, near, dt=cfg.step,
                target_lat=cfg.lane_width, brake=-min(cfg.accelerations),
            )  # fmt: skip
        ap.commanded += 2
        ap.overridden += len({o.role for o in overrides})
        veh.setSpeed(m.vid, applied.speed1)
        veh.setSpeed(g.vid, applied.speed2)
        # lat grows towards the target lane: SUMO's left unless the target is on the right
        veh.changeSublane(m.vid, getattr(_zone(frame), "side", 1) * (applied.lat1 - lat1))
        ap.expected = cmd.next_state

    post1 = tuple(float(p) for p in beliefs[0].probs) if beliefs else blank_levels
    post2 = tuple(float(p) for p in beliefs[1].probs) if beliefs else blank_levels
    rid, pid = settings.run_id, ap.pid
    rows.append((rid, pid, t, m.vid, "merger", 1, x1, y1, s1, lat1, v1, acc1, lane1, state, a1,
                 act_levels[0], int(m.vid in hit_ids), on_grid, off_grid,
                 *log_fields(overrides, "merger"), *post1))  # fmt: skip
    rows.append((rid, pid, t, g.vid, "target", 1, x2, y2, s2, lat2, v2, acc2, lane2, state, a2,
                 act_levels[1], int(g.vid in hit_ids), on_grid, off_grid,
                 *log_fields(overrides, "target"), *post2))  # fmt: skip
    for vid, nx, ny, ns, nlat, nv, na, nlane in nb_rows:
        rows.append((rid, pid, t, vid, "background-neighbour", 0, nx, ny, ns, nlat, nv, na,
                     nlane, "", "", "", int(vid in hit_ids), "", "", "", "", "",
                     *blank_levels))  # fmt: skip
    ap.step += 1
    return reason


def _zone(frame: Any) -> Any:
    """The merge zone behind a frame (a :class:`~bridge.sim.frame.FastFrame` keeps it)."""
    return getattr(frame, "zone", None) or frame


def _acting_level(controller: Controller, obs: Observation, assigned: int | None) -> Any:
    """The level a controller acts at this step (``""`` if it has none)."""
    fn = getattr(controller, "acting_level", None)
    if fn is not None:
        return int(fn(obs))
    return "" if assigned is None else assigned


def _summary(ap: _Active, settings: CoSimSettings, reason: str) -> dict[str, Any]:
    beliefs = ap.control.beliefs
    maps: tuple[Any, Any] = (
        (beliefs[0].map_level, beliefs[1].map_level) if beliefs else ("", "")
    )
    assigned = ap.control.levels
    if ap.control.level_source == "online":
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
    }

