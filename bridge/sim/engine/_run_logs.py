"""Run logs: ``steps.csv``, ``interactions.csv`` and ``run.json``, written atomically.

Written once, at the end of a run, from the rows the step loop collected in memory.
Every file is first written completely to a temporary file in the run directory, and
only when all of them are complete are they moved into place with ``os.replace``
(``run.json`` last, so its presence marks a complete run). A run that fails leaves no
log file and no temporary file behind.

Floats are written with Python's shortest round-trip ``repr`` (``inf`` for no value),
so equal runs give byte-identical files; flags are ``0``/``1`` (:func:`log_csv`).
"""

from __future__ import annotations

import json
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from bridge.sim.runinfo import CoSimResult, step_columns
from qlk.atomic import write_atomic_files
from qlk.tables import csv_text

__all__ = [
    "INTERACTION_COLUMNS",
    "RUN_FILES",
    "log_csv",
    "portable_path",
    "read_run_json",
    "write_run",
]

RUN_FILES = ("steps.csv", "interactions.csv", "run.json")


def portable_path(path: str | Path) -> str:
    """A path as run metadata records it: relative to the working folder when inside it.

    So the ``run.json`` and batch specs of a run made in a clone name the same files in
    every clone (the working folder of a project command is the clone); a path outside it
    stays absolute.
    """
    p = Path(path).resolve()
    try:
        return p.relative_to(Path.cwd().resolve()).as_posix()
    except ValueError:
        return str(p)

INTERACTION_COLUMNS: tuple[str, ...] = (
    "run_id", "interaction_id", "algorithm", "mode", "merger_id", "target_id", "start_time",
    "n_steps", "end_reason", "level_merger", "level_target", "level_source",
    "map_level_merger", "map_level_target", "merge_order", "merger_decision",
    "target_decision", "merge_time", "min_gap", "collision", "pair_collision", "collided_with",
    "ttc_min", "cleared_vehicles", "off_grid_steps", "safety_overrides", "commanded_car_steps",
    "override_share",
    "recorded_merger_decision", "recorded_target_decision",
)  # fmt: skip


def log_csv(columns: Sequence[str], rows: Iterable[Sequence[Any] | Mapping[str, Any]]) -> str:
    """A log's CSV text: :func:`qlk.tables.csv_text` with flags written ``0``/``1``.

    A mapping row's keys outside ``columns`` are left out.
    """
    return csv_text(columns, rows, bools=("0", "1"), extra="ignore")


def write_run(
    run_dir: str | Path,
    result: CoSimResult,
    config: dict[str, Any],
    extra: dict[str, str] | None = None,
) -> list[Path]:
    """Write a run's ``steps.csv``, ``interactions.csv`` and ``run.json``.

    Args:
        run_dir: output directory (created).
        result: what :func:`bridge.sim.engine.run_cosim` returned.
        config: the run's configuration (JSON-serialisable); versions are added.
        extra: further files (name: text, e.g. the SSM tables), written with the logs and
            before ``run.json``.

    Returns:
        The written paths.
    """
    run_dir = Path(run_dir)
    steps = log_csv(step_columns(result.n_levels), result.step_rows)
    inter = log_csv(INTERACTION_COLUMNS, result.interactions)
    meta = dict(config)
    meta.setdefault("versions", {})
    meta["versions"] = {**meta["versions"], "sumo": result.sumo_version, **_package_versions()}
    meta["n_sumo_steps"] = result.n_steps
    meta["n_interactions"] = len(result.interactions)
    extra = dict(extra or {})
    meta["files"] = [*RUN_FILES[:-1], *extra, RUN_FILES[-1]]
    text = json.dumps(meta, indent=2, sort_keys=True, default=str) + "\n"
    return write_atomic_files(
        run_dir, {"steps.csv": steps, "interactions.csv": inter, **extra, "run.json": text}
    )


def _package_versions() -> dict[str, str]:
    from importlib import metadata

    out = {}
    for name in ("qlk-sumo", "numpy"):
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = "unknown"
    return out


def read_run_json(run_dir: str | Path) -> dict[str, Any]:
    """Read a run's ``run.json``.

    Raises:
        FileNotFoundError: if the run directory has no (complete) run.
    """
    path = Path(run_dir) / "run.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no run.json (not a complete run directory)")
    data: dict[str, Any] = json.loads(path.read_text(encoding="utf-8"))
    return data
