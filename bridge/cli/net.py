"""``qlk-sumo net build`` and ``qlk-sumo net check``: Lanelet2 -> SUMO conversion and its check."""

from __future__ import annotations

import argparse
import shlex

__all__ = ["register"]


def _build(args: argparse.Namespace) -> int:
    from sumo_scenarios.lanelet2sumo import build_network

    cmd = "qlk-sumo net build --map " + shlex.quote(args.map_path.split("/")[-1]) + \
        " --out " + shlex.quote(args.out) + (f" --name {shlex.quote(args.name)}" if args.name
                                             else "")
    res = build_network(args.map_path, args.out, name=args.name, command=cmd)
    print(f"wrote {res.net} ({res.n_edges} edges, {res.n_lanes} lanes)")
    print(f"plain XML: {', '.join(str(p) for p in res.plain)}")
    print(f"ending lanes: {', '.join(res.ending_lanes) or 'none'}")
    return 0


def _check(args: argparse.Namespace) -> int:
    from sumo_scenarios.netcheck import check_net

    res = check_net(args.net, args.map_path, max_lateral=args.max_lateral,
                    max_width_error=args.max_width_error)
    print(res.summary())
    return 0 if res.ok else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``net`` command group (``net build``, ``net check``)."""
    net = subparsers.add_parser("net", help="build and check SUMO networks from Lanelet2 maps")
    sub = net.add_subparsers(dest="net_command", metavar="NET_COMMAND", required=True)

    b = sub.add_parser("build", help="convert a Lanelet2 map (.osm) into a SUMO network")
    b.add_argument("--map", dest="map_path", required=True, help="Lanelet2 .osm map")
    b.add_argument("--out", required=True, help="output directory")
    b.add_argument("--name", default=None, help="base name of the outputs (default: map stem)")
    b.set_defaults(func=_build)

    c = sub.add_parser("check", help="check a SUMO network against its Lanelet2 map")
    c.add_argument("--net", required=True, help="SUMO .net.xml")
    c.add_argument("--map", dest="map_path", required=True, help="Lanelet2 .osm map")
    c.add_argument("--max-lateral", type=float, default=0.3,
                   help="tolerance of centre-line points' lateral distance [m] (default 0.3)")
    c.add_argument("--max-width-error", type=float, default=0.1,
                   help="tolerance of lane widths [m] (default 0.1)")
    c.set_defaults(func=_check)
