"""Learned drivers at every merge shape: live runs of the paper model on the test networks.

Each network of :mod:`.merge_nets` and :mod:`.merge_shapes` goes the way a user's road goes:

1. built (netconvert, netgenerate, or the Lanelet2 converter, as ``net build`` does);
2. given traffic by ``scenario new`` (:func:`sumo_scenarios.new_scenario.write_scenario`:
   streams through its merge, the shipped vType mix; departures from seed 0);
3. driven by the live experiment (:mod:`bridge.pipeline.live`, ``qlk-sumo run``): the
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
- ``OUT/networks/`` and ``OUT/scenarios/`` (the built networks and their scenario folders,
  registered in ``OUT/scenarios/index.json``, not the user's index).
"""

from __future__ import annotations

import csv
import os
import sys
from pathlib import Path

from bridge.pipeline.live import LiveConfig, run_live
from qlk.atomic import write_atomic
from qlk.tables import csv_text
from tests.sumo_scenarios import merge_nets, merge_shapes

__all__ = ["COLUMNS", "CONVERGING", "DURATION", "SEEDS", "ZIPPER_SEEDS", "main"]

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


def _network(name: str, root: Path) -> tuple[Path, dict[str, str]]:
    """Build network ``name`` and its scenario folder; return the folder and its merge."""
    from sumo_scenarios import merge_zone
    from sumo_scenarios.merges import find_merges, read_net
    from sumo_scenarios.new_scenario import write_scenario

    build = merge_shapes.build if name in merge_shapes.NAMES else merge_nets.build
    built = build(name, root / "networks" / name)
    folder = root / "scenarios" / name
    write_scenario(built.net, folder, merge_ids=[built.merge_id])
    (m,) = [m for m in find_merges(read_net(built.net)) if m.id == built.merge_id]
    spacing = merge_zone(built.net, merge_id=m.id).lane_offset
    return folder, {"network": name, "kind": m.kind, "merge": m.id,
                    "side": "left" if m.side > 0 else "right",
                    "lane_spacing_m": f"{spacing:.2f}"}  # fmt: skip


def main(argv: list[str] | None = None) -> int:
    """Run the study (module doc); return 0."""
    args = sys.argv[1:] if argv is None else argv
    root = Path(args[0] if args else "results/merge_shapes")
    os.environ["QLK_SUMO_SCENARIOS"] = str((root / "scenarios" / "index.json").resolve())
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
