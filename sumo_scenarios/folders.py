"""Scenario folders: a network's own scenario, written by ``qlk-sumo scenario new``.

A *scenario folder* holds ``scenario.json`` (:data:`SCENARIO_JSON`) beside its SUMO files
(network, routes, vTypes, ``.sumocfg``). It is accepted wherever a shipped scenario's name is
(:func:`sumo_scenarios.get`), given as

- its path (absolute, or relative to the working directory), or
- its registered name: ``scenario new`` registers the folder's name in the user's index of
  scenario folders (:func:`index_path`; a JSON object name -> absolute folder), so that a
  name without slashes (as ``[experiment.scenario] names`` takes) finds it from any working
  directory.

``scenario.json`` keys: ``name``, ``net``, ``routes``, ``vtypes``, ``sumocfg`` (file names
in the folder), ``merges`` (merge ids, the first the default), ``routes_table`` (route id ->
edge ids), ``streams`` (``name``, ``route``, ``lanes``, ``rate`` [veh/h]), plus how it was
made (``source_net``, ``flow_scale``, ``seed``, ``end_s``).
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

from qlk.atomic import write_atomic

__all__ = ["INDEX_ENV", "SCENARIO_JSON", "find_folder", "index_path", "read_index",
           "read_scenario_json", "register", "scenario_key"]

SCENARIO_JSON = "scenario.json"
INDEX_ENV = "QLK_SUMO_SCENARIOS"
"""Environment variable naming the index file (default ``~/.config/qlk-sumo/scenarios.json``)."""


def index_path() -> Path:
    """The user's index of scenario folders (:data:`INDEX_ENV`, else under ``~/.config``)."""
    env = os.environ.get(INDEX_ENV)
    if env:
        return Path(env)
    base = Path(os.environ.get("XDG_CONFIG_HOME") or Path.home() / ".config")
    return base / "qlk-sumo" / "scenarios.json"


def read_index() -> dict[str, str]:
    """Registered name -> absolute folder; ``{}`` when there is no (readable) index."""
    path = index_path()
    try:
        data = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def register(name: str, directory: str | Path) -> Path:
    """Register scenario folder ``directory`` as ``name``; return the index file.

    Raises:
        ValueError: ``name`` is empty or has a slash or a space.
    """
    if not name or any(c in name for c in "/\\ \t\n"):
        raise ValueError(f"scenario name {name!r}: expected a name without spaces or slashes")
    index = read_index()
    index[name] = str(Path(directory).resolve())
    path = index_path()
    path.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(path, json.dumps(index, indent=2, sort_keys=True) + "\n")
    return path


def find_folder(name: str) -> Path | None:
    """The scenario folder that ``name`` (a path or a registered name) refers to, or None."""
    p = Path(name).expanduser()
    if (p / SCENARIO_JSON).is_file():
        return p.resolve()
    registered = read_index().get(name)
    if registered and (Path(registered) / SCENARIO_JSON).is_file():
        return Path(registered)
    return None


def read_scenario_json(directory: Path) -> dict[str, Any]:
    """The folder's ``scenario.json``.

    Raises:
        ValueError: Unreadable, or a key is missing.
    """
    path = directory / SCENARIO_JSON
    try:
        info = json.loads(path.read_text())
    except (OSError, ValueError) as exc:
        raise ValueError(f"scenario {directory}: cannot read {SCENARIO_JSON}: {exc}") from None
    missing = [k for k in ("name", "net", "routes", "vtypes", "sumocfg", "merges",
                           "routes_table", "streams") if k not in info]
    if not isinstance(info, dict) or missing:
        raise ValueError(f"scenario {directory}: {SCENARIO_JSON} lacks {', '.join(missing)}")
    return info


def scenario_key(directory: Path, name: str) -> str:
    """How ``get`` finds the folder again: its registered name, else its absolute path."""
    if read_index().get(name) == str(directory.resolve()):
        return name
    return str(directory.resolve())
