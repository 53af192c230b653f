"""``qlk-sumo record`` and ``qlk-sumo extract``: traffic recordings and merge-pair demonstrations.

``record`` runs a shipped scenario headless and writes its traffic in the INTERACTION raw
track layout at 10 Hz (``bridge.data.record``); ``extract`` turns track files (a
recording or the INTERACTION dataset's own) into merge-game demonstrations
(``bridge.data.extract``, ``bridge.data.demos``).
"""

from __future__ import annotations

import argparse
import json
import shlex
import tempfile
from pathlib import Path
from typing import Any

from bridge.cli.common import owns

__all__ = ["register"]

TRACK_FILE = "vehicle_tracks_000.csv"

_RECORD_OPTIONS = (
    ("scenario", "--scenario"),
    ("duration", "--duration"),
    ("seed", "--seed"),
    ("out_dir", "--out"),
    ("warmup", "--warmup"),
    ("step_length", "--step-length"),
    ("region", "--region"),
    ("gzip", "--gzip"),
    ("connection", "--connection"),
    ("vtype_max_speed", "--vtype-max-speed"),
    ("lc_strategic", "--lc-strategic"),
    ("drivers", "--drivers"),
    ("driver_levels", "--driver-levels"),
    ("driver_backend", "--driver-backend"),
    ("merge_config", "--merge-config"),
    ("rate_ending", "--rate-ending"),
    ("rate_main", "--rate-main"),
    ("rate_west", "--rate-west"),
    ("rate_ramp", "--rate-ramp"),
    ("rate", "--rate"),
    ("merge", "--merge"),
)
_EXTRACT_OPTIONS = (
    ("tracks", "--tracks"),
    ("net", "--net"),
    ("out", "--out"),
    ("seed", "--seed"),
    ("n_train", "--n-train"),
    ("n_test", "--n-test"),
    ("merge_config", "--merge-config"),
    ("ending_lane", "--ending-lane"),
    ("merge", "--merge"),
    ("max_gap", "--max-gap"),
    ("contact_gap", "--contact-gap"),
    ("window", "--window"),
    ("post_steps", "--post-steps"),
    ("min_steps_before", "--min-steps-before"),
    ("max_speed", "--max-speed"),
    ("pairs", "--pairs"),
)


def _command(name: str, args: argparse.Namespace, options: tuple[tuple[str, str], ...]) -> str:
    """The command line equivalent to ``args`` (every option spelled out)."""
    parts = ["qlk-sumo", name]
    for attr, flag in options:
        value = getattr(args, attr)
        if value is None or value is False:
            continue
        if attr.startswith("driver_") and getattr(args, "drivers", None) is None:
            continue
        if isinstance(value, list):
            for v in value:
                parts += [flag, shlex.quote(str(v))]
            continue
        text = f"{value:g}" if isinstance(value, float) else str(value)
        if value is True:
            parts.append(flag)
        elif text.startswith("-") and not isinstance(value, int | float):
            parts.append(shlex.quote(f"{flag}={text}"))  # argparse would take it for an option
        else:
            parts += [flag, shlex.quote(text)]
    return " ".join(parts)


def _record(args: argparse.Namespace) -> int:
    import numpy as np

    from bridge.data.record import Region, merge_region_mask, record_samples, samples_to_tracks
    from bridge.data.record import write_tracks as write
    from bridge.sim.connection import open_sumo
    from qlk.atomic import write_atomic
    from sumo_scenarios.demand import HUMAN_VTYPE, STEP, scenario_streams, sumo_args, write_demand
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
        routes = Path(tmp) / "routes.rou.xml"  # seeded demand, regenerated from --seed
        route_table, stream_list = scenario_streams(scenario.name, rates)
        n_routes = write_demand(
            routes, route_table, stream_list, end_s=args.warmup + args.duration + 60.0,
            seed=np.random.default_rng(args.seed),
        )  # fmt: skip
        extra = ["--route-files", str(routes.resolve()), "--no-warnings", "true"]
        if abs(step - STEP) > 1e-12:
            extra += ["--step-length", f"{step:g}"]
        cmd = sumo_args(scenario, seed=args.seed, extra=extra)[1:]  # without the binary
        lc_strategic = args.lc_strategic
        if lc_strategic is not None and not lc_strategic > 0:
            raise ValueError(f"--lc-strategic: expected > 0, got {lc_strategic}")

        def driver_setup(conn: Any, vid: str) -> None:
            if lc_strategic is not None and conn.vehicle.getTypeID(vid) == HUMAN_VTYPE:
                conn.vehicle.setParameter(vid, "laneChangeModel.lcStrategic", f"{lc_strategic:g}")

        driver_model = None
        if args.drivers is not None:
            from bridge.sim.drivers import load_driver_model

            levels = _levels(args.driver_levels)
            driver_model = load_driver_model(args.drivers, backend=args.driver_backend)
            if abs(driver_model.merge.config.step - step) > 1e-12:
                raise ValueError(
                    f"--step-length: the drivers' game steps {driver_model.merge.config.step} s, "
                    f"got {step} s"
                )
            if args.merge_config is not None:
                from bridge.data.gridcheck import check_same_grid

                check_same_grid(_merge_config(args.merge_config), driver_model.merge.config,
                                expected_what=f"--merge-config {args.merge_config}",
                                got_what=f"--drivers {args.drivers}")  # fmt: skip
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
                from bridge.sim.record_drivers import record_with_drivers

                samples, pairs, step_rows = record_with_drivers(
                    conn,
                    zone,
                    driver_model,
                    levels=levels,
                    duration=args.duration,
                    warmup=args.warmup,
                    rng=np.random.default_rng(args.seed),
                    on_new_vehicle=driver_setup,
                )
    tracks = samples_to_tracks(samples, region=region)
    if args.region == "merge":
        tracks = tracks[merge_region_mask(tracks, zone)].reset_index(drop=True)
    name = TRACK_FILE + (".gz" if args.gzip else "")
    path = write(tracks, out_dir / name)
    info = {
        "scenario": scenario.name,
        "seed": args.seed,
        "duration_s": args.duration,
        "warmup_s": args.warmup,
        "step_length_s": step,
        "output_period_s": 0.1,
        "interpolated": step > 0.1 + 1e-12,
        "region": args.region or "all",
        "vtype_max_speed_m_per_s": args.vtype_max_speed or None,
        "lc_strategic": lc_strategic,
        "rates_veh_per_h": _rate_table(scenario.name, stream_list),
        "merge": zone.merge_id,
        "vehicles_in_routes": n_routes,
        "rows": len(tracks),
        "tracks": int(tracks["track_id"].nunique()) if len(tracks) else 0,
        "sumo": version,
        "sumo_collisions": int(samples.attrs.get("collisions", 0)),
        "connection": args.connection,
        "command": _command("record", args, _RECORD_OPTIONS),
    }
    if driver_model is not None:
        from bridge.data.controlled import CONTROLLED_PAIRS_FILE, CONTROLLED_STEPS_FILE
        from bridge.sim.record_drivers import controlled_pairs_table, controlled_steps_table

        table = controlled_pairs_table(samples, pairs, warmup=args.warmup)
        write_atomic(
            out_dir / CONTROLLED_PAIRS_FILE,
            table.to_csv(index=False, lineterminator="\n").encode(),
        )
        steps = controlled_steps_table(step_rows, driver_model.n_levels, warmup=args.warmup)
        write_atomic(
            out_dir / CONTROLLED_STEPS_FILE,
            steps.to_csv(index=False, lineterminator="\n").encode(),
        )
        info["drivers"] = {
            "model": str(args.drivers),
            "algorithm": driver_model.algorithm,
            "levels": list(levels),
            "weights": [list(w) for w in driver_model.model.weights],
            "merge_config": driver_model.model.game_config,
            "controlled_pairs": len(table),
        }
    write_atomic(
        out_dir / "recording.json", (json.dumps(info, indent=2, sort_keys=True) + "\n").encode()
    )
    print(
        f"record: {info['tracks']} tracks, {info['rows']} rows at 10 Hz "
        f"({args.duration:g} s after {args.warmup:g} s warm-up, SUMO step {step:g} s, "
        f"{info['sumo_collisions']} SUMO collision events) -> {path}"
    )
    return 0


_DR_RATES = (  # DR_CHN_Merging_ZS's own flags: (attribute, stream, recording.json key)
    ("rate_ending", "east_end", "east_ending"),
    ("rate_main", "east_main", "east_main"),
    ("rate_west", "west_main", "west_main"),
    ("rate_ramp", "west_ramp", "west_ramp"),
)
_ONRAMP_RATES = (("rate_main", "main", "main"), ("rate_ramp", "ramp", "ramp"))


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


def _merge_config(path: str | None) -> object:
    from qlk.games.merge import MergeConfig

    if path is None:
        return MergeConfig()
    try:
        data = json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise FileNotFoundError(f"--merge-config: no such file {path}") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"--merge-config: {path} is not valid JSON ({exc})") from None
    if not isinstance(data, dict):
        raise ValueError(f"--merge-config: {path}: expected a JSON object of MergeConfig fields")
    data = data.get("merge_config", data)  # accept an extract.json too
    if "accelerations" in data:
        data["accelerations"] = tuple(data["accelerations"])
    try:
        return MergeConfig(**data)
    except TypeError as exc:
        raise ValueError(f"--merge-config: {exc}") from None


def _check_drivers_grid(tracks: str, cfg: object) -> None:
    """Refuse a grid other than that of the ``--drivers`` model a recording was made with."""
    from bridge.data.gridcheck import check_same_grid

    where = Path(tracks)
    meta = (where if where.is_dir() else where.parent) / "recording.json"
    if not meta.is_file():
        return
    try:
        drivers = json.loads(meta.read_text()).get("drivers") or {}
    except (json.JSONDecodeError, UnicodeDecodeError, AttributeError):
        return
    grid = drivers.get("merge_config") if isinstance(drivers, dict) else None
    if isinstance(grid, dict):
        check_same_grid(grid, cfg, expected_what=f"the grid of the drivers that made {meta} "
                        "(give it as --merge-config)", got_what="--merge-config")  # fmt: skip


def _extract(args: argparse.Namespace) -> int:
    import numpy as np

    from bridge.data.demos import write_extraction
    from bridge.data.extract import extract_interactions, pairing_for_grid, parse_split_size
    from bridge.data.tracks import read_tracks
    from qlk.games.merge import MergeConfig, make_merge_game
    from sumo_scenarios.merge_zone import merge_zone

    cfg = _merge_config(args.merge_config)
    assert isinstance(cfg, MergeConfig)
    _check_drivers_grid(args.tracks, cfg)
    tracks, track_report = read_tracks(args.tracks, max_speed=args.max_speed)
    print(track_report.summary())
    if track_report.rows_used == 0:
        raise ValueError(f"--tracks: no usable track rows in {args.tracks}")
    zone = merge_zone(args.net, merge_id=args.merge, ending_lane=args.ending_lane)
    pairing = pairing_for_grid(
        cfg,
        max_gap=args.max_gap,
        contact_gap=args.contact_gap,
        window=args.window,
        post_steps=args.post_steps,
        min_steps_before=args.min_steps_before,
    )
    mg = make_merge_game(cfg)
    search = None
    controlled = None
    if args.pairs == "controlled":
        from bridge.data.controlled import controlled_pair_search, read_controlled

        controlled = read_controlled(sorted(set(tracks["source"].astype(str))))

        def search(mapped: Any) -> Any:
            assert controlled is not None
            return controlled_pair_search(mapped, controlled[0])

    interactions, report = extract_interactions(
        tracks,
        zone,
        merge_game=mg,
        pairing=pairing,
        n_train=parse_split_size(args.n_train, "--n-train"),
        n_test=parse_split_size(args.n_test, "--n-test"),
        rng=np.random.default_rng(args.seed),
        pair_search=search,
    )
    provenance = {
        "command": _command("extract", args, _EXTRACT_OPTIONS),
        "tracks": list(track_report.files_used),
        "skipped": [s.path for s in track_report.files_skipped],
        "rows_used": track_report.rows_used,
        "net": str(args.net),
        "ending_lane": zone.ending_lanes[-1],
        "merge": zone.merge_id,
        "merge_kind": zone.kind,
        "seed": args.seed,
    }
    paths: tuple[Path, ...] = write_extraction(
        interactions, report, args.out, grid=mg.grid, pairing=pairing, provenance=provenance
    )
    print(report.summary())
    if controlled is not None:
        from bridge.data.controlled import write_fidelity

        fig, more = write_fidelity(Path(args.out), interactions, controlled, mg.grid)
        paths += more
        print(fig.summary())
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``record`` and ``extract``."""
    r = subparsers.add_parser(
        "record", help="run a scenario headless and write its traffic as INTERACTION tracks"
    )
    r.add_argument("--scenario", default="dr_chn_merging_zs", help="shipped scenario name")
    r.add_argument("--duration", type=float, required=True, help="recorded time [s]")
    r.add_argument("--seed", type=int, required=True, help="seed of SUMO and of the demand")
    r.add_argument("--out", dest="out_dir", required=True, help="output directory")
    r.add_argument(
        "--warmup",
        type=float,
        default=60.0,
        help="simulated before recording starts [s] (default 60)",
    )
    r.add_argument(
        "--step-length",
        type=float,
        default=0.5,
        help="SUMO step [s], a multiple of 0.1; longer steps are interpolated to "
        "10 Hz (default 0.5, the scenario's)",
    )
    r.add_argument(
        "--region",
        default=None,
        help="'merge' (the merge's two lanes only), 'all' (default) or "
        "XMIN,YMIN,XMAX,YMAX in the dataset frame",
    )
    r.add_argument("--gzip", action="store_true", help="write vehicle_tracks_000.csv.gz")
    r.add_argument("--connection", choices=("libsumo", "traci"), default="libsumo")
    r.add_argument(
        "--vtype-max-speed",
        type=float,
        default=11.0,
        help="top speed of the human drivers' vType [m/s], 0 keeps the scenario's (default "
        "11: slow urban traffic as in the dataset, inside the merge grid's 12 m/s)",
    )
    r.add_argument(
        "--lc-strategic",
        type=float,
        default=0.1,
        help="SL2015 lcStrategic of every human driver (eagerness to leave the ending lane "
        "early; the scenario's vType has 1.0, which merges most cars more than 60 m before "
        "the lane end, outside the merge grid); default 0.1",
    )
    r.add_argument(
        "--drivers",
        default=None,
        metavar="MODEL.json",
        help="reward model (qlk.model JSON): merge pairs in the traffic are taken over by "
        "ql-k drivers of this model at --driver-levels (ground truth for recovery); "
        "writes controlled_pairs.csv and the controllers' own log controlled_steps.csv",
    )
    r.add_argument("--driver-levels", default="1,2", help="levels of merger,target (default 1,2)")
    r.add_argument("--merge-config", default=None, metavar="JSON",
                   help="the merge grid the recording is for (MergeConfig JSON or an "
                        "extract.json): a --drivers model on another grid is refused")
    r.add_argument(
        "--driver-backend",
        choices=("reference", "fast"),
        default="fast",
        help="Bellman backend solving the drivers' hierarchy (default fast)",
    )
    r.add_argument(
        "--rate-ending",
        type=float,
        default=None,
        help="dr_chn_merging_zs: eastbound demand starting in the ending lane [veh/h] "
        "(default 1000)",
    )
    r.add_argument(
        "--rate-main",
        type=float,
        default=None,
        help="dr_chn_merging_zs: eastbound through-lane demand (default 1600); plain_onramp: "
        "main road (default 1400) [veh/h]",
    )
    r.add_argument(
        "--rate-west",
        type=float,
        default=None,
        help="dr_chn_merging_zs: westbound mainline demand [veh/h] (default 1800)",
    )
    r.add_argument(
        "--rate-ramp", type=float, default=None,
        help="dr_chn_merging_zs: westbound ramp demand (default 600); plain_onramp: ramp "
        "(default 700) [veh/h]",
    )
    r.add_argument(
        "--rate", action="append", default=None, metavar="STREAM=VEH_PER_H",
        help="rate of one demand stream of the scenario by name (repeatable)",
    )
    r.add_argument(
        "--merge", default=None, metavar="ID",
        help="merge of the network (qlk-sumo net merges) for --region merge and --drivers "
        "(default: the network's default merge)",
    )
    r.set_defaults(func=owns("out_dir")(_record))

    e = subparsers.add_parser(
        "extract", help="merge-pair demonstrations from INTERACTION-layout track files"
    )
    e.add_argument("--tracks", required=True, help="track file, directory or glob")
    e.add_argument("--net", required=True, help="SUMO .net.xml of the road")
    e.add_argument("--out", required=True, help="output directory")
    e.add_argument("--seed", type=int, default=0, help="seed of the train/test split")
    e.add_argument(
        "--n-train",
        default="30",
        help="training interactions: a count, a fraction (0.5) or 'all' (default 30)",
    )
    e.add_argument(
        "--n-test",
        default="15",
        help="test interactions: a count, a fraction (0.3) or 'all' (default 15)",
    )
    e.add_argument(
        "--pairs",
        choices=("found", "controlled"),
        default="found",
        help="'found': merge pairs by the pairing rule (default); 'controlled': the pairs a "
        "`record --drivers` run drove (its controlled_pairs.csv beside the tracks), with "
        "their true levels in controlled_pairs.csv and the round trip checked against the "
        "controllers' own log in fidelity.csv",
    )
    e.add_argument(
        "--merge-config",
        default=None,
        help="JSON object of MergeConfig fields (default: the game's defaults)",
    )
    e.add_argument("--merge", default=None, metavar="ID",
                   help="merge of the network (qlk-sumo net merges; default: its default merge)")
    e.add_argument("--ending-lane", default=None, help="the same as --merge (older name)")
    e.add_argument(
        "--max-gap",
        type=float,
        default=30.0,
        help="largest merger-partner distance at the merge [m] (default 30)",
    )
    e.add_argument(
        "--contact-gap",
        type=float,
        default=40.0,
        help="largest distance during the interaction [m] (default 40)",
    )
    e.add_argument(
        "--window",
        type=float,
        default=10.0,
        help="longest time from first contact to the merge [s] (default 10)",
    )
    e.add_argument(
        "--post-steps", type=int, default=4, help="0.5 s steps kept after the merge (default 4)"
    )
    e.add_argument(
        "--min-steps-before", type=int, default=2, help="fewest steps before the merge (default 2)"
    )
    e.add_argument(
        "--max-speed",
        type=float,
        default=60.0,
        help="track validation: larger speeds/jumps are errors [m/s] (default 60)",
    )
    e.set_defaults(func=owns("out")(_extract))
