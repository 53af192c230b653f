"""The rules a track file must keep (:func:`bridge.data.tracks.read_track_file`).

The layouts and their columns, the values the dataset allows, and one check per rule; each
check notes the CSV lines that break it in a :class:`_Problems`, which raises one
:class:`ValueError` naming the file and the lines.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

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

    def add_each(self, mask: np.ndarray, lines: np.ndarray, message: Callable[[int], str]
                 ) -> None:
        """A problem at ``lines[i]`` for every ``i`` where ``mask`` holds.

        The first :data:`MAX_REPORTED` get ``message(i)``, the others are counted.
        """
        hits = np.flatnonzero(mask)
        for i in hits[:MAX_REPORTED]:
            self.add(lines[i : i + 1], message(int(i)))
        self.total += max(0, int(hits.size) - MAX_REPORTED)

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



def _check_agent_types(
    agent_type: np.ndarray, layout: tuple[str, ...], lines: np.ndarray, problems: _Problems
) -> tuple[np.ndarray, np.ndarray]:
    """Missing and unknown agent types, vehicles in a person file; ``(vulnerable, vehicle)``."""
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
    return vulnerable, is_vehicle


def _numeric_columns(
    text: dict[str, Any], layout: tuple[str, ...], vulnerable: np.ndarray, lines: np.ndarray,
    problems: _Problems,
) -> dict[str, np.ndarray]:  # fmt: skip
    """Every integer and float column as numbers (missing, non-numeric, non-finite noted)."""
    n = lines.shape[0]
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
    return values


def _track_ids(
    track_txt: np.ndarray, vulnerable: np.ndarray, lines: np.ndarray, problems: _Problems
) -> np.ndarray:
    """The track ids as labels (``P`` prefix of vulnerable road users kept), bad ones noted."""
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
    return np.array([_track_label(t, v) for t, v in zip(track_txt, tnum)], dtype=object)


def _check_values(
    values: dict[str, np.ndarray], is_vehicle: np.ndarray, lines: np.ndarray,
    problems: _Problems, *, max_speed: float, max_length: float, max_width: float,
) -> None:  # fmt: skip
    """Frames, timestamps, speeds and vehicle sizes within their physical ranges."""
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
    bad_len = is_vehicle & ((length <= 0) | (length > max_length))
    bad_wid = is_vehicle & ((width <= 0) | (width > max_width))
    problems.add(
        lines[bad_len], f"implausible vehicle length (expected 0 < length <= {max_length:g} m)"
    )
    problems.add(
        lines[bad_wid], f"implausible vehicle width (expected 0 < width <= {max_width:g} m)"
    )


def _check_duplicates(df: pd.DataFrame, lines: np.ndarray, problems: _Problems) -> None:
    """A (case, track, frame) given twice, with the line of its first row."""
    dup = df.duplicated(["case_id", "track_id", "frame_id"], keep="first").to_numpy()
    if not dup.any():
        return
    first = df.drop_duplicates(["case_id", "track_id", "frame_id"], keep="first")
    first_line = first.set_index(["case_id", "track_id", "frame_id"])["line"]

    def message(idx: int) -> str:
        key = (df.at[idx, "case_id"], df.at[idx, "track_id"], df.at[idx, "frame_id"])
        return (f"duplicate (track_id {key[1]}, frame_id {key[2]}"
                + (f", case_id {key[0]}" if key[0] >= 0 else "")
                + f"), first at line {int(first_line.loc[key])}")  # fmt: skip

    problems.add_each(dup, lines, message)


def _check_sequences(df: pd.DataFrame, problems: _Problems, *, max_speed: float) -> None:
    """Consecutive frames of a track (sorted ``df``): timestamps in step, no jumps."""
    same = (df["case_id"].to_numpy()[1:] == df["case_id"].to_numpy()[:-1]) & (
        df["track_id"].to_numpy()[1:] == df["track_id"].to_numpy()[:-1]
    )
    dframe = np.diff(df["frame_id"].to_numpy())
    dts = np.diff(df["timestamp_ms"].to_numpy())
    ln = df["line"].to_numpy()[1:]
    prev_ln = df["line"].to_numpy()[:-1]
    bad_ts = same & (dts != FRAME_PERIOD_MS * dframe)
    problems.add_each(bad_ts, ln, lambda i: (
        f"timestamp_ms step {int(dts[i])} ms for a frame_id step of {int(dframe[i])} "
        f"(expected {FRAME_PERIOD_MS} ms per frame; previous frame at line {int(prev_ln[i])})"))
    dt = dframe * (FRAME_PERIOD_MS / 1000.0)
    dist = np.hypot(np.diff(df["x"].to_numpy()), np.diff(df["y"].to_numpy()))
    with np.errstate(divide="ignore", invalid="ignore"):
        jump_speed = np.where(dt > 0, dist / np.where(dt > 0, dt, 1.0), 0.0)
    jump = same & ~bad_ts & (jump_speed > max_speed)
    problems.add_each(jump, ln, lambda i: (
        f"physically impossible jump of {dist[i]:.2f} m in {dt[i]:.1f} s "
        f"({jump_speed[i]:.1f} m/s > {max_speed:g} m/s) from line {int(prev_ln[i])}"))
