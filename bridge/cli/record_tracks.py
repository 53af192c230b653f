"""``qlk-sumo record``: run a shipped scenario headless and write its traffic as tracks.

The traffic is written in the INTERACTION raw track layout at 10 Hz
(``bridge.data.record``), with ``recording.json`` beside it. With ``--drivers`` the merge
pairs are taken over by ql-k drivers of a reward model (``bridge.sim.drivers``), and
``controlled_pairs.csv`` and ``controlled_steps.csv`` are written too; with
``--level-switch RHO`` the drivers change level during each interaction (each car its own
chain seeded by ``--seed`` and the pair) and ``controlled_steps.csv`` logs the level each
car acted at in every step.
"""

from __future__ import annotations

import argparse
import json
import tempfile
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from bridge.cli.data_options import RECORD_OPTIONS, command_line, read_merge_config

__all__ = ["TRACK_FILE", "run_record"]

TRACK_FILE = "vehicle_tracks_000.csv"
"""Name of the written track file (``.gz`` appended with ``--gzip``)."""

_DR_RATES = (  # DR_CHN_Merging_ZS's own flags: (attribute, stream, recording.json key)
    ("rate_ending", "east_end", "east_ending"),
    ("rate_main", "east_main", "east_main"),
    ("rate_west", "west_main", "west_main"),
    ("rate_ramp", "west_ramp", "west_ramp"),
)
_ONRAMP_RATES = (("rate_main", "main", "main"), ("rate_ramp", "ramp", "ramp"))


@dataclass
class _Run:
    """What one SUMO run of ``record`` produced."""

    samples: Any
    """The recorded samples (``bridge.data.record.record_samples``)."""
    pairs: list[dict[str, Any]]
    """The controlled pairs (``--drivers`` only)."""
    step_rows: list[tuple[Any, ...]]
    """The controllers' own log rows (``--drivers`` only)."""
    version: Any
    """SUMO's version as the connection reports it."""


def run_record(args: argparse.Namespace) -> int:
    """``qlk-sumo record``: record a scenario's traffic (exit code 0)."""
    from bridge.data.record import Region, merge_region_mask, samples_to_tracks
    from bridge.data.record import write_tracks as write
    from qlk.atomic import write_atomic
    from sumo_scenarios.registry import get

    if args.seed < 0:
        raise ValueError(f"--seed: expected >= 0, got {args.seed}")
    step = float(args.step_length)
    if step <= 0 or abs(step * 10 - round(step * 10)) > 1e-9:
        raise ValueError(f"--step-length: expected a positive multiple of 0.1 s, got {step}")
    region = None
    if args.region not in (None, "all", "merge"):
        region = Region.parse(args.region)
    scenario = get(args.scenario)
    zone = scenario.merge_zone(merge_id=args.merge)
    rates = _rates(args)
    out_dir = Path(args.out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(prefix="qlk-record-") as tmp:
        cmd, stream_list, n_routes = _demand_and_command(args, scenario, rates, Path(tmp), step)
        lc_strategic = args.lc_strategic
        if lc_strategic is not None and not lc_strategic > 0:
            raise ValueError(f"--lc-strategic: expected > 0, got {lc_strategic}")
        driver_model, levels = _driver_model(args, step)
        run = _run_sumo(args, cmd, step, zone, driver_model, levels, _driver_setup(lc_strategic))
    tracks = samples_to_tracks(run.samples, region=region)
    if args.region == "merge":
        tracks = tracks[merge_region_mask(tracks, zone)].reset_index(drop=True)
    name = TRACK_FILE + (".gz" if args.gzip else "")
    path = write(tracks, out_dir / name)
    info = _recording_info(args, scenario.name, step, stream_list, zone, n_routes, tracks, run)
    if driver_model is not None:
        info["drivers"] = _write_controlled(args, out_dir, run, driver_model, levels)
    write_atomic(
        out_dir / "recording.json", (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()
    )
    print(
        f"record: {info['tracks']} tracks, {info['rows']} rows at 10 Hz "
        f"({args.duration:g} s after {args.warmup:g} s warm-up, SUMO step {step:g} s, "
        f"{info['sumo_collisions']} SUMO collision events) -> {path}"
    )
    return 0


def _demand_and_command(
    args: argparse.Namespace, scenario: Any, rates: dict[str, float], tmp: Path, step: float
) -> tuple[list[str], Any, int]:
    """Write the seeded demand into ``tmp`` and build SUMO's arguments (without the binary).

    Returns:
        ``(arguments, demand streams, vehicles in the routes)``.
    """
    import numpy as np

    from sumo_scenarios.demand import STEP, scenario_streams, sumo_args, write_demand

    routes = tmp / "routes.rou.xml"  # seeded demand, regenerated from --seed
    route_table, stream_list = scenario_streams(scenario.name, rates)
    n_routes = write_demand(
        routes, route_table, stream_list, end_s=args.warmup + args.duration + 60.0,
        seed=np.random.default_rng(args.seed),
    )  # fmt: skip
    extra = ["--route-files", str(routes.resolve()), "--no-warnings", "true"]
    if abs(step - STEP) > 1e-12:
        extra += ["--step-length", f"{step:g}"]
    return sumo_args(scenario, seed=args.seed, extra=extra)[1:], stream_list, n_routes


def _driver_setup(lc_strategic: float | None) -> Callable[[Any, str], None]:
    """The set-up of every new vehicle: ``--lc-strategic`` for the human drivers."""
    from sumo_scenarios.demand import HUMAN_VTYPE

    def driver_setup(conn: Any, vid: str) -> None:
        if lc_strategic is not None and conn.vehicle.getTypeID(vid) == HUMAN_VTYPE:
            conn.vehicle.setParameter(vid, "laneChangeModel.lcStrategic", f"{lc_strategic:g}")

    return driver_setup


def _driver_model(args: argparse.Namespace, step: float) -> tuple[Any, tuple[int, ...]]:
    """The ``--drivers`` model and its ``--driver-levels`` (``(None, ())`` without drivers).

    Raises:
        ValueError: the model's game steps other than ``step``, or is on another grid than
            ``--merge-config``.
    """
    if args.drivers is None:
        if args.driver_level_switch is not None:
            raise ValueError("--level-switch: needs --drivers (the known drivers that switch)")
        return None, ()
    from bridge.sim.drivers import load_driver_model

    _level_switch(args)
    levels = _levels(args.driver_levels)
    driver_model = load_driver_model(args.drivers, backend=args.driver_backend)
    if abs(driver_model.merge.config.step - step) > 1e-12:
        raise ValueError(
            f"--step-length: the drivers' game steps {driver_model.merge.config.step} s, "
            f"got {step} s"
        )
    if args.merge_config is not None:
        from bridge.data.gridcheck import check_same_grid

        check_same_grid(read_merge_config(args.merge_config), driver_model.merge.config,
                        expected_what=f"--merge-config {args.merge_config}",
                        got_what=f"--drivers {args.drivers}")  # fmt: skip
    return driver_model, levels


def _run_sumo(
    args: argparse.Namespace,
    cmd: list[str],
    step: float,
    zone: Any,
    driver_model: Any,
    levels: tuple[int, ...],
    driver_setup: Callable[[Any, str], None],
) -> _Run:
    """Run SUMO and record its traffic (with the ``--drivers`` controllers, if any)."""
    import numpy as np

    from bridge.data.record import record_samples
    from bridge.sim.engine import open_sumo
    from sumo_scenarios.demand import HUMAN_VTYPE

    pairs: list[dict[str, Any]] = []
    step_rows: list[tuple[Any, ...]] = []
    with open_sumo(cmd, connection=args.connection, step_length=step) as conn:
        version = conn.version()
        if args.vtype_max_speed:
            conn.vehicletype.setMaxSpeed(HUMAN_VTYPE, float(args.vtype_max_speed))
        if driver_model is None:
            samples = record_samples(
                conn, duration=args.duration, warmup=args.warmup, on_new_vehicle=driver_setup
            )
        else:
            from bridge.sim.drivers import record_with_drivers

            samples, pairs, step_rows = record_with_drivers(
                conn,
                zone,
                driver_model,
                levels=levels,
                duration=args.duration,
                warmup=args.warmup,
                rng=np.random.default_rng(args.seed),
                on_new_vehicle=driver_setup,
                level_switch=_level_switch(args),
                seed=args.seed,
            )
    return _Run(samples=samples, pairs=pairs, step_rows=step_rows, version=version)


def _recording_info(
    args: argparse.Namespace,
    scenario: str,
    step: float,
    stream_list: Any,
    zone: Any,
    n_routes: int,
    tracks: Any,
    run: _Run,
) -> dict[str, Any]:
    """The contents of ``recording.json`` (without the ``drivers`` entry)."""
    return {
        "scenario": scenario,
        "seed": args.seed,
        "duration_s": args.duration,
        "warmup_s": args.warmup,
        "step_length_s": step,
        "output_period_s": 0.1,
        "interpolated": step > 0.1 + 1e-12,
        "region": args.region or "all",
        "vtype_max_speed_m_per_s": args.vtype_max_speed or None,
        "lc_strategic": args.lc_strategic,
        "rates_veh_per_h": _rate_table(scenario, stream_list),
        "merge": zone.merge_id,
        "vehicles_in_routes": n_routes,
        "rows": len(tracks),
        "tracks": int(tracks["track_id"].nunique()) if len(tracks) else 0,
        "sumo": run.version,
        "sumo_collisions": int(run.samples.attrs.get("collisions", 0)),
        "connection": args.connection,
        "command": command_line("record", args, RECORD_OPTIONS),
    }


def _write_controlled(
    args: argparse.Namespace, out_dir: Path, run: _Run, driver_model: Any, levels: tuple[int, ...]
) -> dict[str, Any]:
    """Write ``controlled_pairs.csv`` and ``controlled_steps.csv``.

    Returns:
        ``recording.json``'s ``drivers`` entry.
    """
    from bridge.data.controlled import CONTROLLED_PAIRS_FILE, CONTROLLED_STEPS_FILE
    from bridge.sim.drivers import controlled_pairs_table, controlled_steps_table
    from qlk.atomic import write_atomic
    from qlk.tables import frame_csv

    table = controlled_pairs_table(run.samples, run.pairs, warmup=args.warmup)
    write_atomic(out_dir / CONTROLLED_PAIRS_FILE, frame_csv(table))
    steps = controlled_steps_table(run.step_rows, driver_model.n_levels, warmup=args.warmup)
    write_atomic(out_dir / CONTROLLED_STEPS_FILE, frame_csv(steps))
    info = {
        "model": str(args.drivers),
        "algorithm": driver_model.algorithm,
        "levels": list(levels),
        "weights": [list(w) for w in driver_model.model.weights],
        "merge_config": driver_model.model.game_config,
        "controlled_pairs": len(table),
    }
    if _level_switch(args) > 0:
        info["level_switch"] = _level_switch(args)
    return info


def _level_switch(args: argparse.Namespace) -> float:
    """``--level-switch`` (0 when not given).

    Raises:
        ValueError: not a probability in ``[0, 1)``.
    """
    value = args.driver_level_switch
    if value is None:
        return 0.0
    if not 0.0 <= value < 1.0:
        raise ValueError(f"--level-switch: expected a probability in [0, 1), got {value:g}")
    return float(value)


def _rates(args: argparse.Namespace) -> dict[str, float]:
    """Stream rates [veh/h] from the flags (``--rate NAME=V`` and the scenario's own flags)."""
    own = {"dr_chn_merging_zs": _DR_RATES, "plain_onramp": _ONRAMP_RATES}.get(args.scenario, ())
    out: dict[str, float] = {}
    for attr, stream, _ in own:
        if getattr(args, attr) is not None:
            out[stream] = float(getattr(args, attr))
    for attr, flag in (("rate_ending", "--rate-ending"), ("rate_main", "--rate-main"),
                       ("rate_west", "--rate-west"), ("rate_ramp", "--rate-ramp")):
        if getattr(args, attr) is not None and attr not in {a for a, _, _ in own}:
            raise ValueError(f"{flag}: scenario {args.scenario} has no such stream "
                             "(use --rate NAME=VEH_PER_H)")
    for item in args.rate or ():
        name, sep, value = item.partition("=")
        try:
            out[name] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name:
            raise ValueError(f"--rate: expected NAME=VEH_PER_H, got {item!r}")
    for name, v in out.items():
        if not v >= 0:
            raise ValueError(f"--rate: {name}: expected a rate >= 0 [veh/h], got {v:g}")
    # spell the scenario's own rate flags out in the recorded command (as given or default)
    from sumo_scenarios.demand import scenario_streams

    defaults = {st.name: st.rate for st in scenario_streams(args.scenario)[1]}
    for attr, stream, _ in own:
        if getattr(args, attr) is None:
            setattr(args, attr, out.get(stream, defaults[stream]))
    return out


def _rate_table(scenario: str, stream_list: Any) -> dict[str, float]:
    """``recording.json``'s rates [veh/h] (DR_CHN_Merging_ZS keeps its historical keys)."""
    keys = {stream: key for _, stream, key in _DR_RATES} if scenario == "dr_chn_merging_zs" \
        else {}
    return {keys.get(st.name, st.name): float(st.rate) for st in stream_list}


def _levels(text: str) -> tuple[int, int]:
    try:
        lv = tuple(int(x) for x in text.split(","))
    except ValueError:
        raise ValueError(f"--driver-levels: expected K1,K2 (ints), got {text!r}") from None
    if len(lv) != 2 or min(lv) < 0:
        raise ValueError(f"--driver-levels: expected two levels >= 0 (merger,target), got {text!r}")
    return (lv[0], lv[1])
