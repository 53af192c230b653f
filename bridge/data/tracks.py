"""INTERACTION track files: reading and validation.

Two layouts are read (the INTERACTION dataset's own, see its format page):

* raw recordings ``track_id,frame_id,timestamp_ms,agent_type,x,y,vx,vy,psi_rad,length,width``
  at 10 Hz (m, m/s, rad), one recording per file;
* release v1.2 train/val files, the same columns after a leading ``case_id``; many short
  cases per file. Track ids of pedestrians/bicycles there may carry a ``P`` prefix.

Person track files (the raw layout without ``psi_rad,length,width``) are accepted when every
row is a pedestrian/bicycle.

The strict reader :func:`read_track_file` raises a :class:`ValueError` naming the file and
the CSV line (1-based, the header is line 1) of every problem it finds (up to
:data:`MAX_REPORTED`). The batch reader :func:`read_tracks` reads a directory, a file or a
glob, reports and skips bad files, and returns the rows of the good ones with a frozen
:class:`TrackReport`.

The returned frame has one row per (agent, frame) with the columns of
:data:`TRACK_FRAME_COLUMNS`; an agent is identified by ``(source, case_id, track_id)``
(``case_id`` is ``-1`` in the raw layout). ``is_vehicle`` is ``False`` for
pedestrians/bicycles, which extraction keeps out of merge pairs.
"""

from __future__ import annotations

import glob
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd

from bridge.data._track_checks import (
    CASE_COLUMNS,
    FRAME_PERIOD_MS,
    MAX_REPORTED,
    RAW_COLUMNS,
    RECORDING_SIDE_FILES,
    TRACK_FRAME_COLUMNS,
    VEHICLE_TYPES,
    VULNERABLE_TYPES,
    _check_agent_types,
    _check_columns,
    _check_duplicates,
    _check_sequences,
    _check_values,
    _numeric_columns,
    _Problems,
    _read_raw,
    _track_ids,
)

__all__ = [
    "CASE_COLUMNS",
    "FRAME_PERIOD_MS",
    "MAX_REPORTED",
    "RAW_COLUMNS",
    "RECORDING_SIDE_FILES",
    "TRACK_FRAME_COLUMNS",
    "VEHICLE_TYPES",
    "VULNERABLE_TYPES",
    "SkippedFile",
    "TrackReport",
    "find_track_files",
    "read_track_file",
    "read_tracks",
]


@dataclass(frozen=True)
class SkippedFile:
    """A track file the batch reader skipped."""

    path: str
    """The file."""
    error: str
    """Why it was skipped (the strict reader's message)."""


@dataclass(frozen=True)
class TrackReport:
    """Summary of a batch read."""

    files_used: tuple[str, ...]
    """Files whose rows were used, in reading order."""
    files_skipped: tuple[SkippedFile, ...]
    """Files reported and skipped."""
    rows_used: int
    """Rows of the used files (all agent types)."""
    vehicle_rows: int
    """Rows of vehicles (``VEHICLE_TYPES``)."""
    vulnerable_rows: int
    """Rows of pedestrians/bicycles (kept out of merge pairs)."""
    agents: int
    """Distinct agents ``(source, case_id, track_id)`` in the used rows."""

    def __post_init__(self) -> None:
        for name in ("rows_used", "vehicle_rows", "vulnerable_rows", "agents"):
            if int(getattr(self, name)) < 0:
                raise ValueError(f"{name}: expected >= 0, got {getattr(self, name)}")
        if self.vehicle_rows + self.vulnerable_rows != self.rows_used:
            raise ValueError("rows_used: must equal vehicle_rows + vulnerable_rows")

    def summary(self) -> str:
        """One paragraph for the command line."""
        lines = [
            f"tracks: used {self.rows_used} rows ({self.vehicle_rows} vehicle, "
            f"{self.vulnerable_rows} pedestrian/bicycle, {self.agents} agents) "
            f"from {len(self.files_used)} file(s); skipped {len(self.files_skipped)} file(s)"
        ]
        for skipped in self.files_skipped:
            lines.append(f"  skipped {skipped.error}")
        return "\n".join(lines)


def find_track_files(path: str | os.PathLike[str]) -> list[Path]:
    """The track files named by ``path``: a directory, a single file or a glob.

    A directory yields its ``*.csv`` and ``*.csv.gz`` files (recursively), sorted by path,
    except the side files a ``record --drivers`` run writes beside its tracks
    (:data:`RECORDING_SIDE_FILES`).

    Raises:
        FileNotFoundError: nothing matches.
    """
    p = Path(path)
    if p.is_dir():
        files = sorted(
            f
            for f in p.rglob("*")
            if f.is_file()
            and f.name.endswith((".csv", ".csv.gz"))
            and f.name not in RECORDING_SIDE_FILES
        )
        if not files:
            raise FileNotFoundError(f"tracks: no *.csv or *.csv.gz files in directory {p}")
        return files
    if p.is_file():
        return [p]
    matches = sorted(Path(m) for m in glob.glob(str(path), recursive=True) if Path(m).is_file())
    if not matches:
        raise FileNotFoundError(f"tracks: no file matches {path}")
    return matches


def read_track_file(
    path: str | os.PathLike[str],
    *,
    max_speed: float = 60.0,
    max_length: float = 30.0,
    max_width: float = 5.0,
) -> pd.DataFrame:
    """Read and validate one INTERACTION track file (strict).

    Args:
        path: a ``.csv`` or ``.csv.gz`` file in one of the layouts of the module docstring.
        max_speed: [m/s] speeds ``hypot(vx, vy)`` and position jumps between consecutive
            frames of a track (distance / time) above this are physically impossible.
        max_length: [m] largest plausible vehicle length.
        max_width: [m] largest plausible vehicle width.

    Returns:
        One row per (agent, frame), columns :data:`TRACK_FRAME_COLUMNS`, sorted by
        ``case_id, track_id, frame_id``.

    Raises:
        ValueError: the file breaks a rule; the message names the file and every bad
            line (up to :data:`MAX_REPORTED`).
    """
    p = Path(path)
    if not p.is_file():
        raise FileNotFoundError(f"tracks: no such file {p}")
    raw = _read_raw(p)
    layout = _check_columns(p, list(raw.columns))
    raw.columns = [str(c).strip() for c in raw.columns]
    n = len(raw)
    lines = np.arange(n, dtype=np.int64) + 2
    problems = _Problems()
    text = {
        c: raw[c].astype(str).str.strip().to_numpy() if c in raw else None for c in CASE_COLUMNS
    }
    agent_type = np.asarray(text["agent_type"], dtype=object)
    vulnerable, is_vehicle = _check_agent_types(agent_type, layout, lines, problems)
    values = _numeric_columns(text, layout, vulnerable, lines, problems)
    track_id = _track_ids(np.asarray(text["track_id"], dtype=object), vulnerable, lines,
                          problems)  # fmt: skip
    problems.raise_if_any(p)  # the remaining checks need clean values
    _check_values(values, is_vehicle, lines, problems, max_speed=max_speed,
                  max_length=max_length, max_width=max_width)  # fmt: skip
    df = pd.DataFrame(
        {
            "source": str(p),
            "case_id": values["case_id"].astype(np.int64),
            "track_id": pd.array(track_id.astype(str), dtype=object),
            "frame_id": values["frame_id"].astype(np.int64),
            "timestamp_ms": values["timestamp_ms"].astype(np.int64),
            "agent_type": pd.array(agent_type.astype(str), dtype=object),
            "x": values["x"],
            "y": values["y"],
            "vx": values["vx"],
            "vy": values["vy"],
            "psi_rad": values["psi_rad"],
            "length": values["length"],
            "width": values["width"],
            "is_vehicle": is_vehicle,
            "line": lines,
        }
    )
    _check_duplicates(df, lines, problems)
    problems.raise_if_any(p)
    df = df.sort_values(["case_id", "track_id", "frame_id"], kind="stable").reset_index(drop=True)
    _check_sequences(df, problems, max_speed=max_speed)
    problems.raise_if_any(p)
    return df


def read_tracks(
    path: str | os.PathLike[str] | Sequence[str | os.PathLike[str]],
    *,
    max_speed: float = 60.0,
    max_length: float = 30.0,
    max_width: float = 5.0,
) -> tuple[pd.DataFrame, TrackReport]:
    """Read every track file named by ``path``, reporting and skipping bad ones.

    Args:
        path: a directory, a file, a glob, or a sequence of those.
        max_speed: see :func:`read_track_file`.
        max_length: see :func:`read_track_file`.
        max_width: see :func:`read_track_file`.

    Returns:
        ``(tracks, report)``: the rows of all good files (columns :data:`TRACK_FRAME_COLUMNS`,
        in file order) and the summary.

    Raises:
        FileNotFoundError: ``path`` names no file.
    """
    paths = [path] if isinstance(path, (str, os.PathLike)) else list(path)
    files: list[Path] = []
    for one in paths:
        files.extend(find_track_files(one))
    frames: list[pd.DataFrame] = []
    used: list[str] = []
    skipped: list[SkippedFile] = []
    for f in files:
        try:
            df = read_track_file(f, max_speed=max_speed, max_length=max_length, max_width=max_width)
        except ValueError as exc:
            skipped.append(SkippedFile(path=str(f), error=str(exc)))
            continue
        frames.append(df)
        used.append(str(f))
    if frames:
        tracks = pd.concat(frames, ignore_index=True)
    else:
        tracks = pd.DataFrame({c: pd.Series(dtype=object) for c in TRACK_FRAME_COLUMNS})
    vehicle_rows = int(tracks["is_vehicle"].astype(bool).sum()) if len(tracks) else 0
    agents = (
        int(tracks[["source", "case_id", "track_id"]].drop_duplicates().shape[0])
        if len(tracks)
        else 0
    )
    report = TrackReport(
        files_used=tuple(used),
        files_skipped=tuple(skipped),
        rows_used=len(tracks),
        vehicle_rows=vehicle_rows,
        vulnerable_rows=len(tracks) - vehicle_rows,
        agents=agents,
    )
    return tracks, report
