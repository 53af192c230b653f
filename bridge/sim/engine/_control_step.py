"""One controlled pair for one step: observe, check, decide, command, log.

The per-pair half of the co-simulation (:mod:`._cosim_engine` owns the loop over SUMO
steps, insertion, live take-over and release). :func:`control_pair` does steps 1-5 of
:mod:`._cosim_engine`'s docstring for one pair; :mod:`._takeover` puts a
car under external control and gives it back to SUMO.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bridge.mapping import GridMap, heading_from_sumo_angle
from bridge.sim.drivers._controllers import Controller, Observation
from bridge.sim.engine._merge_pairs import MergeFrame, PairSpec, target_on_centre
from bridge.sim.engine._outlines import Outline, colliding_pairs, time_to_collision
from bridge.sim.engine._sublane import (
    ending_lane,
    frame_sl,
    lane_centre_lat,
    lane_drift,
    lane_end_crossing,
    lane_hold,
    moving_request,
    reachable_command,
    sumo_lateral_move,
    zone_of,
)
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.engine._takeover import Car
from bridge.sim.runinfo import CoSimSettings, PairControl
from bridge.sim.safety import (
    Assist,
    FrameCar,
    PairCommand,
    SumoNumbers,
    band,
    blind_assists,
    bound_pair,
    log_fields,
    swept,
)

__all__ = [
    "ActivePair",
    "control_pair",
    "frame_cars",
    "frame_sl",
    "read_car",
    "summary",
    "touching",
]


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


def read_car(conn: SumoConnection, vid: str) -> tuple[float, float, float, float, float, str]:
    """``(x, y, speed, acceleration, angle, lane)`` of a car (front bumper, SUMO units)."""
    v = conn.vehicle
    x, y = v.getPosition(vid)
    return (x, y, v.getSpeed(vid), v.getAcceleration(vid), v.getAngle(vid), v.getLaneID(vid))


def touching(
    conn: SumoConnection, vids: tuple[str, ...], positions: dict[str, tuple[float, float]]
) -> bool:
    """Whether a car of ``vids`` overlaps another car now (the collision flags' outlines).

    ``positions``: ``(x, y)`` of every car present. A pair whose car already touches
    another car (SUMO's drivers turn slow lane changers by up to 90 degrees) is not taken
    over: the contact is not the learned drivers' (DEVELOPERS.md).
    """
    veh = conn.vehicle
    reach = 20.0  # [m] two cars' lengths: nothing farther can touch
    near = [
        vid for vid in sorted(positions)
        if any(math.dist(positions[vid], positions[c]) <= reach for c in vids)
    ]  # fmt: skip
    outlines = {vid: sumo_outline(conn, vid, *positions[vid], veh.getAngle(vid)) for vid in near}
    return any(a in vids or b in vids for a, b in colliding_pairs(outlines))


def target_settled(
    conn: SumoConnection,
    frame: MergeFrame,
    vid: str,
    positions: dict[str, tuple[float, float]],
) -> bool:
    """Whether target-lane car ``vid`` is upright on its lane's centre (:func:`target_on_centre`).

    Its footprint is its SUMO outline (SUMO's angle) in the merge frame, its lane's centre
    where SUMO's lateral lane position says (the game's ``lane_width`` is the centre only
    where the road's lanes are that far apart: at the shipped road's westbound merge they
    are 2.8 m apart); ``positions``: ``(x, y)`` of the cars present.
    """
    x, y = positions[vid]
    veh = conn.vehicle
    outline = sumo_outline(conn, vid, x, y, veh.getAngle(vid))
    ((s, lat),) = frame_sl(frame, [(x, y)])
    (car,) = frame_cars(frame, [(vid, s, lat, 0.0)], {vid: outline})
    centre = lane_centre_lat(conn, frame, vid, lat)
    return target_on_centre(car.lo, car.hi, outline.width, centre)


def sumo_outline(conn: SumoConnection, vid: str, x: float, y: float, angle: float) -> Outline:
    """The outline of SUMO car ``vid`` at front bumper ``(x, y)`` and SUMO ``angle`` [deg]."""
    veh = conn.vehicle
    return Outline(x, y, heading_from_sumo_angle(angle), veh.getLength(vid), veh.getWidth(vid))


def control_pair(
    conn: SumoConnection,
    ap: ActivePair,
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
    assists: list[Assist] | None = None,
    committed: dict[str, tuple[tuple[float, ...], float]] | None = None,
) -> str | None:
    """Observe, log, decide and act for one pair at time ``t``; return an end reason.

    ``committed`` holds the commands of the cars of the pairs stepped before this one in
    the same step (vehicle id -> ``(lateral moves [m] in frame lat, speed [m/s])``; no
    moves: SUMO's); the safety layer sees those cars over their moves at their commanded
    speed (:func:`_as_seen`), and this pair's commands are added: the merger's commanded
    move and its lane's drift, the target car's speed.

    With the safety layer on, ``assists`` collects the SUMO drivers blind to a car of the
    pair (:func:`bridge.sim.safety.blind_assists`); the caller commands them once every
    pair has been stepped. Their ``steps.csv`` rows carry ``safety_override`` =
    ``sight:<pair car>`` and the speed taken off in ``safety_speed_cut``.
    """
    m, g = ap.merger, ap.target
    if m.vid not in present or g.vid not in present:
        return "left_network"
    x1, y1, v1, acc1, ang1, lane1 = read_car(conn, m.vid)
    x2, y2, v2, acc2, ang2, lane2 = read_car(conn, g.vid)
    r = settings.neighbour_radius
    neighbours = [
        vid for vid in sorted(positions)
        if vid != m.vid and vid != g.vid
        and min(math.hypot(positions[vid][0] - x1, positions[vid][1] - y1),
                math.hypot(positions[vid][0] - x2, positions[vid][1] - y2)) <= r
    ]  # fmt: skip
    nb = [read_car(conn, vid) for vid in neighbours]
    sl = frame_sl(frame, [(x1, y1), (x2, y2), *((n[0], n[1]) for n in nb)])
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
        outlines[vid] = sumo_outline(conn, vid, nx, ny, nang)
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
    sighted: dict[str, Assist] = {}
    levels = ap.control.levels
    act_levels: tuple[Any, Any] = ("", "")
    beliefs = ap.control.beliefs
    if reason is None and not ap.control.observe:
        obs = Observation.from_beliefs(ap.step, state, (s1, lat1, s2, v1, v2), beliefs)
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
        # the chosen cell, or the nearest lat SUMO can put the merger at (its lane spacing);
        # only a command beyond its lat can take it off its lane, and one that keeps its
        # cell never does (lanes.reachable_lat)
        keep = int(cells[1]) * cfg.dy1  # the centre of the merger's lateral cell
        cross = cmd.lat1 > keep + 1e-9  # the game moves it a cell toward the target lane
        lat_cmd, edge, jump = reachable_command(conn, frame, m.vid, lane1, lat1,
                                                s1 + cmd.v1 * cfg.step, cmd.lat1, cross=cross)
        applied = PairCommand(cmd.v1, cmd.v2, lat_cmd, keep)
        side = getattr(zone_of(frame), "side", 1)  # +lat is SUMO's left unless -1
        ending = ending_lane(conn, frame, lane1)
        if settings.safety:  # bridge.sim.safety: bound by the non-partner traffic
            applied = replace(applied, lat1_hold=lane_hold(conn, frame, m.vid, lane1, lat1))
            cars = [(m.vid, s1, lat1, v1), (g.vid, s2, lat2, v2),
                    *((r[0], r[3], r[4], r[5]) for r in nb_rows)]  # fmt: skip
            fc = frame_cars(frame, cars, outlines)
            fc[2:] = [_as_seen(c, side * veh.getLateralSpeed(c.vid) * cfg.step, committed)
                      for c in fc[2:]]  # fmt: skip
            numbers = SumoNumbers(conn, -min(cfg.accelerations), cfg.step)
            applied, overrides = bound_pair(
                conn, fc[0], fc[1], applied, fc[2:], dt=cfg.step,
                target_lat=cfg.lane_width, brake=-min(cfg.accelerations),
                drift=lambda s_next: lane_drift(frame, ending or lane1, s1, s_next),
                numbers=numbers, exited=grid.exited(cmd.next_state),
            )  # fmt: skip
            if applied.speed1 != cmd.v1 and applied.lat1 > lat1:  # the lane at the new speed
                lat_b, edge_b, jump_b = reachable_command(
                    conn, frame, m.vid, lane1, lat1, s1 + applied.speed1 * cfg.step,
                    applied.lat1, cross=applied.lat1 > keep + 1e-9)  # fmt: skip
                if lat_b <= applied.lat1:  # only ever back toward the merger's own lane
                    applied, edge, jump = replace(applied, lat1=lat_b), edge_b, jump_b
            if assists is not None:  # bridge.sim.safety: SUMO drivers who lost a pair car
                bands = [(fc[0], *band(fc[0], applied.lat1)), (fc[1], *band(fc[1], fc[1].lat))]
                mine = blind_assists(conn, numbers, bands, fc[2:])
                assists.extend(mine)
                sighted = {a.vid: a for a in mine}
        ap.commanded += 2
        ap.overridden += len({o.role for o in overrides})
        veh.setSpeed(m.vid, applied.speed1)
        veh.setSpeed(g.vid, applied.speed2)
        if committed is not None:  # what the pairs stepped after this one see of it
            # the merger goes to its commanded offset, or its lane carries it (the drift)
            carried = lane_drift(frame, ending or lane1, s1, s1 + applied.speed1 * cfg.step)
            committed[m.vid] = ((applied.lat1 - lat1, carried), applied.speed1)
            committed[g.vid] = ((), applied.speed2)
        # lat grows towards the target lane: SUMO's left unless the target is on the right.
        # The target car's lateral position is SUMO's (holding it on its lane centre by
        # changeSublane turned it and raised the background collisions, DEVELOPERS.md)
        onto = None  # with the layer: a move onto the target lane SUMO would halt at the lane end
        if settings.safety and cross and applied.lat1 >= (cfg.n_y1 - 1) * cfg.dy1 - 1e-9:
            onto = lane_end_crossing(conn, frame, m.vid, lane1, applied.speed1 * cfg.step)
        if onto is not None:
            veh.moveTo(m.vid, *onto)
            move = 0.0
        elif cross and applied.lat1 > keep + 1e-9:  # moving over: SUMO adds its lane's drift
            s_next = s1 + applied.speed1 * cfg.step
            drift = lane_drift(frame, ending or lane1, s1, s_next)
            move = moving_request(applied.lat1, lat1, edge, jump, drift)
        else:
            move = sumo_lateral_move(applied.lat1, lat1, edge, jump)
        veh.changeSublane(m.vid, side * move)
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
        a = sighted.get(vid)
        sight = (f"sight:{a.leader}", a.cut, "") if a else ("", "", "")
        rows.append((rid, pid, t, vid, "background-neighbour", 0, nx, ny, ns, nlat, nv, na,
                     nlane, "", "", "", int(vid in hit_ids), "", "", *sight,
                     *blank_levels))  # fmt: skip
    ap.step += 1
    return reason


def _as_seen(
    car: FrameCar,
    lateral: float,
    committed: dict[str, tuple[tuple[float, ...], float]] | None,
) -> FrameCar:
    """A neighbour as the layer sees it in this step: swept over its lateral move.

    The move is ``lateral`` [m] (SUMO's lateral speed over the step), or, for a car of a
    pair stepped earlier in this step, every move it was given (its footprint swept over
    all of them), with its commanded speed (:attr:`FrameCar.commanded`). Traced (LF, seed
    15, DEVELOPERS.md): a standing merger stepped into the target lane in front of another
    pair's target car, which the same step accelerated from 3 to 9 m/s into it; each pair's
    layer had judged the other car where it was.
    """
    if committed is None or car.vid not in committed:
        return swept(car, lateral)
    moves, speed = committed[car.vid]
    moves = moves or (lateral,)
    out = swept(swept(car, min(*moves, 0.0)), max(*moves, 0.0))
    return replace(out, commanded=max(speed, 0.0))


def frame_cars(
    frame: MergeFrame,
    cars: list[tuple[str, float, float, float]],
    outlines: dict[str, Outline],
) -> list[FrameCar]:
    """:class:`FrameCar` of ``(vid, s, lat, speed)`` with their outline's footprint.

    The outline's four corners are projected into the merge frame (one call for all cars).
    """
    corners = [outlines[vid].corners() for vid, *_ in cars]
    pts = [(float(x), float(y)) for c in corners for x, y in c]
    sl = np.array(frame_sl(frame, pts), dtype=np.float64).reshape(len(cars), 4, 2)
    out = []
    for (vid, s, lat, v), c in zip(cars, sl, strict=True):
        o = outlines[vid]
        out.append(FrameCar(vid, s, lat, v, o.length, o.width,
                            front=max(float(c[:, 0].max()), s), rear=float(c[:, 0].min()),
                            lo=float(c[:, 1].min()), hi=float(c[:, 1].max())))  # fmt: skip
    return out


def _acting_level(controller: Controller, obs: Observation, assigned: int | None) -> Any:
    """The level a controller acts at this step (``""`` if it has none)."""
    fn = getattr(controller, "acting_level", None)
    if fn is not None:
        return int(fn(obs))
    return "" if assigned is None else assigned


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
    }
