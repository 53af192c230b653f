"""``qlk-sumo record`` and ``qlk-sumo extract``: traffic recordings and merge-pair demonstrations.

``record`` runs a shipped scenario headless and writes its traffic in the INTERACTION raw
track layout at 10 Hz (:mod:`bridge.cli.record_tracks`); ``extract`` turns track files (a
recording or the INTERACTION dataset's own) into merge-game demonstrations
(:mod:`bridge.cli.extract_demos`). This module declares both commands' flags; what the two
share lives in :mod:`bridge.cli.data_options`.
"""

from __future__ import annotations

import argparse

from bridge.cli.common import owns
from bridge.cli.extract_demos import run_extract
from bridge.cli.record_tracks import run_record

__all__ = ["register"]


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add ``record`` and ``extract``."""
    r = subparsers.add_parser(
        "record", help="run a scenario headless and write its traffic as INTERACTION tracks"
    )
    _add_record_run_flags(r)
    _add_record_driver_flags(r)
    _add_record_rate_flags(r)
    r.set_defaults(func=owns("out_dir")(run_record))
    e = subparsers.add_parser(
        "extract", help="merge-pair demonstrations from INTERACTION-layout track files"
    )
    _add_extract_input_flags(e)
    _add_extract_pairing_flags(e)
    e.set_defaults(func=owns("out")(run_extract))


def _add_record_run_flags(r: argparse.ArgumentParser) -> None:
    """``record``: the scenario, the run and what is written."""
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


def _add_record_driver_flags(r: argparse.ArgumentParser) -> None:
    """``record``: the ql-k drivers that take merge pairs over (``--drivers``)."""
    r.add_argument(
        "--drivers",
        default=None,
        metavar="MODEL.json",
        help="reward model (qlk.model JSON): merge pairs in the traffic are taken over by "
        "ql-k drivers of this model at --driver-levels (ground truth for recovery); "
        "writes controlled_pairs.csv and the controllers' own log controlled_steps.csv",
    )
    r.add_argument("--driver-levels", default="1,2", help="levels of merger,target (default 1,2)")
    r.add_argument(
        "--level-switch", dest="driver_level_switch", type=float, default=None, metavar="RHO",
        help="the drivers change level during each interaction: each step each car leaves its "
        "level with probability RHO in [0, 1) for one of the model's other levels (its own "
        "chain, seeded by --seed and the pair), starting at --driver-levels; "
        "controlled_steps.csv logs the level it acted at (default: fixed levels)",
    )
    r.add_argument("--merge-config", default=None, metavar="JSON",
                   help="the merge grid the recording is for (MergeConfig JSON or an "
                        "extract.json): a --drivers model on another grid is refused")
    r.add_argument(
        "--driver-backend",
        choices=("reference", "fast"),
        default="fast",
        help="Bellman backend solving the drivers' hierarchy (default fast)",
    )


def _add_record_rate_flags(r: argparse.ArgumentParser) -> None:
    """``record``: the demand streams' rates and the merge."""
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


def _add_extract_input_flags(e: argparse.ArgumentParser) -> None:
    """``extract``: the tracks, the road, the output, the split and the grid."""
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


def _add_extract_pairing_flags(e: argparse.ArgumentParser) -> None:
    """``extract``: the pairing rule and the track validation."""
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
