"""Extracted demonstrations on disk: ``interactions.csv``, ``trajectories.csv``, ``extract.json``.

Layout of an extraction directory (written by :func:`write_extraction`, read by
:func:`load_demonstrations` / :func:`load_interactions`, used by ``qlk-sumo learn`` and the
bridge):

``interactions.csv``, one row per interaction:
    ``interaction_id, split, source, case_id, car1_track_id, car2_track_id, car1_role,
    car2_role, car1_decision, car2_decision, merge_time, start_time, end_time, n_steps,
    exact_share, on_path_share, snap_error_cells`` (times [s] of the source file's clock;
    car 1 is the merger (``merge-ahead``/``merge-behind``), car 2 the target-lane car
    (``yield``/``not-yield``)).

``trajectories.csv``, one row per interaction, step and car:
    ``interaction_id, step, time, car, track_id, x, y, s, lat, v, a, lane, state,
    observed_state, action, grid_x, grid_lat, grid_v, exact, on_path``: ``x, y`` the
    dataset frame (centre) [m], ``s`` the front bumper along the carriageway [m], ``lat``
    [m], ``v`` [m/s], ``a`` [m/s^2] (forward difference), ``lane`` (ending/target/other);
    ``state`` the demonstration's joint grid state (same for both cars of a step),
    ``observed_state`` the snapped observation, ``action`` this car's action index in that
    step (empty at the last step), ``grid_*`` the car's values in the demonstration state,
    ``exact`` whether the step's observed transition is reproducible, ``on_path`` whether
    ``state == observed_state``.

``extract.json``: the :class:`qlk.games.merge.MergeConfig` the grid states refer to, the
pairing configuration, the report figures and provenance.
"""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.extract import SPLITS, ExtractionReport, Interaction
from bridge.data.pairs import PairingConfig
from bridge.mapping import GridMap
from qlk.atomic import write_atomic
from qlk.demonstration import Demonstration, validate_demonstration
from qlk.game import Game
from qlk.games.merge import MergeConfig, MergeGrid
from qlk.tables import frame_csv

__all__ = [
    "INTERACTION_COLUMNS",
    "SCHEMA_VERSION",
    "TRAJECTORY_COLUMNS",
    "LoadedInteraction",
    "load_demonstrations",
    "load_interactions",
    "load_merge_config",
    "merge_config_from",
    "read_extract_json",
    "read_table",
    "write_extraction",
]

SCHEMA_VERSION = 1
INTERACTION_COLUMNS: tuple[str, ...] = (
    "interaction_id",
    "split",
    "source",
    "case_id",
    "car1_track_id",
    "car2_track_id",
    "car1_role",
    "car2_role",
    "car1_decision",
    "car2_decision",
    "merge_time",
    "start_time",
    "end_time",
    "n_steps",
    "exact_share",
    "on_path_share",
    "snap_error_cells",
)
TRAJECTORY_COLUMNS: tuple[str, ...] = (
    "interaction_id",
    "step",
    "time",
    "car",
    "track_id",
    "x",
    "y",
    "s",
    "lat",
    "v",
    "a",
    "lane",
    "state",
    "observed_state",
    "action",
    "grid_x",
    "grid_lat",
    "grid_v",
    "exact",
    "on_path",
)


@dataclass(frozen=True)
class LoadedInteraction:
    """An interaction read back from disk: the demonstration and its continuous trajectory."""

    interaction_id: int
    """Id in ``interactions.csv``."""
    split: str
    """``train``, ``test`` or ``spare``."""
    info: dict[str, Any]
    """Its ``interactions.csv`` row."""
    demonstration: Demonstration
    """Agents car1 (merger) and car2 (target)."""
    trajectory: pd.DataFrame = field(repr=False)
    """Its ``trajectories.csv`` rows (both cars, sorted by step and car)."""

    def __post_init__(self) -> None:
        if self.split not in SPLITS:
            raise ValueError(f"split: expected one of {SPLITS}, got {self.split!r}")
        if len(self.trajectory) != 2 * (self.demonstration.n_steps + 1):
            raise ValueError("trajectory: expected one row per step and car")


def write_extraction(
    interactions: list[Interaction],
    report: ExtractionReport,
    out_dir: str | os.PathLike[str],
    *,
    grid: MergeGrid,
    pairing: PairingConfig,
    provenance: dict[str, Any] | None = None,
    lane_spacing: float | None = None,
) -> tuple[Path, Path, Path]:
    """Write an extraction directory (module docstring), each file atomically.

    ``lane_spacing`` [m] is the merge's (:attr:`bridge.mapping.GridMap.lane_spacing`): the
    grid's lateral values are written in its metres.

    Returns:
        Paths of ``interactions.csv``, ``trajectories.csv`` and ``extract.json``.
    """
    out = Path(out_dir)
    cfg = grid.config
    gm = GridMap(grid, lane_spacing)
    unit = np.array([cfg.dx1, gm.dy1, cfg.dx2, cfg.dv1, cfg.dv2])
    inter = pd.DataFrame([_interaction_row(it, unit) for it in interactions],
                         columns=list(INTERACTION_COLUMNS))  # fmt: skip
    traj_parts = [part for it in interactions for part in _trajectory_rows(it, gm)]
    traj = (
        pd.concat(traj_parts, ignore_index=True)
        .sort_values(["interaction_id", "step", "car"], kind="stable")
        .reset_index(drop=True)
        if traj_parts
        else pd.DataFrame(columns=list(TRAJECTORY_COLUMNS))
    )
    p_int = write_atomic(out / "interactions.csv", frame_csv(inter, float_format="%.4f"))
    p_traj = write_atomic(out / "trajectories.csv", frame_csv(traj, float_format="%.4f"))
    meta = _extraction_meta(cfg, report, pairing, provenance)
    p_meta = write_atomic(
        out / "extract.json", (json.dumps(meta, indent=2, sort_keys=True) + "\n").encode()
    )
    return p_int, p_traj, p_meta


def _interaction_row(it: Interaction, unit: np.ndarray) -> dict[str, Any]:
    """One row of ``interactions.csv``."""
    p, tr, demo = it.pair, it.trajectory, it.demonstration
    return {
        "interaction_id": it.interaction_id,
        "split": it.split,
        "source": p.source,
        "case_id": p.case_id,
        "car1_track_id": p.merger,
        "car2_track_id": p.target,
        "car1_role": "merger",
        "car2_role": "target",
        "car1_decision": p.merger_decision,
        "car2_decision": p.target_decision,
        "merge_time": p.merge_ms / 1000.0,
        "start_time": p.start_ms / 1000.0,
        "end_time": float(tr["time"].iloc[-1]),
        "n_steps": demo.n_steps,
        "exact_share": float(tr["exact"].iloc[:-1].astype(bool).mean()),
        "on_path_share": float(tr["on_path"].mean()),
        "snap_error_cells": float((it.snap_error / unit).mean()),
    }


def _trajectory_rows(it: Interaction, gm: GridMap) -> list[pd.DataFrame]:
    """The rows of ``trajectories.csv`` of one interaction, car 1 then car 2."""
    p, tr, demo = it.pair, it.trajectory, it.demonstration
    n = len(tr)
    gx1, glat1, gx2, gv1, gv2 = gm.decode(demo.states)
    act = np.full((n, 2), -1, dtype=np.int64)
    act[:-1] = demo.actions
    parts = []
    for car, track, gx, glat, gv in (
        (1, p.merger, gx1, glat1, gv1),
        (2, p.target, gx2, np.full(n, gm.target_lat), gv2),
    ):
        parts.append(pd.DataFrame({
            "interaction_id": it.interaction_id,
            "step": np.arange(n),
            "time": tr["time"].to_numpy(),
            "car": car,
            "track_id": track,
            "x": tr[f"x{car}"].to_numpy(),
            "y": tr[f"y{car}"].to_numpy(),
            "s": tr[f"s{car}"].to_numpy(),
            "lat": tr[f"lat{car}"].to_numpy(),
            "v": tr[f"v{car}"].to_numpy(),
            "a": tr[f"a{car}"].to_numpy(),
            "lane": tr[f"lane{car}"].to_numpy(),
            "state": demo.states,
            "observed_state": tr["observed"].to_numpy(),
            "action": pd.array([None if a < 0 else int(a) for a in act[:, car - 1]],
                               dtype="Int64"),
            "grid_x": gx,
            "grid_lat": glat,
            "grid_v": gv,
            "exact": tr["exact"].to_numpy(),
            "on_path": tr["on_path"].to_numpy(),
        }))  # fmt: skip
    return parts


def _extraction_meta(
    cfg: Any, report: ExtractionReport, pairing: PairingConfig, provenance: dict[str, Any] | None
) -> dict[str, Any]:
    """The content of ``extract.json``."""
    return {
        "schema_version": SCHEMA_VERSION,
        "game": "merge",
        "merge_config": {
            f.name: (list(v) if isinstance(v := getattr(cfg, f.name), tuple) else v)
            for f in dataclasses.fields(cfg)
        },
        "pairing": dataclasses.asdict(pairing),
        "report": {
            **{
                f.name: getattr(report, f.name)
                for f in dataclasses.fields(report)
                if f.name != "snap_error_cells"
            },
            "snap_error_cells": dict(
                zip(("x1", "lat1", "x2", "v1", "v2"), report.snap_error_cells)
            ),
            "snap_error_mean_cells": report.snap_error_mean,
        },
        "provenance": provenance or {},
    }


def read_table(
    path: Path, columns: tuple[str, ...], *, what: str = "demonstrations"
) -> pd.DataFrame:
    """A CSV table with at least ``columns``; errors name the file (and ``what`` it is for).

    Raises:
        FileNotFoundError: no such file.
        ValueError: not a readable CSV, or a missing column.
    """
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no {path.name} in {path.parent}")
    try:
        df = pd.read_csv(path, keep_default_na=True)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not a readable CSV ({exc})") from None
    missing = [c for c in columns if c not in df.columns]
    if missing:
        raise ValueError(f"{path}: line 1: missing column(s) {', '.join(missing)}")
    return df


def load_merge_config(directory: str | os.PathLike[str]) -> MergeConfig:
    """The merge-grid configuration an extraction's grid states refer to (``extract.json``).

    Raises:
        FileNotFoundError: no ``extract.json``.
        ValueError: unreadable file, wrong schema version, or a bad configuration.
    """
    path = Path(directory) / "extract.json"
    meta = read_extract_json(directory)
    if not isinstance(meta, dict) or meta.get("schema_version") != SCHEMA_VERSION:
        got = meta.get("schema_version") if isinstance(meta, dict) else None
        raise ValueError(f"{path}: schema_version: expected {SCHEMA_VERSION}, got {got!r}")
    cfg = meta.get("merge_config")
    if not isinstance(cfg, dict):
        raise ValueError(f"{path}: merge_config: expected an object")
    return merge_config_from(cfg, f"{path}: merge_config")


def read_extract_json(directory: str | os.PathLike[str], *, what: str = "demonstrations") -> Any:
    """The parsed ``extract.json`` of an extraction folder.

    Args:
        directory: the folder.
        what: the input it is, for the error of a missing file (``"--demonstrations"``).

    Raises:
        FileNotFoundError: no ``extract.json``.
        ValueError: not JSON (naming the file).
    """
    path = Path(directory) / "extract.json"
    if not path.is_file():
        raise FileNotFoundError(f"{what}: no extract.json in {directory}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not valid JSON ({exc})") from None


def merge_config_from(
    fields: dict[str, Any], where: str, base: MergeConfig | None = None
) -> MergeConfig:
    """A :class:`MergeConfig` from JSON fields (``accelerations`` a list).

    Args:
        fields: ``MergeConfig`` field values.
        where: what the fields are, for errors (``"--merge-config: PATH"``).
        base: the configuration the fields change (``None``: the defaults).

    Raises:
        ValueError: a field ``MergeConfig`` does not know or refuses, naming ``where``.
    """
    fields = dict(fields)
    if "accelerations" in fields:
        fields["accelerations"] = tuple(fields["accelerations"])
    try:
        return MergeConfig(**fields) if base is None else dataclasses.replace(base, **fields)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"{where}: {exc}") from None


def load_interactions(
    directory: str | os.PathLike[str], *, split: str | None = "train", game: Game | None = None
) -> list[LoadedInteraction]:
    """Interactions of one split (or all with ``split=None``), in id order.

    Args:
        directory: an extraction directory (module docstring).
        split: ``train``, ``test``, ``spare`` or None (all).
        game: if given, every demonstration is checked with ``validate_demonstration``
            (the game must be built from :func:`load_merge_config`).

    Raises:
        FileNotFoundError: a file is missing.
        ValueError: bad split, columns, or a demonstration inconsistent with ``game``.
    """
    if split is not None and split not in SPLITS:
        raise ValueError(f"split: expected one of {SPLITS} or None, got {split!r}")
    d = Path(directory)
    inter = read_table(d / "interactions.csv", INTERACTION_COLUMNS)
    traj = read_table(d / "trajectories.csv", TRAJECTORY_COLUMNS)
    bad = ~inter["split"].isin(SPLITS)
    if bad.any():
        line = int(np.flatnonzero(bad.to_numpy())[0]) + 2
        raise ValueError(f"{d / 'interactions.csv'}: line {line}: split: unknown value")
    chosen = inter if split is None else inter[inter["split"] == split]
    groups = {int(k): g for k, g in traj.groupby("interaction_id", sort=True)}
    out: list[LoadedInteraction] = []
    for row in chosen.sort_values("interaction_id").to_dict("records"):
        iid = int(row["interaction_id"])
        g = groups.get(iid)
        if g is None:
            raise ValueError(f"{d / 'trajectories.csv'}: no rows of interaction {iid}")
        g = g.sort_values(["step", "car"], kind="stable").reset_index(drop=True)
        c1 = g[g["car"] == 1].sort_values("step")
        c2 = g[g["car"] == 2].sort_values("step")
        if (
            len(c1) != len(c2)
            or len(c1) < 1
            or not (c1["step"].to_numpy() == np.arange(len(c1))).all()
        ):
            raise ValueError(
                f"{d / 'trajectories.csv'}: interaction {iid}: expected steps 0..T for both cars"
            )
        if not (c1["state"].to_numpy() == c2["state"].to_numpy()).all():
            raise ValueError(f"{d / 'trajectories.csv'}: interaction {iid}: cars disagree on state")
        a1 = c1["action"].to_numpy()[:-1]
        a2 = c2["action"].to_numpy()[:-1]
        if pd.isna(a1).any() or pd.isna(a2).any():
            raise ValueError(f"{d / 'trajectories.csv'}: interaction {iid}: missing action")
        demo = Demonstration(
            states=c1["state"].to_numpy(dtype=np.int64),
            actions=np.stack([a1.astype(np.int64), a2.astype(np.int64)], axis=1).reshape(-1, 2),
            name=f"interaction-{iid}",
        )
        if game is not None:
            validate_demonstration(game, demo)
        out.append(LoadedInteraction(iid, str(row["split"]), row, demo, g))
    return out


def load_demonstrations(
    directory: str | os.PathLike[str], *, split: str | None = "train", game: Game | None = None
) -> list[Demonstration]:
    """Demonstrations of one split of an extraction directory (see :func:`load_interactions`)."""
    return [i.demonstration for i in load_interactions(directory, split=split, game=game)]
