"""A scenario for any SUMO network: demand through its merges, a ``.sumocfg``, an experiment.

:func:`write_scenario` (``qlk-sumo scenario new``) writes a scenario folder
(:mod:`.folders`) for chosen merges of a network:

- the network, copied into the folder;
- routes through every chosen merge, computed on the network with sumolib: ``m<k>_end``
  from the start of the ending lane through the merge to the end of the target lane,
  ``m<k>_target`` along the target lane;
- streams on them (``m<k>_end`` departing in the ending lane, ``m<k>_target`` in the target
  lane) at :data:`ENDING_RATE` and :data:`TARGET_RATE` times ``flow_scale``: the shipped
  road's through lanes carry 800 veh/h each (1600 over two), its ending lane 1000 veh/h;
  written as Poisson departures by :func:`~sumo_scenarios.demand.write_demand` (the same seed
  gives the same file; ``record`` rewrites them from its own seed);
- the vehicle types of the shipped scenarios (:func:`~sumo_scenarios.demand.write_vtypes`:
  SUMO's Krauss and SL2015 drivers with speeds spread +-10 %, and the controlled cars);
- a ``.sumocfg`` with the shipped options, ``scenario.json``, and ``experiment.toml``: the
  job of ``qlk-sumo run`` from a SUMO recording of this traffic to learned drivers in it.

The folder's name is registered (:func:`~sumo_scenarios.folders.register`), so the
experiment names the scenario by it.
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from qlk.atomic import write_atomic
from sumo_scenarios.demand import Stream, write_demand, write_sumocfg, write_vtypes
from sumo_scenarios.folders import SCENARIO_JSON, register
from sumo_scenarios.merges import Merge, find_merges, read_net
from sumo_scenarios.registry import SCENARIOS, Scenario, get

__all__ = ["ENDING_RATE", "TARGET_RATE", "merge_routes", "write_experiment", "write_scenario"]

ENDING_RATE = 600.0  # [veh/h] in the ending lane, before flow_scale
TARGET_RATE = 800.0  # [veh/h] in the target lane, before flow_scale


def _edges(lanes: Sequence[str]) -> list[str]:
    out: list[str] = []
    for lane in lanes:
        edge = lane.rsplit("_", 1)[0]
        if not out or out[-1] != edge:
            out.append(edge)
    return out


def merge_routes(net: Any, m: Merge) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """The edges of the routes through merge ``m`` of the sumolib ``net``: (ending, target).

    Raises:
        ValueError: No route leads from the ending lane to the end of the target lane.
    """
    target = _edges(m.target_lanes)
    ending = _edges(m.ending_lanes)
    if ending[-1] in target:
        rest = target[target.index(ending[-1]) + 1:]
    else:
        path, _ = net.getShortestPath(net.getEdge(ending[-1]), net.getEdge(target[-1]))
        if not path:
            raise ValueError(f"merge {m.id}: no route from edge {ending[-1]} to the end of its "
                             f"target lane ({target[-1]})")
        rest = [e.getID() for e in path[1:]]
    return tuple(ending + rest), tuple(target)


def _chosen(merges: tuple[Merge, ...], ids: Sequence[str] | None, net_path: Path) -> list[Merge]:
    if not merges:
        raise ValueError(f"net {net_path}: no merge (`qlk-sumo net merges` lists none)")
    if not ids:
        return list(merges)
    by_id = {m.id: m for m in merges}
    unknown = [i for i in ids if i not in by_id]
    if unknown:
        raise ValueError(f"--merge: {unknown[0]!r} is not a merge of {net_path} (merges: "
                         f"{', '.join(by_id)})")
    return [by_id[i] for i in dict.fromkeys(ids)]


def write_scenario(
    net_path: str | Path,
    out_dir: str | Path,
    *,
    merge_ids: Sequence[str] | None = None,
    flow_scale: float = 1.0,
    seed: int = 0,
    end_s: float = 1800.0,
) -> Scenario:
    """Write a scenario folder for merges of a network (module docstring) and register it.

    Args:
        net_path: The SUMO ``.net.xml``.
        out_dir: The scenario folder (created); its name is the scenario's name.
        merge_ids: Merges to send traffic through (``qlk-sumo net merges``); default all.
        flow_scale: Factor on every stream's rate.
        seed: Seed of the departures.
        end_s: Last departure [s].

    Returns:
        The scenario (as :func:`sumo_scenarios.get` returns it).

    Raises:
        ValueError: Bad network, unknown merge, a name taken by a shipped scenario, or rates
            the minimum headway cannot carry.
    """
    net_path, out = Path(net_path), Path(out_dir)
    name = out.resolve().name
    if name in SCENARIOS:
        raise ValueError(f"--out: {name!r} is a shipped scenario's name; choose another folder")
    if not flow_scale > 0:
        raise ValueError(f"--flow-scale: expected > 0, got {flow_scale}")
    net = read_net(net_path)
    chosen = _chosen(find_merges(net), merge_ids, net_path)
    table: dict[str, tuple[str, ...]] = {}
    streams: list[Stream] = []
    for k, m in enumerate(chosen):
        table[f"m{k}_end"], table[f"m{k}_target"] = merge_routes(net, m)
        streams.append(Stream(f"m{k}_end", f"m{k}_end", (_index(m.ending_lanes[0]),),
                              ENDING_RATE * flow_scale))
        streams.append(Stream(f"m{k}_target", f"m{k}_target", (_index(m.target_lanes[0]),),
                              TARGET_RATE * flow_scale))
    out.mkdir(parents=True, exist_ok=True)
    files = {"net": f"{name}.net.xml", "routes": f"{name}.rou.xml", "vtypes": "vtypes.add.xml",
             "sumocfg": f"{name}.sumocfg"}
    if net_path.resolve() != (out / files["net"]).resolve():
        shutil.copyfile(net_path, out / files["net"])
    n = write_demand(out / files["routes"], table, streams, end_s=end_s, seed=seed)
    write_vtypes(out / files["vtypes"])
    write_sumocfg(out / files["sumocfg"], net=out / files["net"], routes=out / files["routes"],
                  vtypes=out / files["vtypes"])
    info = {"name": name, **files, "merges": [m.id for m in chosen],
            "routes_table": {k: list(v) for k, v in table.items()},
            "streams": [{"name": st.name, "route": st.route, "lanes": list(st.lanes),
                         "rate": st.rate} for st in streams],
            "source_net": str(net_path.resolve()), "flow_scale": flow_scale, "seed": seed,
            "end_s": end_s, "vehicles": n}
    write_atomic(out / SCENARIO_JSON, json.dumps(info, indent=2) + "\n")
    register(name, out)
    return get(name)


def _index(lane: str) -> int:
    return int(lane.rsplit("_", 1)[1])


EXPERIMENT = """# {name}: learned drivers at merge {merge} of {net}
# (written by `qlk-sumo scenario new`). Its SUMO traffic is recorded ({duration:g} s),
# merge pairs are extracted (30 train / 15 test), ql-k, PR2 and LF are learned on a coarse
# grid whose lateral cell is the merge's lane spacing, and every test pair is replayed in
# the scenario's traffic with each model.
# Run it with:  qlk-sumo run {path}

[experiment]
name = "{name}"
output = "{output}"

[experiment.scenario]
names = ["{name}"]
merge = "{merge}"
recording = ""          # "" = record the scenario's traffic
record_duration = {duration:g}

[experiment.data]
n_train = {n_train}
n_test = {n_test}

[experiment.grid]
n_x1 = 25
n_x2 = 25
n_v1 = 3
n_v2 = 3
lane_width = {lane_width:.2f}
accelerations = [-12.0, 0.0, 12.0]

[experiment.learner]
method = "lbfgs"
max_iter = 20
restarts = 3

[experiment.simulation]
seeds = [0, 1, 2]

[experiment.batch]
workers = 2
"""


def write_experiment(scenario: Scenario, path: str | Path, *, record_duration: float = 900.0,
                     n_train: int = 30, n_test: int = 15) -> Path:
    """Write the scenario's experiment TOML (``qlk-sumo run PATH``); results beside it.

    The grid's ``lane_width`` is the default merge's lane spacing.
    """
    path = Path(path)
    zone = scenario.merge_zone()
    text = EXPERIMENT.format(name=Path(scenario.name).name, merge=zone.merge_id,
                             net=scenario.net.name, path=path,
                             output=str((path.parent / "results").resolve()),
                             duration=record_duration, n_train=n_train, n_test=n_test,
                             lane_width=zone.lane_offset)
    write_atomic(path, text)
    return path
