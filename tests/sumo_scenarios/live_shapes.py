"""Learned drivers at every merge shape: live runs of the paper model on the test networks.

Each network of :mod:`.merge_nets` and :mod:`.merge_shapes`

1. is built (netconvert, netgenerate, or the Lanelet2 converter, as ``net build`` does);
2. keeps its own traffic (:attr:`~.merge_nets.ClassNet.routes`: dense, with late-merging
   cars in the ending lane, so that pairs form on the merge grid; the demand of ``scenario
   new`` gives 2-8 pairs in 10 runs at the lane drops, where SUMO's drivers change lanes
   early), in a scenario folder (:func:`scenario_folder`);
3. is driven by the live experiment (:mod:`bridge.pipeline.live`, ``qlk-sumo run``): the
   paper run's ql-k model (``results/paper/stages/learn/models``, learned on the shipped
   road) with the driver settings of ``experiments/live.toml``, and SUMO's own drivers on
   the same pair detection, :data:`SEEDS` seeds of :data:`DURATION` s, the safety layer on.

At the zippers (:data:`CONVERGING`: lanes that converge) both run on :data:`ZIPPER_SEEDS`
seeds, and ours also with the safety layer off.

``python -m tests.sumo_scenarios.live_shapes [OUT]`` (from the repository root; OUT
defaults to ``results/merge_shapes``; finished runs are kept when rerun) writes

- ``OUT/<network>/experiment.toml`` (rerun one network with ``qlk-sumo run`` on it),
  ``live.csv`` and ``summary.csv`` of that experiment; ``OUT/<network>-safety-off/`` the
  same without the layer;
- ``OUT/shapes.csv``: one row per network, drivers and safety setting (:data:`COLUMNS`),
  the summary's figures beside the network's merge;
- ``OUT/networks/`` and ``OUT/scenarios/`` (the built networks and their scenario folders).
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from bridge.pipeline.live import LiveConfig, run_live
from qlk.atomic import write_atomic
from qlk.tables import csv_text
from tests.sumo_scenarios import merge_nets, merge_shapes

__all__ = ["COLUMNS", "CONVERGING", "DURATION", "SEEDS", "ZIPPER_SEEDS", "main", "scenario_folder"]

MODELS = "results/paper/stages/learn/models"
LIVE = "experiments/live.toml"
SEEDS = tuple(range(10))
ZIPPER_SEEDS = tuple(range(20))
DURATION = 300.0  # [s] of each run
CONVERGING = ("zipper", "ll_zipper", "zipper_angled", "ll_zipper_left")
NAMES = (*merge_nets.NAMES, *merge_shapes.NAMES)

COLUMNS = (
    "network", "kind", "merge", "side", "lane_spacing_m", "algorithm", "safety", "runs",
    "interactions", "pair_collisions", "pair_collision_rate", "pair_rate_high",
    "pair_excess_p", "background_collisions", "runs_with_background_collision",
    "background_emergency_braking",
)  # fmt: skip
"""``shapes.csv``: ``side`` is ``left`` when the target lane lies left of the ending lane."""


def _experiment(out: Path, scenario: Path, name: str, *, algorithms: tuple[str, ...],
                seeds: tuple[int, ...], safety: str) -> Path:
    """Write the live experiment TOML of one network and setting; return its path."""
    live = LiveConfig.read(LIVE)
    seeds_text = ", ".join(map(str, seeds))
    algs = ", ".join(f'"{a}"' for a in algorithms)
    text = f"""# Live runs at the test network `{name}` (tests/sumo_scenarios/live_shapes.py).
[experiment]
name = "{out.name}"
output = "{out.as_posix()}"

[experiment.live]
models = "{MODELS}"
algorithms = [{algs}]
seeds = [{seeds_text}]
duration = {DURATION}
scenario = "{scenario.as_posix()}"
safety = "{safety}"
action = "{live.action.value}"
levels = "{live.levels.value}"
level_switch = {live.level_switch}
workers = 2
"""
    out.mkdir(parents=True, exist_ok=True)
    path = out / "experiment.toml"
    write_atomic(path, text)
    return path


def scenario_folder(built: merge_nets.ClassNet, folder: Path) -> Path:
    """A scenario folder (:mod:`sumo_scenarios.folders`) of a test network and its traffic.

    The network and route file are copied (the routes carry their vTypes); the streams are
    the route file's own, so ``scenario.json`` lists none.
    """
    import json
    import shutil

    from sumo_scenarios.demand import write_sumocfg
    from sumo_scenarios.folders import SCENARIO_JSON

    folder.mkdir(parents=True, exist_ok=True)
    files = {"net": built.net.name, "routes": "traffic.rou.xml", "vtypes": "vtypes.add.xml",
             "sumocfg": f"{built.name}.sumocfg"}  # fmt: skip
    shutil.copyfile(built.net, folder / files["net"])
    shutil.copyfile(built.routes, folder / files["routes"])
    write_atomic(folder / files["vtypes"], "<additional/>\n")
    write_sumocfg(folder / files["sumocfg"], net=folder / files["net"],
                  routes=folder / files["routes"], vtypes=folder / files["vtypes"])  # fmt: skip
    info = {"name": built.name, **files, "merges": [built.merge_id], "routes_table": {},
            "streams": []}  # fmt: skip
    write_atomic(folder / SCENARIO_JSON, json.dumps(info, indent=2) + "\n")
    return folder


def _network(name: str, root: Path) -> tuple[Path, dict[str, str]]:
    """Build network ``name`` and its scenario folder; return the folder and its merge."""
    from sumo_scenarios import merge_zone
    from sumo_scenarios.merges import find_merges, read_net

    build = merge_shapes.build if name in merge_shapes.NAMES else merge_nets.build
    built = build(name, root / "networks" / name)
    folder = scenario_folder(built, root / "scenarios" / name)
    (m,) = [m for m in find_merges(read_net(built.net)) if m.id == built.merge_id]
    spacing = merge_zone(built.net, merge_id=m.id).lane_offset
    return folder, {"network": name, "kind": m.kind, "merge": m.id,
                    "side": "left" if m.side > 0 else "right",
                    "lane_spacing_m": f"{spacing:.2f}"}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run the study (module doc); return 0."""
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0] if args else "results/merge_shapes")
    rows = []
    for k, name in enumerate(NAMES):
        print(f"[{k + 1}/{len(NAMES)}] {name}", flush=True)
        folder, merge = _network(name, root)
        seeds = ZIPPER_SEEDS if name in CONVERGING else SEEDS
        runs: list[tuple[Path, tuple[str, ...], str]] = [(root / name, ("qlk", "sumo"), "on")]
        if name in CONVERGING:
            runs.append((root / f"{name}-safety-off", ("qlk",), "off"))
        for out, algs, safety in runs:
            toml = _experiment(out, folder, name, algorithms=algs, seeds=seeds, safety=safety)
            run_live(toml)
            with (out / "summary.csv").open(newline="") as fh:
                for r in csv.DictReader(fh):
                    rows.append({**merge, **r, "safety": safety if r["algorithm"] != "sumo"
                                 else "-"})  # fmt: skip
    write_atomic(root / "shapes.csv", csv_text(COLUMNS, rows, extra="ignore"))
    print(f"shapes: {root / 'shapes.csv'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
