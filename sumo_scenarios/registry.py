"""Scenarios: ``get(name)`` returns the paths of a scenario's SUMO files.

A name is a shipped scenario's (:data:`SCENARIOS`), or a scenario folder written by
``qlk-sumo scenario new`` (its path or registered name, :mod:`.folders`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass
from pathlib import Path

from sumo_scenarios.folders import find_folder, read_scenario_json, scenario_key
from sumo_scenarios.merge_zone import MergeZone, merge_zone

__all__ = ["SCENARIOS", "Scenario", "get"]

_HERE = Path(__file__).resolve().parent
SCENARIOS: tuple[str, ...] = ("dr_chn_merging_zs", "plain_onramp")
"""Names of the shipped scenarios (sub-folders of this package)."""


@functools.lru_cache(maxsize=8)
def _merge_zone_cached(net: str, merge_id: str | None) -> MergeZone:
    return merge_zone(net, merge_id=merge_id)


@dataclass(frozen=True)
class Scenario:
    """Paths of one shipped scenario (files need not exist until they are written)."""

    name: str
    """Scenario name, e.g. ``"dr_chn_merging_zs"``."""
    directory: Path
    """Folder of the scenario."""
    net: Path
    """SUMO network ``<name>.net.xml``."""
    routes: Path
    """Background demand ``<name>.rou.xml``."""
    vtypes: Path
    """Vehicle types ``vtypes.add.xml`` (human drivers and externally controlled cars)."""
    sumocfg: Path
    """SUMO configuration ``<name>.sumocfg`` (step length 0.5 s, sublane model)."""
    merges: tuple[str, ...] = ()
    """Merge ids of a scenario folder, the first its default merge (``()``: the network's
    default, :func:`~sumo_scenarios.merge_zone.default_merge`)."""

    def __post_init__(self) -> None:
        if not self.name:
            raise ValueError("Scenario.name: must not be empty")

    def merge_zone(
        self, *, merge_id: str | None = None, ending_lane: str | None = None
    ) -> MergeZone:
        """A forced merge of this scenario's network (cached; see :func:`merge_zone`).

        ``merge_id`` (or its alias ``ending_lane``) chooses it; default the scenario's first
        merge, else the network's default.
        """
        if merge_id is not None and ending_lane is not None and merge_id != ending_lane:
            raise ValueError(f"merge_id {merge_id!r} and ending_lane {ending_lane!r}: give one")
        wanted = merge_id if merge_id is not None else ending_lane
        if wanted is None and self.merges:
            wanted = self.merges[0]
        return _merge_zone_cached(str(self.net), wanted)


def get(name: str = "dr_chn_merging_zs") -> Scenario:
    """Paths of a shipped scenario or of a scenario folder.

    Args:
        name: One of :data:`SCENARIOS`, or a scenario folder (``qlk-sumo scenario new``):
            its path or its registered name.

    Returns:
        The scenario's paths.

    Raises:
        ValueError: Unknown name, or a folder whose ``scenario.json`` cannot be read.
    """
    if name in SCENARIOS:
        d = _HERE / name
        return Scenario(name=name, directory=d, net=d / f"{name}.net.xml",
                        routes=d / f"{name}.rou.xml", vtypes=d / "vtypes.add.xml",
                        sumocfg=d / f"{name}.sumocfg")
    folder = find_folder(name)
    if folder is None:
        raise ValueError(f"name: unknown scenario {name!r}; available: {', '.join(SCENARIOS)}, "
                         "or a folder written by `qlk-sumo scenario new` (its path or name)")
    info = read_scenario_json(folder)
    return Scenario(name=scenario_key(folder, str(info["name"])), directory=folder,
                    net=folder / info["net"], routes=folder / info["routes"],
                    vtypes=folder / info["vtypes"], sumocfg=folder / info["sumocfg"],
                    merges=tuple(str(m) for m in info["merges"]))
