"""One controlled pair for one step: observe, decide, bound, apply, log.

The per-pair half of the co-simulation (:mod:`._cosim_engine` owns the loop over SUMO
steps, insertion, live take-over and release). :func:`step_pair` runs the pipeline for one
pair, each stage a function that returns a value:

1. :func:`~._pair_observation.observe_pair`: both cars and their neighbours, in the merge
   frame and on the grid; :func:`~._pair_outcome.assess` judges the observation (the
   game's transition, gaps, collisions, the end of control);
2. :func:`decide`: each car's controller chooses its action and the observer's level
   posteriors take it in (paper eq. 5);
3. :func:`plan`: the game's transition as commands (:meth:`bridge.mapping.GridMap.command`),
   the merger's lateral target where SUMO can put it (:func:`~._sublane.reachable_command`);
4. :func:`bound`: with ``settings.safety``, the safety layer bounds the commands by the
   traffic other than the partner (:func:`bridge.sim.safety.bound_pair`) and names the
   SUMO drivers blind to a pair car (:func:`bridge.sim.safety.blind_assists`);
5. :func:`apply`: the commands go to SUMO (``setSpeed``; ``changeSublane`` or, onto the
   target lane past the end of the ending lane, ``moveTo``);
6. :func:`log_rows`: the ``steps.csv`` rows of the pair cars and their neighbours.

:mod:`._takeover` puts a car under external control and gives it back to SUMO.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from bridge.mapping import Command, GridMap
from bridge.sim.drivers._controllers import Controller, Observation
from bridge.sim.engine._merge_pairs import MergeFrame
from bridge.sim.engine._outlines import Outline
from bridge.sim.engine._pair_observation import (
    CarReading,
    PairObservation,
    frame_cars,
    observe_pair,
)
from bridge.sim.engine._pair_outcome import ActivePair, Assessment, assess, pair_outlines
from bridge.sim.engine._sublane import (
    ending_lane,
    lane_carry,
    lane_drift,
    lane_end_crossing,
    lane_hold,
    moving_request,
    reachable_command,
    sumo_lateral_move,
    zone_of,
)
from bridge.sim.engine._sumo_connection import SumoConnection
from bridge.sim.runinfo import CoSimSettings
from bridge.sim.safety import (
    Assist,
    FrameCar,
    Override,
    PairCommand,
    SumoNumbers,
    band,
    blind_assists,
    bound_pair,
    log_fields,
    swept,
)
from qlk.games.merge import MergeConfig

__all__ = [
    "Bounded",
    "Committed",
    "Decision",
    "Plan",
    "StepContext",
    "StepOutcome",
    "apply",
    "bound",
    "decide",
    "log_rows",
    "plan",
    "step_pair",
]

Committed = dict[str, tuple[tuple[float, ...], float]]
"""This step's commands of the cars of the pairs stepped so far: vehicle id ->
``(lateral moves [m] in frame lat, speed [m/s])`` (no moves: SUMO's)."""

_EPS = 1e-9


@dataclass(frozen=True)
class StepContext:
    """What every pair's step shares: the frame, the game and the run's settings."""

    conn: SumoConnection
    frame: MergeFrame
    cfg: MergeConfig
    grid: GridMap
    terminal: np.ndarray
    """Whether each grid state is terminal in the game."""
    settings: CoSimSettings
    blank_levels: tuple[str, ...]
    """The empty level-posterior columns of a row without beliefs."""


@dataclass(frozen=True)
class Decision:
    """The actions of a pair's cars at one step and the levels they acted at."""

    a1: int = -1
    a2: int = -1
    levels: tuple[Any, Any] = ("", "")
    """The level each car acts at (``""``: it has none)."""


@dataclass(frozen=True)
class Plan:
    """The game's transition as the pair's commands, before the safety layer."""

    cmd: Command
    command: PairCommand
    """Speeds and the merger's reachable lateral target."""
    edge: float
    """The merger's lane edge the lateral target is judged at (:mod:`._sublane`)."""
    jump: float
    """SUMO's lane-spacing error at that edge."""
    cross: bool
    """The game moves the merger a cell toward the target lane."""
    ending: str | None
    """The ending lane the merger is on (``None``: it is not on one)."""
    side: int
    """``+1`` if ``+lat`` is SUMO's left, ``-1`` if the target lane is on the right."""


@dataclass(frozen=True)
class Bounded:
    """The commands to apply, with what the safety layer changed and whom it assists."""

    command: PairCommand
    edge: float
    jump: float
    overrides: tuple[Override, ...] = ()
    assists: tuple[Assist, ...] = ()


@dataclass(frozen=True)
class StepOutcome:
    """What one pair's step produced (:func:`step_pair`)."""

    reason: str | None
    """Why the interaction ended (``None``: it goes on)."""
    rows: list[tuple[Any, ...]]
    """The step's ``steps.csv`` rows."""
    assists: tuple[Assist, ...] = ()
    """The SUMO drivers blind to a pair car (commanded once every pair has been stepped)."""
    committed: Committed | None = None
    """The pair cars' commands, for the pairs stepped after this one."""


def decide(ap: ActivePair, obs: PairObservation, rng: np.random.Generator) -> Decision:
    """Each car's action from its controller; the observer's beliefs take them in."""
    beliefs = ap.control.beliefs
    seen = Observation.from_beliefs(ap.step, obs.state, obs.continuous, beliefs)
    a1 = ap.control.merger.choose(seen, rng)
    a2 = ap.control.target.choose(seen, rng)
    levels = ap.control.levels
    acting = (
        _acting_level(ap.control.merger, seen, levels[0]),
        _acting_level(ap.control.target, seen, levels[1]),
    )
    if beliefs:
        beliefs[0].update(obs.state, a1)
        beliefs[1].update(obs.state, a2)
    return Decision(a1, a2, acting)


def plan(ctx: StepContext, obs: PairObservation, decision: Decision) -> Plan:
    """The game's transition under the decision as commands SUMO can carry out.

    The merger's lateral target is the chosen cell, or the nearest ``lat`` SUMO can put it
    at (its lane spacing); only a command beyond its ``lat`` can take it off its lane, and
    one that keeps its cell never does (:func:`~._sublane.reachable_lat`).
    """
    conn, frame, cfg, m = ctx.conn, ctx.frame, ctx.cfg, obs.merger
    cmd = ctx.grid.command(obs.state, decision.a1, decision.a2, x1=m.s, x2=obs.target.s)
    keep = int(obs.cells[1]) * ctx.grid.dy1  # the centre of the merger's lateral cell
    cross = cmd.lat1 > keep + _EPS  # the game moves it a cell toward the target lane
    lat_cmd, edge, jump = reachable_command(conn, frame, m.vid, m.lane, m.lat,
                                            m.s + cmd.v1 * cfg.step, cmd.lat1, cross=cross)
    side = getattr(zone_of(frame), "side", 1)  # +lat is SUMO's left unless -1
    ending = ending_lane(conn, frame, m.lane)
    return Plan(cmd, PairCommand(cmd.v1, cmd.v2, lat_cmd, keep), edge, jump, cross, ending,
                side)  # fmt: skip


def bound(
    ctx: StepContext,
    obs: PairObservation,
    planned: Plan,
    outlines: dict[str, Outline],
    committed: Committed | None,
    *,
    assist: bool,
) -> Bounded:
    """The planned commands bounded by the safety layer (unchanged without it).

    The layer sees the neighbours over their lateral moves in this step, the cars of pairs
    stepped earlier in it over every move they were given (:func:`_as_seen`). A lateral
    command whose speed the layer changed is then judged again on the lane that speed
    reaches (:func:`~._sublane.reachable_command`). With ``assist``, the SUMO drivers blind
    to a pair car are named (:func:`bridge.sim.safety.blind_assists`).
    """
    if not ctx.settings.safety:
        return Bounded(planned.command, planned.edge, planned.jump)
    conn, frame, cfg, m, g = ctx.conn, ctx.frame, ctx.cfg, obs.merger, obs.target
    applied = replace(planned.command, lat1_hold=lane_hold(conn, frame, m.vid, m.lane, m.lat))
    cars = [(c.vid, c.s, c.lat, c.speed) for c in (m, g, *obs.neighbours)]
    fc = frame_cars(frame, cars, outlines)
    fc[2:] = [_as_seen(c, planned.side * conn.vehicle.getLateralSpeed(c.vid) * cfg.step,
                       committed, carried=_carried(frame, n))
              for c, n in zip(fc[2:], obs.neighbours, strict=True)]  # fmt: skip
    brake = -min(cfg.accelerations)
    numbers = SumoNumbers(conn, brake, cfg.step)
    lane = planned.ending or m.lane
    applied, overrides = bound_pair(
        conn, fc[0], fc[1], applied, fc[2:], dt=cfg.step, target_lat=ctx.grid.target_lat,
        brake=brake, drift=lambda s_next: lane_carry(frame, lane, m.s, m.lat, s_next),
        numbers=numbers, exited=ctx.grid.exited(planned.cmd.next_state),
    )  # fmt: skip
    edge, jump = planned.edge, planned.jump
    if applied.speed1 != planned.cmd.v1 and applied.lat1 > m.lat:  # the lane at the new speed
        lat_b, edge_b, jump_b = reachable_command(
            conn, frame, m.vid, m.lane, m.lat, m.s + applied.speed1 * cfg.step,
            applied.lat1, cross=applied.lat1 > planned.command.lat1_keep + _EPS)  # fmt: skip
        if lat_b <= applied.lat1:  # only ever back toward the merger's own lane
            applied, edge, jump = replace(applied, lat1=lat_b), edge_b, jump_b
    assists: tuple[Assist, ...] = ()
    if assist:  # SUMO drivers who lost a pair car
        bands = [(fc[0], *band(fc[0], applied.lat1)), (fc[1], *band(fc[1], fc[1].lat))]
        assists = tuple(blind_assists(conn, numbers, bands, fc[2:]))
    return Bounded(applied, edge, jump, overrides, assists)


def apply(ctx: StepContext, obs: PairObservation, planned: Plan, bounded: Bounded) -> Committed:
    """Command the pair in SUMO; return its cars' commands for the pairs stepped after it.

    Speeds by ``setSpeed``; ``lat`` grows towards the target lane (SUMO's left unless the
    target is on the right). The target car's lateral position is SUMO's (holding it on its
    lane centre by ``changeSublane`` turned it and raised the background collisions,
    DEVELOPERS.md). With the safety layer, a merger moving onto the target lane in the step
    that passes the end of its ending lane is put there by ``moveTo``
    (:func:`~._sublane.lane_end_crossing`; SUMO would halt it at the end).
    """
    conn, frame, cfg, m = ctx.conn, ctx.frame, ctx.cfg, obs.merger
    veh, applied = conn.vehicle, bounded.command
    veh.setSpeed(m.vid, applied.speed1)
    veh.setSpeed(obs.target.vid, applied.speed2)
    lane = planned.ending or m.lane
    s_next = m.s + applied.speed1 * cfg.step
    # the merger goes to its commanded offset, or its lane carries it (the drift)
    carried = lane_carry(frame, lane, m.s, m.lat, s_next)
    committed = {m.vid: ((applied.lat1 - m.lat, carried), applied.speed1),
                 obs.target.vid: ((), applied.speed2)}  # fmt: skip
    onto = None
    if ctx.settings.safety and planned.cross and applied.lat1 >= ctx.grid.target_lat - _EPS:
        onto = lane_end_crossing(conn, frame, m.vid, m.lane, applied.speed1 * cfg.step)
    if onto is not None:
        veh.moveTo(m.vid, *onto)
        move = 0.0
    elif planned.cross and applied.lat1 > planned.command.lat1_keep + _EPS:  # SUMO's drift too
        move = moving_request(applied.lat1, m.lat, bounded.edge, bounded.jump,
                              lane_drift(frame, lane, m.s, s_next))  # fmt: skip
    else:
        move = sumo_lateral_move(applied.lat1, m.lat, bounded.edge, bounded.jump)
    veh.changeSublane(m.vid, planned.side * move)
    return committed


def log_rows(
    ctx: StepContext,
    ap: ActivePair,
    obs: PairObservation,
    judged: Assessment,
    decision: Decision,
    bounded: Bounded | None,
    t: float,
) -> list[tuple[Any, ...]]:
    """The ``steps.csv`` rows of the pair cars and their neighbours at time ``t``.

    A neighbour the safety layer assists carries ``safety_override`` = ``sight:<pair car>``
    and the speed taken off in ``safety_speed_cut``.
    """
    beliefs, blank = ap.control.beliefs, ctx.blank_levels
    post1 = tuple(float(p) for p in beliefs[0].probs) if beliefs else blank
    post2 = tuple(float(p) for p in beliefs[1].probs) if beliefs else blank
    overrides = bounded.overrides if bounded is not None else ()
    sighted = {a.vid: a for a in bounded.assists} if bounded is not None else {}
    hit_ids = judged.hit_ids
    rid, pid, on, off = ctx.settings.run_id, ap.pid, judged.on_grid, judged.off_grid
    rows: list[tuple[Any, ...]] = []
    for car, role, action, level, post in (
        (obs.merger, "merger", decision.a1, decision.levels[0], post1),
        (obs.target, "target", decision.a2, decision.levels[1], post2),
    ):
        rows.append((rid, pid, t, car.vid, role, 1, car.x, car.y, car.s, car.lat, car.speed,
                     car.accel, car.lane, obs.state, action, level, int(car.vid in hit_ids),
                     on, off, *log_fields(overrides, role), *post))  # fmt: skip
    for n in obs.neighbours:
        a = sighted.get(n.vid)
        sight = (f"sight:{a.leader}", a.cut, "") if a else ("", "", "")
        rows.append((rid, pid, t, n.vid, "background-neighbour", 0, n.x, n.y, n.s, n.lat,
                     n.speed, n.accel, n.lane, "", "", "", int(n.vid in hit_ids), "", "",
                     *sight, *blank))  # fmt: skip
    return rows


def step_pair(
    ctx: StepContext,
    ap: ActivePair,
    present: set[str],
    positions: dict[str, tuple[float, float]],
    rng: np.random.Generator,
    t: float,
    committed: Committed | None = None,
) -> StepOutcome:
    """Observe, decide, bound, apply and log one pair at time ``t``.

    ``committed`` holds the commands of the cars of the pairs stepped before this one in
    the same step (``None`` without the safety layer); the outcome carries this pair's,
    and, with the layer on, the SUMO drivers blind to a car of the pair
    (:func:`bridge.sim.safety.blind_assists`), commanded by the caller once every pair has
    been stepped.
    """
    if ap.merger.vid not in present or ap.target.vid not in present:
        return StepOutcome("left_network", [])
    obs = observe_pair(ctx.conn, ctx.frame, ctx.grid, ap.vids, ap.prev, positions=positions,
                       radius=ctx.settings.neighbour_radius)  # fmt: skip
    outlines = pair_outlines(ctx.conn, ap, obs)
    judged = assess(ap, obs, outlines, cfg=ctx.cfg, grid=ctx.grid, terminal=ctx.terminal,
                    release_after=ctx.settings.release_after)  # fmt: skip
    ap.tally(obs, judged)
    decision, bounded, mine = Decision(), None, None
    if judged.reason is None and not ap.control.observe:
        decision = decide(ap, obs, rng)
        planned = plan(ctx, obs, decision)
        bounded = bound(ctx, obs, planned, outlines, committed, assist=committed is not None)
        ap.commanded += 2
        ap.overridden += len({o.role for o in bounded.overrides})
        mine = apply(ctx, obs, planned, bounded)
        ap.expected = planned.cmd.next_state
    rows = log_rows(ctx, ap, obs, judged, decision, bounded, t)
    ap.step += 1
    assists = bounded.assists if bounded is not None else ()
    return StepOutcome(judged.reason, rows, assists, mine)


CARRY_HORIZON = 2.0  # [s] how far ahead a background car's converging lane is looked along
CARRY_CREEP = 2.0  # [m/s] the least speed it is taken at (a standing car may start)


def _carried(frame: MergeFrame, n: CarReading) -> float:
    """How far [m] a neighbour's ending lane carries it toward the target lane, soon.

    The carry of its lane (:func:`~._sublane.lane_carry`; 0 off the ending lanes) over the
    next ``CARRY_HORIZON`` at its speed, at least ``CARRY_CREEP``. Where the two lanes
    converge (a zipper, whose junction lanes meet), a SUMO car that keeps its lane is carried
    into the target lane beside a pair car: SUMO's zipper rule lets it go, and a controlled
    car (speed mode :data:`~bridge.sim.safety.CONTROLLED_SPEED_MODE`) ignores right of way.
    Seen over that carry, the car is a leader of the pair car it will be carried in front
    of. Without it, 10 live seeds of 300 s at the netconvert zipper give 2 background
    collisions, both a converging SUMO car and a target car
    (``python -m tests.sumo_scenarios.live_shapes``).
    """
    reach = max(n.speed, CARRY_CREEP) * CARRY_HORIZON
    return max(lane_carry(frame, n.lane, n.s, n.lat, n.s + reach), 0.0)


def _as_seen(car: FrameCar, lateral: float, committed: Committed | None, *,
             carried: float = 0.0) -> FrameCar:
    """A neighbour as the layer sees it in this step: swept over its lateral move.

    A background car is swept over its lane's coming drift too (``carried`` [m],
    :func:`_carried`).

    The move is ``lateral`` [m] (SUMO's lateral speed over the step), or, for a car of a
    pair stepped earlier in this step, every move it was given (its footprint swept over
    all of them), with its commanded speed (:attr:`FrameCar.commanded`). Traced (LF, seed
    15, DEVELOPERS.md): a standing merger stepped into the target lane in front of another
    pair's target car, which the same step accelerated from 3 to 9 m/s into it; each pair's
    layer had judged the other car where it was.
    """
    if committed is None or car.vid not in committed:
        return swept(swept(car, lateral), carried)
    moves, speed = committed[car.vid]
    moves = moves or (lateral,)
    out = swept(swept(car, min(*moves, 0.0)), max(*moves, 0.0))
    return replace(out, commanded=max(speed, 0.0))


def _acting_level(controller: Controller, obs: Observation, assigned: int | None) -> Any:
    """The level a controller acts at this step (``""`` if it has none)."""
    fn = getattr(controller, "acting_level", None)
    if fn is not None:
        return int(fn(obs))
    return "" if assigned is None else assigned
