"""``qlk-sumo net build|check|merges|run``: conversion, check, merges of a network, a run."""

from __future__ import annotations

import argparse
import shlex

from bridge.cli.common import owns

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
    from sumo_scenarios.merge_zone import list_merges

    merges = list_merges(res.net)
    print(f"merges: {', '.join(f'{m.id} ({m.kind})' for m in merges) or 'none'}")
    return 0


def _merges(args: argparse.Namespace) -> int:
    import json

    from sumo_scenarios.merge_zone import default_merge, zone_of
    from sumo_scenarios.merges import find_merges, read_net

    net = read_net(args.net, internal=True)
    merges = find_merges(net)
    spacing = {m.id: zone_of(net, m).lane_offset for m in merges}
    if args.json:
        print(json.dumps([{**m.to_dict(), "lane_spacing_m": round(spacing[m.id], 3)}
                          for m in merges], indent=2))
        return 0
    if not merges:
        print(f"{args.net}: no merges")
        return 0
    default = default_merge(net, merges)
    for m in merges:
        print(m.line() + f"  lane spacing {spacing[m.id]:.2f} m" +
              ("  (default)" if m.id == default.id else ""))
    return 0


def _check(args: argparse.Namespace) -> int:
    from sumo_scenarios.netcheck import check_net

    res = check_net(args.net, args.map_path, max_lateral=args.max_lateral,
                    max_width_error=args.max_width_error)
    print(res.summary())
    return 0 if res.ok else 1


class _GuiTraci:
    """traci whose ``start`` runs the GUI binary (``bridge.sim.engine.gui_binary``)."""

    def __init__(self) -> None:
        import traci

        self._traci = traci

    def __getattr__(self, name: str) -> object:
        return getattr(self._traci, name)

    def start(self, args: list[str]) -> None:
        from bridge.sim.engine import gui_binary

        self._traci.start([gui_binary(), *args[1:], "--start", "true", "--quit-on-end", "true"])


def _run(args: argparse.Namespace) -> int:
    import sumo_scenarios
    from sumo_scenarios.runcheck import run_scenario

    if args.gui:  # the one place this command chooses its SUMO connection
        sumo: object = _GuiTraci()
    else:
        import libsumo

        sumo = libsumo

    sc = sumo_scenarios.get(args.scenario)
    lo, _, hi = args.seeds.partition("-")
    try:
        seeds = range(int(lo), int(hi or lo) + 1)
    except ValueError as exc:
        raise ValueError(f"--seeds: expected N or N-M, got {args.seeds!r}") from exc
    bad = 0
    for seed in seeds:
        st = run_scenario(sumo, sc, seed=seed, end_s=args.end)  # type: ignore[arg-type]
        print(st.summary(), flush=True)
        bad += bool(st.teleports or st.collisions)
    print(f"{len(seeds) - bad} of {len(seeds)} runs without teleports and collisions")
    return 0 if bad == 0 else 1


def register(subparsers: argparse._SubParsersAction) -> None:
    """Add the ``net`` command group (``net build``, ``net check``, ``net merges``, ``net run``)."""
    net = subparsers.add_parser("net", help="build and check SUMO networks from Lanelet2 maps")
    sub = net.add_subparsers(dest="net_command", metavar="NET_COMMAND", required=True)

    b = sub.add_parser("build", help="convert a Lanelet2 map (.osm) into a SUMO network")
    b.add_argument("--map", dest="map_path", required=True, help="Lanelet2 .osm map")
    b.add_argument("--out", required=True, help="output directory")
    b.add_argument("--name", default=None, help="base name of the outputs (default: map stem)")
    b.set_defaults(func=owns("out")(_build))

    c = sub.add_parser("check", help="check a SUMO network against its Lanelet2 map")
    c.add_argument("--net", required=True, help="SUMO .net.xml")
    c.add_argument("--map", dest="map_path", required=True, help="Lanelet2 .osm map")
    c.add_argument("--max-lateral", type=float, default=0.3,
                   help="tolerance of centre-line points' lateral distance [m] (default 0.3)")
    c.add_argument("--max-width-error", type=float, default=0.1,
                   help="tolerance of lane widths [m] (default 0.1)")
    c.set_defaults(func=_check)

    m = sub.add_parser("merges", help="list the forced merges of a SUMO network")
    m.add_argument("--net", required=True, help="SUMO .net.xml")
    m.add_argument("--json", action="store_true", help="print a JSON list of objects")
    m.set_defaults(func=_merges)

    r = sub.add_parser("run", help="headless run of a shipped scenario with background traffic")
    r.add_argument("--scenario", default="dr_chn_merging_zs", help="shipped scenario name")
    r.add_argument("--seeds", default="1", help="SUMO seed N or range N-M (default 1)")
    r.add_argument("--end", type=float, default=600.0, help="simulated time [s] (default 600)")
    r.add_argument("--gui", action="store_true", help="watch the runs in sumo-gui (traci)")
    r.set_defaults(func=_run)
