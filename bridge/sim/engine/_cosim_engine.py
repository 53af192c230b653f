"""The co-simulation step loop: learned drivers take over merge pairs in SUMO traffic.

At every step (``STEP = 0.5 s``), for each controlled pair (sorted by interaction id, so
the run's generator is drawn in a fixed order), :func:`._control_step.control_pair`:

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
   centre of its next lateral cell (sublane model); the target car's lateral position stays
   SUMO's; with
   ``settings.safety`` the commands first pass the safety layer (:mod:`.safety`), which
   bounds them by the traffic other than the partner and reports its overrides; a lateral
   command whose speed the layer changed is then judged again on the lane that speed
   reaches (:func:`._sublane.reachable_command`), and a merger moving onto the target
   lane in the step that passes the end of its ending lane is put on the target lane by
   ``moveTo`` (:func:`._sublane.lane_end_crossing`; SUMO would halt it at the end);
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

from collections import deque
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from bridge.mapping import GridMap
from bridge.sim.engine._clearance import clear_around
from bridge.sim.engine._control_step import Committed, StepContext, step_pair
from bridge.sim.engine._fast_frame import fast_frame
from bridge.sim.engine._merge_pairs import (
    MergeFrame,
    PairSpec,
    find_live_pairs,
    grid_box,
    insert_car,
    lane_end_s,
    live_pairs_by_lane,
)
from bridge.sim.engine._pair_observation import observe_pair, target_settled, touching
from bridge.sim.engine._pair_outcome import ActivePair, summary
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.engine._takeover import (
    Car,
    end_lateral_request,
    release_car,
    restore_control,
    save_control,
    take_control,
)
from bridge.sim.runinfo import ControllerFactory, CoSimResult, CoSimSettings
from bridge.sim.safety import Assist, SightAssist
from qlk.games.merge import MergeGame

__all__ = ["CoSimEngine", "run_cosim"]

class CoSimEngine:
    """The co-simulation as a stateful engine: one :meth:`step` per SUMO step.

    :func:`run_cosim` is a loop over it (``step`` then ``conn.step()``);
    :class:`bridge.sim.engine.LearnedDrivers` calls it from a step listener of a
    simulation the user owns. Each :meth:`step` does, at the current SUMO time ``t``
    (before SUMO's next step): insert the replay pairs due at ``t``, take over the live
    pairs that formed (live mode), and observe, log, decide and act for every controlled
    pair (module doc), releasing the pairs whose interaction ended.

    Args:
        conn: the open connection (:func:`bridge.sim.engine.open_sumo` or
            :func:`bridge.sim.engine.attach`).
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
        pid_prefix: prefix of live interaction ids (several merges in one run).

    Raises:
        ValueError: SUMO's step length differs from the game's, or ids are not unique.
    """

    def __init__(
        self,
        conn: SumoConnection,
        frame: MergeFrame,
        merge: MergeGame,
        *,
        pairs: Sequence[PairSpec] = (),
        factory: ControllerFactory,
        settings: CoSimSettings,
        rng: np.random.Generator,
        n_levels: int = 0,
        restore: bool = False,
        exclude: Callable[[str], bool] | None = None,
        pid_prefix: str = "",
    ) -> None:
        cfg = merge.config
        self.pid_prefix = pid_prefix
        self.conn, self.merge, self.cfg = conn, merge, cfg
        self.factory, self.settings, self.rng = factory, settings, rng
        self.n_levels = n_levels
        self.restore, self.exclude = restore, exclude
        self.frame = frame = fast_frame(frame)
        zone = getattr(frame, "zone", None) or frame
        # the game's lateral unit is this merge's lane spacing (bridge.mapping)
        self.grid = GridMap(merge.grid, getattr(zone, "lane_offset", None))
        self.box = grid_box(frame, cfg, self.grid.target_lat)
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
        self.active: dict[str, ActivePair] = {}
        self.arriving: dict[str, ActivePair] = {}  # inserted one step ahead (exact placement)
        self.rows: list[tuple[Any, ...]] = []
        self.summaries: list[dict[str, Any]] = []
        self.taken: set[str] = set()
        self.gone: set[str] = set()  # removed this step: SUMO drops them at the next step
        self.saved: dict[str, tuple[Any, ...]] = {}  # restore: control state at take-over
        self.n_live = 0
        self.blank_levels = ("",) * n_levels
        self.sumo_version = conn.version()
        self.sight = SightAssist()
        self.context = StepContext(conn, frame, cfg, self.grid, merge.game.terminal, settings,
                                   self.blank_levels)  # fmt: skip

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
        if self.sight.saved:
            self.sight.release(self.conn, set(self.conn.vehicle.getIDList()) - self.gone)
        self.insert_due(t)
        present, positions = self._take_live(t)
        if self.active:
            self._control(t, present, positions)
        self.gone.clear()

    def observe(self, pid: str) -> tuple[int, tuple[float, float, float, float, float]] | None:
        """Grid state and ``(s1, lat1, s2, v1, v2)`` of a controlled pair now.

        The control step's own observation (:func:`~._pair_observation.observe_pair`);
        ``None``: a car has left.
        """
        ap = self.active[pid]
        present = set(self.conn.vehicle.getIDList()) - self.gone
        if ap.merger.vid not in present or ap.target.vid not in present:
            return None
        obs = observe_pair(self.conn, self.frame, self.grid, ap.vids, ap.prev)
        return int(obs.state), obs.continuous

    def insert_due(self, t: float) -> None:
        """Insert the replay pairs due at ``t + dt`` and take them over (part of :meth:`step`).

        A pair is inserted one step before its start time, placed by ``moveToXY`` so that it
        stands at exactly its recorded position (lateral offset included) when it is first
        observed, at its start time (:func:`~._merge_pairs.insert_car`). A pair due at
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
            m = Car(f"{spec.interaction_id}.merger", cfg.car_length, cfg.car_width)
            g = Car(f"{spec.interaction_id}.target", cfg.car_length, cfg.car_width)
            for car, state in ((m, spec.merger), (g, spec.target)):
                insert_car(conn, car.vid, state, type_id=str(self.insert_type), exact=ahead)
                conn.vehicle.setLength(car.vid, car.length)
                conn.vehicle.setWidth(car.vid, car.width)
                take_control(conn, car)
                self.taken.add(car.vid)
            ap = ActivePair(
                spec.interaction_id, m, g, self.factory(spec.interaction_id, spec), spec,
                max(spec.start_time, t), spec.max_steps, self.dt, prev=spec.prev_s,
            )  # fmt: skip
            if ahead:
                self.arriving[spec.interaction_id] = ap
            else:
                active[spec.interaction_id] = ap
                ap.cleared = self._clear(ap)

    def _clear(self, ap: ActivePair) -> tuple[str, ...]:
        """Remove the background cars too close to a pair at its start (``replay_clearance``)."""
        assert ap.spec is not None
        pairs = (*self.active.values(), *self.arriving.values())
        controlled = {ap.merger.vid, ap.target.vid}.union(
            *({a.merger.vid, a.target.vid} for a in pairs)
        )  # released pair cars are background again
        cleared = clear_around(
            self.conn, self.frame, ((ap.merger, ap.spec.merger), (ap.target, ap.spec.target)),
            controlled, self.settings.replay_clearance,
        )  # fmt: skip
        self.gone.update(cleared)
        return cleared

    def _take_live(
        self, t: float
    ) -> tuple[set[str] | None, dict[str, tuple[float, float]] | None]:
        """Live mode: take over the pairs that formed; return what it read of the network."""
        conn, settings = self.conn, self.settings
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
                cand_pos, self.frame, exclude=blocked, lane_width=self.grid.target_lat,
                merger_range=self.m_range, target_range=self.t_range,
                max_gap=settings.live_max_gap, box=self.box,
            )  # fmt: skip
        if found:  # a car already touching another car is not taken over (yet)
            if positions is None:
                present = set(conn.vehicle.getIDList())
                positions = {vid: conn.vehicle.getPosition(vid) for vid in sorted(present)}
            found = [pair for pair in found if not touching(conn, pair, positions)]
        if found:  # a target car off its lane's centre is not where the game puts it (yet)
            assert positions is not None
            found = [p for p in found if target_settled(conn, self.frame, p[1], positions)]
        for mid, tid in found[: settings.live_max_pairs - self.n_live]:
            pid = f"{self.pid_prefix}live{self.n_live:05d}"
            self.n_live += 1
            m = Car(mid, conn.vehicle.getLength(mid), conn.vehicle.getWidth(mid))
            g = Car(tid, conn.vehicle.getLength(tid), conn.vehicle.getWidth(tid))
            control = self.factory(pid, None)
            for car in (m, g):
                if control.observe:  # the sumo baseline: SUMO keeps driving the pair
                    self.taken.add(car.vid)
                    continue
                if self.restore or settings.safety:  # the layer gives SUMO's lateral speeds back
                    self.saved[car.vid] = save_control(conn, car)
                take_control(conn, car)
                self.taken.add(car.vid)
            self.active[pid] = ActivePair(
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
        assists: list[Assist] = []
        # this step's commands so far, for the layer (bridge.sim.safety, other pairs' cars)
        committed: Committed | None = {} if self.settings.safety else None
        for pid in sorted(active):  # oldest first: mostly the pair further along the road
            ap = active[pid]
            out = step_pair(self.context, ap, present, positions, self.rng, t, committed)
            self.rows.extend(out.rows)
            assists.extend(out.assists)
            if committed is not None and out.committed is not None:
                committed.update(out.committed)
            if out.reason is not None:
                self._release_pair(ap, present)
                self.summaries.append(summary(ap, self.settings, out.reason))
                del active[pid]
        if assists:
            self.sight.apply(conn, assists)

    def _release_pair(self, ap: ActivePair, present: set[str]) -> None:
        if ap.control.observe:  # never taken over
            return
        for car in (ap.merger, ap.target):
            saved = self.saved.pop(car.vid, None)
            if saved is None:
                release_car(self.conn, car, present)
            elif car.vid in present:
                restore_control(self.conn, car, saved)
        end_lateral_request(self.conn, ap.merger, present)  # the only car moved sideways

    def release_all(self) -> None:
        """Give every controlled pair back to SUMO (end reason ``end_of_run``)."""
        present = set(self.conn.vehicle.getIDList())
        self.sight.release(self.conn, present)
        for pid in sorted(self.active):
            ap = self.active.pop(pid)
            self._release_pair(ap, present)
            self.summaries.append(summary(ap, self.settings, "end_of_run"))

    def result(self, n_steps: int) -> CoSimResult:
        """What the run produced so far; pairs still controlled count as ``end_of_run``."""
        summaries = self.summaries + [
            summary(self.active[pid], self.settings, "end_of_run") for pid in sorted(self.active)
        ]
        summaries.sort(key=lambda d: (d["start_time"], d["interaction_id"]))
        return CoSimResult(list(self.rows), summaries, self.n_levels, n_steps, self.sumo_version)


def run_cosim(
    conn: SumoConnection,
    frame: MergeFrame | Sequence[MergeFrame],
    merge: MergeGame,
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
        conn: the open connection (:func:`bridge.sim.engine.open_sumo`).
        frame: the scenario's merge frame, or (live mode) several: pairs are then taken
            over at every one of them in the same run, one engine per merge stepped in
            the given order; interaction ids are prefixed ``m<k>-`` (``k`` the merge's
            index) and no car is taken over at two merges.
        merge: the merge game (:class:`qlk.games.merge.MergeGame`: ``.game``, ``.grid``,
            ``.config``).
        pairs: replay mode: the pairs to insert at their ``start_time``.
        factory: builds the controllers of each pair.
        settings: run settings.
        rng: the run's generator (the only randomness of the bridge).
        n_levels: number of level-posterior columns of ``steps.csv``.
        on_step: called with each engine after each control step, before SUMO's step
            (e.g. :func:`bridge.sim.engine.paint`; it must not change the simulation).

    Returns:
        The :class:`CoSimResult`.

    Raises:
        SumoError: SUMO failed during the run (nothing has been written).
        ValueError: a pair cannot be inserted (message names it), live mode without
            ``end_time``, or several merges in replay mode.
    """
    if settings.mode == "live" and settings.end_time is None:
        raise ValueError("end_time: required in live mode")
    frames: list[Any] = list(frame) if isinstance(frame, list | tuple) else [frame]
    if not frames:
        raise ValueError("frame: expected at least one merge frame")
    if len(frames) > 1 and settings.mode != "live":
        raise ValueError("merge: several merges at once need live mode")
    engines: list[CoSimEngine] = []

    def taken_elsewhere(me: int) -> Callable[[str], bool]:
        return lambda vid: any(vid in e.taken for k, e in enumerate(engines) if k != me)

    for k, fr in enumerate(frames):
        engines.append(CoSimEngine(
            conn, fr, merge, pairs=pairs, factory=factory, settings=settings, rng=rng,
            n_levels=n_levels, exclude=taken_elsewhere(k) if len(frames) > 1 else None,
            pid_prefix=f"m{k}-" if len(frames) > 1 else "",
        ))  # fmt: skip
    n_steps = 0
    while True:
        t = conn.time()
        if settings.end_time is not None and t >= settings.end_time - 1e-9:
            break
        if all(e.idle for e in engines):
            break
        for engine in engines:
            engine.step(t)
            if on_step is not None:
                on_step(engine)
        if all(e.idle for e in engines):
            break
        conn.step()
        n_steps += 1
    for engine in engines:
        engine.release_all()
    if len(engines) == 1:
        return engines[0].result(n_steps)
    parts = [e.result(n_steps) for e in engines]
    summaries = sorted((d for p in parts for d in p.interactions),
                       key=lambda d: (d["start_time"], d["interaction_id"]))  # fmt: skip
    return CoSimResult([r for p in parts for r in p.step_rows], summaries, n_levels, n_steps,
                       parts[0].sumo_version)  # fmt: skip
