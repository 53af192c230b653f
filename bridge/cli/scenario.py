"""``qlk-sumo scenario new``: a scenario (demand, ``.sumocfg``, experiment) for any network."""

from __future__ import annotations

import argparse

from bridge.cli.common import owns

__all__ = ["register"]


def _new(args: argparse.Namespace) -> int:
    from pathlib import Path

    from sumo_scenarios.folders import index_path
    from sumo_scenarios.new_scenario import write_experiment, write_scenario

    ids = [i.strip() for i in args.merge.split(",") if i.strip()] if args.merge else None
    sc = write_scenario(args.net, args.out, merge_ids=ids, flow_scale=args.flow_scale,
                        seed=args.seed)
    exp = write_experiment(sc, Path(args.out) / "experiment.toml")
    zone = sc.merge_zone()
    print(f"wrote {sc.sumocfg} (routes {sc.routes.name}, vTypes {sc.vtypes.name})")
    print(f"merges: {', '.join(sc.merges)} (default {zone.merge_id}, lane spacing "
          f"{zone.lane_offset:.2f} m)")
    print(f"scenario: {Path(sc.name).name} (registered in {index_path()}); "
          f"experiment: {exp}")
    print(f"next: qlk-sumo run {exp}")
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``scenario`` command group (``scenario new``)."""
    p = subparsers.add_parser("scenario", help="make a scenario of any SUMO network")
    sub = p.add_subparsers(dest="scenario_command", metavar="SCENARIO_COMMAND", required=True)
    n = sub.add_parser(
        "new", help="demand through a network's merges, a .sumocfg, scenario.json and an "
                    "experiment TOML in one folder")
    n.add_argument("--net", required=True, help="SUMO .net.xml")
    n.add_argument("--merge", default=None,
                   help="merge ids, comma-separated (`qlk-sumo net merges`; default: all)")
    n.add_argument("--out", required=True,
                   help="scenario folder; its name is the scenario's name")
    n.add_argument("--flow-scale", type=float, default=1.0,
                   help="factor on every stream's rate (default 1: 600 veh/h in the ending "
                        "lane, 800 veh/h in the target lane)")
    n.add_argument("--seed", type=int, default=0, help="seed of the departures (default 0)")
    n.set_defaults(func=owns("out")(_new))
