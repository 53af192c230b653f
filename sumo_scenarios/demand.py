"""Background demand, vehicle types, ``.sumocfg`` and SUMO command lines of the shipped scenarios.

DR_CHN_Merging_ZS (:func:`write_routes`) and ``plain_onramp`` (:data:`ONRAMP_ROUTES`,
:func:`onramp_streams`); :func:`scenario_streams` and :func:`write_demand` serve any shipped
scenario by name.

Streams (edge ids come from the converter: ``e<lanelet ids right to left>``):

| stream | route | depart lanes | default [veh/h] |
|---|---|---|---|
| ``east_end`` | eastbound, starts in the ending (rightmost) lane | 0 | 1000 |
| ``east_main`` | eastbound through lanes | 1, 2 | 1600 |
| ``west_main`` | westbound mainline | 0, 1 | 1800 |
| ``west_ramp`` | westbound ramp joining the mainline | 0, 1 | 600 |

Each depart lane gets its share of the stream's rate as a Poisson process with a minimum
headway (shifted exponential headways, mean = 1 / rate), drawn from ``np.random.Generator``:
the same seed gives a byte-identical route file.

Measured with ``qlk-sumo net run --seeds 1-60`` (600 s runs of the shipped files): no teleports
in any run; 59 of 60 runs without collisions, one run (seed 14) with one colliding pair at the
merge; mean speed 20.3-20.8 m/s; about 150 merges from the ending lane per run. The lateral
dynamics of the human vType matter: with SUMO's default ``maxSpeedLat`` / ``lcAccelLat`` (1 m/s,
1 m/s^2) cars straddle two lanes for long, and one in about 30 runs deadlocks at the end of the
(2.36 m wide) taper lane with the follower in the target lane; 3 m/s, 3 m/s^2 is much worse.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qlk.atomic import write_atomic
from sumo_scenarios.registry import Scenario

__all__ = [
    "CONTROLLED_VTYPE",
    "HUMAN_VTYPE",
    "ONRAMP_ROUTES",
    "ROUTES",
    "SUMO_OPTIONS",
    "Stream",
    "folder_streams",
    "onramp_streams",
    "scenario_streams",
    "streams",
    "sumo_args",
    "sumo_binary",
    "write_demand",
    "write_routes",
    "write_scenario_files",
    "write_sumocfg",
    "write_vtypes",
]

STEP = 0.5  # [s] simulation step length
LATERAL_RESOLUTION = 0.8  # [m] sublane width
HUMAN_VTYPE = "human"
CONTROLLED_VTYPE = "controlled"

ROUTES: dict[str, tuple[str, ...]] = {
    "east": (
        "e30006_30007_30008", "e30003_30004_30005", "e30001_30040_30002",
        "e30017_30016_30000", "e30021_30022_30039", "e30028_30023_30029", "e30037_30042",
        "e30018_30019",
    ),
    "west_main": (
        "e30030_30048", "e30038_30027", "e30014_30020", "e30026_30013",
        "e30036_30031_30015_30012", "e30035_30045_30011", "e30034_30046_30010",
        "e30033_30047_30009",
    ),
    "west_ramp": (
        "e30041_30043", "e30044_30032", "e30025_30024", "e30036_30031_30015_30012",
        "e30035_30045_30011", "e30034_30046_30010", "e30033_30047_30009",
    ),
}
"""Routes of the shipped network (edge ids), one per carriageway entry."""

ONRAMP_ROUTES: dict[str, tuple[str, ...]] = {
    "main": ("main", "accel", "down"),
    "ramp": ("ramp", "accel", "down"),
}
"""Routes of the ``plain_onramp`` network (``sumo_scenarios.plain_onramp``)."""

SUMO_OPTIONS: tuple[tuple[str, str], ...] = (
    ("step-length", f"{STEP}"),
    ("lateral-resolution", f"{LATERAL_RESOLUTION}"),
    ("collision.action", "warn"),
    ("no-step-log", "true"),
)
"""Options of the ``.sumocfg`` (besides files); ``--seed`` is given by :func:`sumo_args`."""


@dataclass(frozen=True)
class Stream:
    """One demand stream."""

    name: str
    """Vehicle id prefix."""
    route: str
    """Route id (key of :data:`ROUTES` or :data:`ONRAMP_ROUTES`)."""
    lanes: tuple[int, ...]
    """Depart lane indices on the first edge; the rate is split equally among them."""
    rate: float
    """Flow [veh/h] of the whole stream."""

    def __post_init__(self) -> None:
        if not self.route:
            raise ValueError(f"Stream {self.name}.route: must not be empty")
        if not self.lanes:
            raise ValueError(f"Stream {self.name}.lanes: at least one lane")
        if not self.rate >= 0:
            raise ValueError(f"Stream {self.name}.rate: must be >= 0 [veh/h], got {self.rate}")


def streams(
    *,
    rate_east_ending_veh_per_h: float = 1000.0,
    rate_east_main_veh_per_h: float = 1600.0,
    rate_west_main_veh_per_h: float = 1800.0,
    rate_west_ramp_veh_per_h: float = 600.0,
) -> tuple[Stream, ...]:
    """The four demand streams of DR_CHN_Merging_ZS (see the module docstring)."""
    return (
        Stream("east_end", "east", (0,), rate_east_ending_veh_per_h),
        Stream("east_main", "east", (1, 2), rate_east_main_veh_per_h),
        Stream("west_main", "west_main", (0, 1), rate_west_main_veh_per_h),
        Stream("west_ramp", "west_ramp", (0, 1), rate_west_ramp_veh_per_h),
    )


def _departures(
    rng: np.random.Generator, rate: float, end: float, min_headway: float
) -> list[float]:
    """Departure times [s] in [0, end): shifted-exponential headways with mean 3600 / rate."""
    if rate <= 0:
        return []
    mean = 3600.0 / rate
    if mean <= min_headway:
        raise ValueError(f"rate: {rate} veh/h per lane needs headways below min_headway "
                         f"{min_headway} s")
    t = float(rng.uniform(0.0, mean))
    out = []
    while t < end:
        out.append(math.floor(t / STEP) * STEP)  # departures on the step grid
        t += min_headway + float(rng.exponential(mean - min_headway))
    return out


def onramp_streams(
    *, rate_main_veh_per_h: float = 1400.0, rate_ramp_veh_per_h: float = 700.0
) -> tuple[Stream, ...]:
    """The two demand streams of ``plain_onramp``: the main road's two lanes, and the ramp."""
    return (
        Stream("main", "main", (0, 1), rate_main_veh_per_h),
        Stream("ramp", "ramp", (0,), rate_ramp_veh_per_h),
    )


def scenario_streams(
    name: str, rates: dict[str, float] | None = None
) -> tuple[dict[str, tuple[str, ...]], tuple[Stream, ...]]:
    """Routes and demand streams of a shipped scenario, stream rates overridden by ``rates``.

    Args:
        name: Scenario name (``dr_chn_merging_zs``, ``plain_onramp``, or a scenario folder of
            ``qlk-sumo scenario new``: its path or registered name).
        rates: ``{stream name: veh/h}``; unnamed streams keep their defaults.

    Raises:
        ValueError: Unknown scenario or stream name.
    """
    tables = {"dr_chn_merging_zs": (ROUTES, streams()), "plain_onramp": (ONRAMP_ROUTES,
                                                                         onramp_streams())}
    if name in tables:
        routes, base = tables[name]
    else:
        routes, base = folder_streams(name)
    rates = dict(rates or {})
    unknown = sorted(set(rates) - {st.name for st in base})
    if unknown:
        raise ValueError(f"rate: scenario {name} has no stream {unknown[0]!r} (streams: "
                         f"{', '.join(st.name for st in base)})")
    out = tuple(Stream(st.name, st.route, st.lanes, float(rates.get(st.name, st.rate)))
                for st in base)
    return routes, out


def folder_streams(name: str) -> tuple[dict[str, tuple[str, ...]], tuple[Stream, ...]]:
    """Routes and streams of a scenario folder (its ``scenario.json``).

    Raises:
        ValueError: ``name`` is no scenario folder, or its streams are malformed.
    """
    from sumo_scenarios.folders import find_folder, read_scenario_json

    folder = find_folder(name)
    if folder is None:
        raise ValueError(f"scenario: no demand for {name!r}; known: dr_chn_merging_zs, "
                         "plain_onramp, or a folder written by `qlk-sumo scenario new`")
    info = read_scenario_json(folder)
    try:
        routes = {str(k): tuple(str(e) for e in v) for k, v in info["routes_table"].items()}
        out = tuple(Stream(str(st["name"]), str(st["route"]), tuple(int(i) for i in st["lanes"]),
                           float(st["rate"])) for st in info["streams"])
    except (KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"scenario {folder}: malformed streams in scenario.json: {exc}") from None
    return routes, out


def write_demand(
    path: str | Path,
    routes: dict[str, tuple[str, ...]],
    stream_list: Sequence[Stream],
    *,
    end_s: float = 1800.0,
    min_headway_s: float = 1.5,
    seed: int | np.random.Generator = 0,
) -> int:
    """Write demand streams as a SUMO route file (Poisson departures, module docstring).

    Args:
        path: Output ``.rou.xml``.
        routes: Route id -> edge ids.
        stream_list: The streams (their routes must be keys of ``routes``).
        end_s: Last departure before this time [s].
        min_headway_s: Minimum headway between departures in one lane [s].
        seed: Seed or generator of the departure times.

    Returns:
        Number of vehicles written.
    """
    if not end_s > 0:
        raise ValueError(f"end_s: must be > 0 [s], got {end_s}")
    if not min_headway_s > 0:
        raise ValueError(f"min_headway_s: must be > 0 [s], got {min_headway_s}")
    for st in stream_list:
        if st.route not in routes:
            raise ValueError(f"Stream {st.name}.route: unknown route {st.route!r}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    vehicles: list[tuple[float, str, str, int]] = []
    for st in stream_list:
        for lane in st.lanes:
            for t in _departures(rng, st.rate / len(st.lanes), end_s, min_headway_s):
                vehicles.append((t, st.name, st.route, lane))
    vehicles.sort(key=lambda v: (v[0], v[1], v[3]))
    counters: dict[str, int] = {}
    lines = ['<?xml version="1.0" encoding="UTF-8"?>', "<routes>"]
    for rid, edges in routes.items():
        lines.append(f'    <route id="{rid}" edges="{" ".join(edges)}"/>')
    for t, name, route, lane in vehicles:
        k = counters.get(name, 0)
        counters[name] = k + 1
        lines.append(
            f'    <vehicle id="{name}.{k}" type="{HUMAN_VTYPE}" route="{route}" depart="{t:.1f}" '
            f'departLane="{lane}" departSpeed="max" departPos="base"/>'
        )
    lines.append("</routes>")
    write_atomic(Path(path), "\n".join(lines) + "\n")
    return len(vehicles)


def write_routes(
    path: str | Path,
    *,
    rate_east_ending_veh_per_h: float = 1000.0,
    rate_east_main_veh_per_h: float = 1600.0,
    rate_west_main_veh_per_h: float = 1800.0,
    rate_west_ramp_veh_per_h: float = 600.0,
    end_s: float = 1800.0,
    min_headway_s: float = 1.5,
    seed: int | np.random.Generator = 0,
) -> int:
    """Write the background demand of DR_CHN_Merging_ZS as a SUMO route file.

    Args:
        path: Output ``.rou.xml``.
        rate_east_ending_veh_per_h: Eastbound cars starting in the ending lane [veh/h].
        rate_east_main_veh_per_h: Eastbound cars in the two through lanes [veh/h].
        rate_west_main_veh_per_h: Westbound mainline [veh/h].
        rate_west_ramp_veh_per_h: Westbound ramp [veh/h].
        end_s: Last departure before this time [s].
        min_headway_s: Minimum headway between departures in one lane [s].
        seed: Seed or generator of the departure times.

    Returns:
        Number of vehicles written.
    """
    return write_demand(
        path, ROUTES,
        streams(rate_east_ending_veh_per_h=rate_east_ending_veh_per_h,
                rate_east_main_veh_per_h=rate_east_main_veh_per_h,
                rate_west_main_veh_per_h=rate_west_main_veh_per_h,
                rate_west_ramp_veh_per_h=rate_west_ramp_veh_per_h),
        end_s=end_s, min_headway_s=min_headway_s, seed=seed,
    )  # fmt: skip


def write_vtypes(path: str | Path) -> None:
    """Write the vehicle types: ``human`` (SUMO's Krauss + SL2015) and ``controlled``.

    ``controlled`` is for cars driven from outside (``setSpeed`` with speed mode 32,
    ``changeSublane`` with lane-change mode 0): no driver imperfection, and lateral dynamics fast
    enough to follow any commanded lateral step (``lcAccelLat`` 50 m/s^2, ``maxSpeedLat`` 5 m/s).
    """
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<additional>
    <!-- human drivers: Krauss car following, SL2015 sublane lane changing (defaults, except:
         impatience and assertiveness, so that a car waiting to merge accepts smaller gaps, and
         lateral speed/acceleration 2 m/s, 2 m/s^2 (SUMO's defaults are 1 and 1), so that a car
         does not straddle two lanes for long; with the defaults, straddling cars that reach
         the end of the ending lane deadlock with the follower in the target lane);
         speeds spread +-10 % around the 80 km/h limit; dimensions typical of the dataset. -->
    <vType id="{HUMAN_VTYPE}" vClass="passenger" length="4.6" width="1.8" minGap="2.0"
           accel="2.6" decel="4.5" emergencyDecel="9.0" sigma="0.5" tau="1.0"
           speedFactor="normc(1.0,0.1,0.6,1.4)"
           carFollowModel="Krauss" laneChangeModel="SL2015"
           lcImpatience="1.0" lcTimeToImpatience="5" lcAssertive="1.5"
           lcAccelLat="2.0" maxSpeedLat="2.0"/>
    <!-- externally controlled cars (bridge.sim) -->
    <vType id="{CONTROLLED_VTYPE}" vClass="passenger" length="4.6" width="1.8" minGap="0.5"
           accel="4.0" decel="6.0" emergencyDecel="9.0" sigma="0.0" tau="1.0"
           speedFactor="1.0" carFollowModel="Krauss" laneChangeModel="SL2015"
           lcAccelLat="50" maxSpeedLat="5" latAlignment="center" color="1,0,0"/>
</additional>
"""
    write_atomic(Path(path), text)


def write_sumocfg(path: str | Path, *, net: Path, routes: Path, vtypes: Path) -> None:
    """Write a ``.sumocfg`` (paths relative to its folder; options :data:`SUMO_OPTIONS`)."""
    path = Path(path)

    def rel(p: Path) -> str:
        try:
            return str(Path(p).resolve().relative_to(path.resolve().parent))
        except ValueError:
            return str(Path(p).resolve())

    opts = "\n".join(f'        <{k} value="{v}"/>' for k, v in SUMO_OPTIONS)
    text = f"""<?xml version="1.0" encoding="UTF-8"?>
<configuration>
    <input>
        <net-file value="{rel(net)}"/>
        <route-files value="{rel(routes)}"/>
        <additional-files value="{rel(vtypes)}"/>
    </input>
    <processing>
{opts}
    </processing>
</configuration>
"""
    write_atomic(path, text)


def write_scenario_files(scenario: Scenario, **route_options: float | int) -> int:
    """(Re)write the scenario's routes, vTypes and ``.sumocfg``; options go to :func:`write_routes`.

    Returns:
        Number of vehicles in the route file.
    """
    n = write_routes(scenario.routes, **route_options)  # type: ignore[arg-type]
    write_vtypes(scenario.vtypes)
    write_sumocfg(scenario.sumocfg, net=scenario.net, routes=scenario.routes,
                  vtypes=scenario.vtypes)
    return n


def sumo_binary(*, gui: bool = False) -> str:
    """Path of the ``sumo`` (or ``sumo-gui``) binary of the installed ``eclipse-sumo`` package."""
    import os

    import sumo  # lazy: never at import time

    path = os.path.join(sumo.SUMO_HOME, "bin", "sumo-gui" if gui else "sumo")
    if not os.path.exists(path):
        raise FileNotFoundError(f"SUMO binary not found at {path}")
    return path


def sumo_args(
    scenario: Scenario,
    *,
    seed: int,
    extra: Sequence[str] = (),
    gui: bool = False,
) -> list[str]:
    """Command line for ``libsumo.start`` / ``traci.start`` / ``subprocess``.

    Args:
        scenario: The scenario (its ``.sumocfg``).
        seed: SUMO's ``--seed``.
        extra: More options, e.g. ``["--end", "600", "--fcd-output", "f.xml"]``.
        gui: Use ``sumo-gui``.

    Returns:
        ``[binary, "-c", sumocfg, "--seed", seed, *extra]``.

    Raises:
        ValueError: ``extra`` repeats an option (SUMO treats a repeated option as fatal).
    """
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise TypeError(f"seed: must be an int, got {type(seed).__name__}")
    base = ["-c", str(scenario.sumocfg), "--seed", str(int(seed))]
    given = [a for a in list(base) + list(extra) if a.startswith("-")]
    dup = sorted({a for a in given if given.count(a) > 1})
    if dup:
        raise ValueError(f"extra: option(s) given twice: {', '.join(dup)}")
    return [sumo_binary(gui=gui), *base, *extra]
