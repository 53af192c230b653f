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

RAW_COLUMNS: tuple[str, ...] = (
    "track_id",
    "frame_id",
    "timestamp_ms",
    "agent_type",
    "x",
    "y",
    "vx",
    "vy",
    "psi_rad",
    "length",
    "width",
)
"""Columns of a raw INTERACTION recording (10 Hz)."""
CASE_COLUMNS: tuple[str, ...] = ("case_id", *RAW_COLUMNS)
"""Columns of a v1.2 train/val file."""
_SHAPE_COLUMNS = ("psi_rad", "length", "width")
_PERSON_COLUMNS = tuple(c for c in RAW_COLUMNS if c not in _SHAPE_COLUMNS)

FRAME_PERIOD_MS = 100  # [ms] the dataset's 10 Hz frame period
MAX_REPORTED = 10
"""At most this many problems are listed in one error message."""

VEHICLE_TYPES: frozenset[str] = frozenset({"car", "truck", "bus"})
"""Agent types that can take part in merge pairs."""
VULNERABLE_TYPES: frozenset[str] = frozenset({"pedestrian/bicycle", "pedestrian", "bicycle"})
"""Known agent types that are kept out of merge pairs (not an error)."""

RECORDING_SIDE_FILES: tuple[str, ...] = ("controlled_pairs.csv", "controlled_steps.csv")
"""Files of a ``record --drivers`` recording that are not track files (the controlled pairs
and the controllers' own log, :mod:`bridge.data.controlled`)."""
TRACK_FRAME_COLUMNS: tuple[str, ...] = ("source", "case_id", *RAW_COLUMNS, "is_vehicle", "line")
"""Columns of the frame returned by the readers (``line`` = CSV line in ``source``)."""

_MISSING = frozenset({"", "nan", "NaN", "NAN", "NA", "N/A", "null", "NULL", "None"})
_INT_COLUMNS = ("case_id", "frame_id", "timestamp_ms")
_FLOAT_COLUMNS = ("x", "y", "vx", "vy", "psi_rad", "length", "width")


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


def _is_int_like(values: np.ndarray) -> np.ndarray:
    with np.errstate(invalid="ignore"):
        return np.isfinite(values) & (np.floor(values) == values)


class _Problems:
    """Collects (line, message) pairs of one file."""

    def __init__(self) -> None:
        self.items: list[tuple[int, str]] = []
        self.total = 0

    def add(self, lines: np.ndarray, message: str) -> None:
        lines = np.asarray(lines)
        self.total += int(lines.size)
        for line in lines[:MAX_REPORTED]:
            self.items.append((int(line), message))

    def raise_if_any(self, path: Path) -> None:
        if not self.items:
            return
        items = sorted(self.items)
        shown = [f"{path}: line {line}: {msg}" for line, msg in items[:MAX_REPORTED]]
        more = self.total - len(shown)
        tail = f"\n  ... and {more} more problem(s)" if more > 0 else ""
        raise ValueError(f"{path}: {self.total} problem(s) found\n  " + "\n  ".join(shown) + tail)


def _track_label(text: str, value: float) -> str:
    """Canonical track id: ``"12"`` for vehicles, ``"P12"`` for prefixed persons."""
    if not np.isfinite(value):
        return text
    prefix = "P" if text[:1] in ("P", "p") else ""
    return f"{prefix}{int(value)}"


def _read_raw(path: Path) -> pd.DataFrame:
    try:
        return pd.read_csv(
            path,
            dtype=str,
            na_filter=False,
            skip_blank_lines=False,
            skipinitialspace=True,
            compression="infer",
        )
    except pd.errors.EmptyDataError:
        raise ValueError(f"{path}: line 1: empty file (no header)") from None
    except pd.errors.ParserError as exc:
        raise ValueError(f"{path}: malformed CSV: {exc}") from None
    except UnicodeDecodeError as exc:
        raise ValueError(f"{path}: not a text CSV file ({exc.reason})") from None
    except (OSError, EOFError) as exc:
        raise ValueError(f"{path}: cannot read: {exc}") from None


def _check_columns(path: Path, header: Sequence[str]) -> tuple[str, ...]:
    header = tuple(str(c).strip() for c in header)
    candidates = (CASE_COLUMNS, RAW_COLUMNS, ("case_id", *_PERSON_COLUMNS), _PERSON_COLUMNS)
    for layout in candidates:
        if set(header) == set(layout) and len(header) == len(layout):
            return layout
    expected = CASE_COLUMNS if "case_id" in header else RAW_COLUMNS
    missing = [c for c in expected if c not in header]
    extra = [c for c in header if c not in expected]
    parts = []
    if missing:
        parts.append(f"missing column(s) {', '.join(missing)}")
    if extra:
        parts.append(f"extra column(s) {', '.join(extra)}")
    if not parts:  # duplicated names
        parts.append("duplicated column names")
    raise ValueError(
        f"{path}: line 1: {'; '.join(parts)} (expected {','.join(expected)}, "
        f"or the same with a leading case_id)"
    )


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
    missing_type = np.isin(agent_type, list(_MISSING))
    problems.add(lines[missing_type], "missing value in column agent_type")
    known = np.isin(agent_type, sorted(VEHICLE_TYPES | VULNERABLE_TYPES))
    unknown = ~known & ~missing_type
    for kind in sorted(set(agent_type[unknown].tolist())):
        problems.add(
            lines[unknown & (agent_type == kind)],
            f"unknown agent_type {kind!r} (known: "
            f"{', '.join(sorted(VEHICLE_TYPES | VULNERABLE_TYPES))})",
        )
    vulnerable = np.isin(agent_type, sorted(VULNERABLE_TYPES))
    is_vehicle = np.isin(agent_type, sorted(VEHICLE_TYPES))
    if layout in (_PERSON_COLUMNS, ("case_id", *_PERSON_COLUMNS)):
        bad = ~vulnerable & ~missing_type & known
        problems.add(
            lines[bad],
            "vehicle row in a person track file (columns psi_rad, length, width missing)",
        )

    values: dict[str, np.ndarray] = {}
    for col in (*_INT_COLUMNS, *_FLOAT_COLUMNS):
        if col not in layout:
            values[col] = np.full(n, -1.0 if col == "case_id" else np.nan)
            continue
        s = np.asarray(text[col], dtype=object)
        miss = np.isin(s, list(_MISSING))
        num = pd.to_numeric(pd.Series(np.where(miss, "nan", s)), errors="coerce").to_numpy(
            dtype=np.float64
        )
        nonnum = ~miss & np.isnan(num)
        problems.add(lines[nonnum], f"non-numeric value in column {col}")
        allowed_missing = vulnerable if col in _SHAPE_COLUMNS else np.zeros(n, dtype=bool)
        problems.add(lines[miss & ~allowed_missing], f"missing value (NaN) in column {col}")
        problems.add(lines[np.isinf(num)], f"non-finite value in column {col}")
        if col in _INT_COLUMNS:
            ok = miss | nonnum | np.isinf(num) | _is_int_like(num)
            problems.add(lines[~ok], f"non-integer value in column {col}")
        values[col] = num

    track_txt = np.asarray(text["track_id"], dtype=object)
    tmiss = np.isin(track_txt, list(_MISSING))
    problems.add(lines[tmiss], "missing value (NaN) in column track_id")
    stripped = np.array(
        [t[1:] if (v and t[:1] in ("P", "p")) else t for t, v in zip(track_txt, vulnerable)],
        dtype=object,
    )
    tnum = pd.to_numeric(pd.Series(np.where(tmiss, "nan", stripped)), errors="coerce").to_numpy(
        dtype=np.float64
    )
    tbad = ~tmiss & ~_is_int_like(tnum)
    problems.add(lines[tbad], "non-numeric or non-integer value in column track_id")
    track_id = np.array(
        [_track_label(t, v) for t, v in zip(track_txt, tnum)],
        dtype=object,
    )
    problems.raise_if_any(p)  # the remaining checks need clean values

    case_id = values["case_id"].astype(np.int64)
    frame = values["frame_id"].astype(np.int64)
    ts = values["timestamp_ms"].astype(np.int64)
    problems.add(lines[frame < 0], "negative frame_id")
    problems.add(lines[ts < 0], "negative timestamp_ms")
    off_grid = ts % FRAME_PERIOD_MS != 0
    problems.add(lines[off_grid], f"timestamp_ms not on the {FRAME_PERIOD_MS} ms grid")
    speed = np.hypot(values["vx"], values["vy"])
    problems.add(
        lines[speed > max_speed],
        f"physically impossible speed hypot(vx, vy) > {max_speed:g} m/s",
    )
    length, width = values["length"], values["width"]
    veh = is_vehicle
    bad_len = veh & ((length <= 0) | (length > max_length))
    bad_wid = veh & ((width <= 0) | (width > max_width))
    problems.add(
        lines[bad_len], f"implausible vehicle length (expected 0 < length <= {max_length:g} m)"
    )
    problems.add(
        lines[bad_wid], f"implausible vehicle width (expected 0 < width <= {max_width:g} m)"
    )

    df = pd.DataFrame(
        {
            "source": str(p),
            "case_id": case_id,
            "track_id": pd.array(track_id.astype(str), dtype=object),
            "frame_id": frame,
            "timestamp_ms": ts,
            "agent_type": pd.array(agent_type.astype(str), dtype=object),
            "x": values["x"],
            "y": values["y"],
            "vx": values["vx"],
            "vy": values["vy"],
            "psi_rad": values["psi_rad"],
            "length": length,
            "width": width,
            "is_vehicle": is_vehicle,
            "line": lines,
        }
    )
    dup = df.duplicated(["case_id", "track_id", "frame_id"], keep="first").to_numpy()
    if dup.any():
        first = df.drop_duplicates(["case_id", "track_id", "frame_id"], keep="first")
        first_line = first.set_index(["case_id", "track_id", "frame_id"])["line"]
        for idx in np.flatnonzero(dup)[:MAX_REPORTED]:
            key = (df.at[idx, "case_id"], df.at[idx, "track_id"], df.at[idx, "frame_id"])
            problems.add(
                lines[idx : idx + 1],
                f"duplicate (track_id {key[1]}, frame_id {key[2]}"
                + (f", case_id {key[0]}" if key[0] >= 0 else "")
                + f"), first at line {int(first_line.loc[key])}",
            )
        problems.total += max(0, int(dup.sum()) - MAX_REPORTED)
        problems.raise_if_any(p)

    df = df.sort_values(["case_id", "track_id", "frame_id"], kind="stable").reset_index(drop=True)
    same = (df["case_id"].to_numpy()[1:] == df["case_id"].to_numpy()[:-1]) & (
        df["track_id"].to_numpy()[1:] == df["track_id"].to_numpy()[:-1]
    )
    dframe = np.diff(df["frame_id"].to_numpy())
    dts = np.diff(df["timestamp_ms"].to_numpy())
    ln = df["line"].to_numpy()[1:]
    prev_ln = df["line"].to_numpy()[:-1]
    bad_ts = same & (dts != FRAME_PERIOD_MS * dframe)
    for i in np.flatnonzero(bad_ts)[:MAX_REPORTED]:
        problems.add(
            ln[i : i + 1],
            f"timestamp_ms step {int(dts[i])} ms for a frame_id step of {int(dframe[i])} "
            f"(expected {FRAME_PERIOD_MS} ms per frame; previous frame at line {int(prev_ln[i])})",
        )
    problems.total += max(0, int(bad_ts.sum()) - MAX_REPORTED)
    dt = dframe * (FRAME_PERIOD_MS / 1000.0)
    dist = np.hypot(np.diff(df["x"].to_numpy()), np.diff(df["y"].to_numpy()))
    with np.errstate(divide="ignore", invalid="ignore"):
        jump_speed = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), 0.0)
    jump = same & ~bad_ts & (jump_speed > max_speed)
    for i in np.flatnonzero(jump)[:MAX_REPORTED]:
        problems.add(
            ln[i : i + 1],
            f"physically impossible jump of {dist[i]:.2f} m in {dt[i]:.1f} s "
            f"({jump_speed[i]:.1f} m/s > {max_speed:g} m/s) from line {int(prev_ln[i])}",
        )
    problems.total += max(0, int(jump.sum()) - MAX_REPORTED)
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
