"""SUMO recordings written in the INTERACTION raw track layout (a stand-in dataset).

:func:`record_samples` steps a running simulation (a connection passed in, libsumo or
traci, see :mod:`bridge.sim.engine`) and collects every vehicle's state after each
step; :func:`samples_to_tracks` turns those samples into INTERACTION rows at 10 Hz in the
dataset frame; :func:`write_tracks` writes them atomically.

Conversions (SUMO 1.28, DEVELOPERS.md):

* ``vehicle.getPosition`` is the *front-bumper centre*; the dataset's ``x, y`` are the
  vehicle centre: ``centre = front - length / 2 * (cos psi, sin psi)``.
* ``vehicle.getAngle`` is a navigation angle in degrees (0 = north, clockwise);
  the dataset's ``psi_rad`` is mathematical (0 = east, counter-clockwise):
  ``psi = radians(90 - angle)``, wrapped to ``(-pi, pi]``.
* ``vx, vy = speed * (cos psi, sin psi)``.
* The shipped network is built with ``--offset.disable-normalization``: SUMO x/y are the
  dataset's x/y, no offset is applied.

Sampling. If SUMO runs with a step longer than the dataset's 100 ms (the scenario's
0.5 s), each vehicle's samples are interpolated linearly to the 10 Hz frames between two
consecutive steps. For positions this is exact, not an approximation: SUMO's default
Euler update moves a car along a straight segment at its new speed during the step
(``x' = x + v' dt``), so the 10 Hz points lie on the path SUMO integrates. Speeds and
headings are piecewise-constant in SUMO between steps; their interpolation is linear.
"""

from __future__ import annotations

import gzip
import math
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from bridge.data.tracks import FRAME_PERIOD_MS, RAW_COLUMNS
from qlk.atomic import write_atomic
from qlk.tables import frame_csv

__all__ = [
    "SAMPLE_COLUMNS",
    "Region",
    "VehicleSampler",
    "check_durations",
    "track_ids",
    "agent_type_of",
    "merge_region_mask",
    "record_samples",
    "samples_to_tracks",
    "write_tracks",
]

SAMPLE_COLUMNS: tuple[str, ...] = (
    "time",
    "vehicle",
    "x_front",
    "y_front",
    "angle_deg",
    "speed",
    "length",
    "width",
    "vclass",
)
"""Columns of :func:`record_samples`: time [s] after the step, SUMO vehicle id,
front-bumper position [m], SUMO angle [deg], speed [m/s], length and width [m], vClass."""

_TRUCKS = frozenset({"truck", "trailer", "delivery", "coach"})
_PERSONS = frozenset({"pedestrian", "bicycle"})


@dataclass(frozen=True)
class Region:
    """An axis-aligned box in the dataset frame; only vehicle centres inside are written."""

    x_min: float
    """[m]"""
    y_min: float
    """[m]"""
    x_max: float
    """[m]"""
    y_max: float
    """[m]"""

    def __post_init__(self) -> None:
        for f in ("x_min", "y_min", "x_max", "y_max"):
            if not math.isfinite(float(getattr(self, f))):
                raise ValueError(f"region.{f}: expected a finite number, got {getattr(self, f)}")
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(
                f"region: expected x_min < x_max and y_min < y_max, got "
                f"({self.x_min}, {self.y_min}, {self.x_max}, {self.y_max})"
            )

    @classmethod
    def parse(cls, text: str) -> Region:
        """``"XMIN,YMIN,XMAX,YMAX"`` -> :class:`Region` (``ValueError`` names the field)."""
        parts = [p.strip() for p in str(text).split(",")]
        if len(parts) != 4:
            raise ValueError(f"region: expected XMIN,YMIN,XMAX,YMAX, got {text!r}")
        try:
            vals = [float(p) for p in parts]
        except ValueError:
            raise ValueError(
                f"region: expected four numbers XMIN,YMIN,XMAX,YMAX, got {text!r}"
            ) from None
        return cls(*vals)

    def contains(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Boolean mask of points inside the box (borders included)."""
        return (x >= self.x_min) & (x <= self.x_max) & (y >= self.y_min) & (y <= self.y_max)


def agent_type_of(vclass: str) -> str:
    """INTERACTION ``agent_type`` of a SUMO vClass (``car``, ``truck``, ``bus``, ...)."""
    if vclass == "bus":
        return "bus"
    if vclass in _TRUCKS:
        return "truck"
    if vclass in _PERSONS:
        return "pedestrian/bicycle"
    return "car"


class VehicleSampler:
    """Collects every vehicle's state from a connection, one call per step.

    Args:
        conn: a started SUMO connection (``vehicle`` domain, ``time()``; optionally
            ``simulation.getCollisions``).
        start: [s] simulation time that becomes ``time = 0`` of the samples.
        on_new_vehicle: called as ``on_new_vehicle(conn, vehicle_id)`` once per vehicle
            by :meth:`announce`, e.g. to set driver parameters.
    """

    def __init__(
        self,
        conn: Any,
        *,
        start: float,
        on_new_vehicle: Callable[[Any, str], None] | None = None,
    ) -> None:
        self.conn = conn
        self.start = float(start)
        self.on_new_vehicle = on_new_vehicle
        self.collisions = 0
        self._seen: set[str] = set()
        self._static: dict[str, tuple[float, float, str]] = {}
        self._rows: list[tuple[float, str, float, float, float, float, float, float, str]] = []

    def announce(self) -> None:
        """Call ``on_new_vehicle`` for vehicles not seen before."""
        if self.on_new_vehicle is None:
            return
        for vid in self.conn.vehicle.getIDList():
            if vid not in self._seen:
                self._seen.add(vid)
                self.on_new_vehicle(self.conn, str(vid))

    def count_collisions(self) -> None:
        """Add SUMO's collision events of the last step to :attr:`collisions`."""
        sim = getattr(self.conn, "simulation", None)
        if sim is not None:
            self.collisions += len(sim.getCollisions())

    def sample(self) -> None:
        """Store the current state of every vehicle."""
        veh = self.conn.vehicle
        t = round(float(self.conn.time()) - self.start, 6)
        for vid in veh.getIDList():
            if vid not in self._static:
                self._static[vid] = (
                    float(veh.getLength(vid)),
                    float(veh.getWidth(vid)),
                    str(veh.getVehicleClass(vid)),
                )
            length, width, vclass = self._static[vid]
            x, y = veh.getPosition(vid)
            self._rows.append(
                (
                    t,
                    str(vid),
                    float(x),
                    float(y),
                    float(veh.getAngle(vid)),
                    float(veh.getSpeed(vid)),
                    length,
                    width,
                    vclass,
                )
            )

    def frame(self) -> pd.DataFrame:
        """The samples so far (columns :data:`SAMPLE_COLUMNS`; ``attrs["collisions"]``)."""
        samples = pd.DataFrame.from_records(self._rows, columns=list(SAMPLE_COLUMNS))
        samples.attrs["collisions"] = self.collisions
        return samples


def record_samples(
    conn: Any,
    *,
    duration: float,
    warmup: float = 0.0,
    on_new_vehicle: Callable[[Any, str], None] | None = None,
) -> pd.DataFrame:
    """Step a running simulation and collect every vehicle's state after each step.

    Args:
        conn: a started SUMO connection with ``step()``, ``time()``, ``step_length()`` and
            the ``vehicle`` domain (:class:`bridge.sim.engine.SumoConnection`).
        duration: [s] recorded time after the warm-up.
        warmup: [s] simulated first without recording (the network fills with traffic).
        on_new_vehicle: called as ``on_new_vehicle(conn, vehicle_id)`` once per vehicle,
            in the step it is first seen (also during the warm-up), e.g. to set driver
            parameters.

    Returns:
        Samples with columns :data:`SAMPLE_COLUMNS`; ``time`` is relative to the end of
        the warm-up (the state at ``time = 0`` is included). ``samples.attrs["collisions"]``
        counts SUMO's collision events (``simulation.getCollisions``) in the recorded steps.

    Raises:
        ValueError: non-positive ``duration`` or negative ``warmup``.
    """
    check_durations(duration, warmup)
    dt = float(conn.step_length())
    t0 = float(conn.time())
    sampler = VehicleSampler(conn, start=t0 + warmup, on_new_vehicle=on_new_vehicle)
    sampler.announce()
    while conn.time() < t0 + warmup - 1e-9:
        conn.step()
        sampler.announce()
    sampler.start = float(conn.time())
    for k in range(int(round(duration / dt)) + 1):
        if k > 0:
            conn.step()
            sampler.announce()
            sampler.count_collisions()
        sampler.sample()
    return sampler.frame()


def check_durations(duration: float, warmup: float) -> None:
    """``ValueError`` naming the field unless ``duration > 0`` and ``warmup >= 0`` [s]."""
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f"duration: expected a positive number of seconds, got {duration}")
    if not (math.isfinite(warmup) and warmup >= 0):
        raise ValueError(f"warmup: expected >= 0 s, got {warmup}")


def track_ids(samples: pd.DataFrame) -> dict[str, int]:
    """Track id of every SUMO vehicle: 1, 2, ... in order of first appearance (ties by id)."""
    if samples.empty:
        return {}
    frames = np.rint(samples["time"].to_numpy(dtype=float) * 10.0).astype(np.int64)
    first = (
        pd.DataFrame({"vehicle": samples["vehicle"].to_numpy(), "frame": frames})
        .groupby("vehicle", sort=False)["frame"]
        .min()
        .reset_index()
        .sort_values(["frame", "vehicle"], kind="stable")
    )
    return {str(v): k + 1 for k, v in enumerate(first["vehicle"])}


def samples_to_tracks(
    samples: pd.DataFrame,
    *,
    region: Region | None = None,
) -> pd.DataFrame:
    """INTERACTION raw-layout rows at 10 Hz from SUMO samples.

    Args:
        samples: :func:`record_samples` output (any step that is a multiple of 100 ms).
        region: keep only rows whose vehicle centre lies in this box (default: all).

    Returns:
        Columns :data:`~bridge.data.tracks.RAW_COLUMNS`, sorted by ``track_id, frame_id``.
        Track ids are 1, 2, ... in order of first appearance (ties by SUMO id);
        ``frame_id = round(time / 0.1 s)``, ``timestamp_ms = 100 * frame_id``.

    Raises:
        ValueError: missing columns, or sample times not on the 100 ms grid.
    """
    missing = [c for c in SAMPLE_COLUMNS if c not in samples.columns]
    if missing:
        raise ValueError(f"samples: missing column(s) {', '.join(missing)}")
    if samples.empty:
        return pd.DataFrame({c: pd.Series(dtype=float) for c in RAW_COLUMNS})
    period = FRAME_PERIOD_MS / 1000.0
    frames_f = samples["time"].to_numpy(dtype=float) / period
    frames = np.rint(frames_f).astype(np.int64)
    if np.any(np.abs(frames_f - frames) > 1e-6):
        raise ValueError("samples.time: not on the 100 ms grid (the SUMO step must be k * 0.1 s)")
    df = samples.assign(frame=frames)
    ids = track_ids(samples)
    psi = np.radians(90.0 - df["angle_deg"].to_numpy(dtype=float))
    half = df["length"].to_numpy(dtype=float) / 2.0
    df = df.assign(
        track_id=df["vehicle"].map(ids).astype(np.int64),
        psi=psi,
        xc=df["x_front"].to_numpy(dtype=float) - half * np.cos(psi),
        yc=df["y_front"].to_numpy(dtype=float) - half * np.sin(psi),
    )
    out: list[pd.DataFrame] = []
    for tid, g in df.sort_values(["track_id", "frame"]).groupby("track_id", sort=True):
        f = g["frame"].to_numpy()
        grid = np.arange(f[0], f[-1] + 1, dtype=np.int64)
        heading = np.unwrap(g["psi"].to_numpy())

        def interp(col: np.ndarray, grid: np.ndarray = grid, f: np.ndarray = f) -> np.ndarray:
            return np.interp(grid, f, col)

        h = interp(heading)
        v = interp(g["speed"].to_numpy(dtype=float))
        out.append(
            pd.DataFrame(
                {
                    "track_id": int(tid),
                    "frame_id": grid,
                    "timestamp_ms": grid * FRAME_PERIOD_MS,
                    "agent_type": agent_type_of(str(g["vclass"].iloc[0])),
                    "x": interp(g["xc"].to_numpy()),
                    "y": interp(g["yc"].to_numpy()),
                    "vx": v * np.cos(h),
                    "vy": v * np.sin(h),
                    "psi_rad": np.angle(np.exp(1j * h)),
                    "length": float(g["length"].iloc[0]),
                    "width": float(g["width"].iloc[0]),
                }
            )
        )
    tracks = pd.concat(out, ignore_index=True)
    if region is not None:
        tracks = tracks[region.contains(tracks["x"].to_numpy(), tracks["y"].to_numpy())]
        tracks = tracks.reset_index(drop=True)
    return tracks[list(RAW_COLUMNS)]


def merge_region_mask(tracks: pd.DataFrame, zone: Any, *, margin: float = 0.5) -> np.ndarray:
    """Rows whose centre lies on the merge's two lanes (for small recordings).

    The band of the merge frame from the ending lane's outer edge to the target lane's outer
    edge (``lat`` from ``-w_e / 2`` to ``lane_offset + w_t / 2``, ``w_e``, ``w_t`` the
    largest widths of the zone's ending and target lanes) over ``zone.s_range``, widened by
    ``margin`` [m]. Cars in other lanes (on DR_CHN_Merging_ZS the median lane and the
    westbound carriageway) are left out; a car changing into the band appears from then on.

    Args:
        tracks: rows with ``x, y`` [m] in the dataset frame.
        zone: a ``sumo_scenarios.MergeZone``.
        margin: [m] widening on every side.

    Returns:
        Boolean mask ``[len(tracks)]``.
    """
    if len(tracks) == 0:
        return np.zeros(0, dtype=bool)
    widths = {lane.id: float(lane.width) for lane in zone.lanes}
    w_e = max(widths.get(i, 0.0) for i in zone.ending_lanes)
    w_t = max(widths.get(i, 0.0) for i in zone.target_lanes)
    lo, hi = -w_e / 2.0, float(zone.lane_offset) + w_t / 2.0
    sl = zone.project(tracks[["x", "y"]].to_numpy(dtype=float))
    s_min, s_max = zone.s_range
    return (
        (sl[:, 0] >= s_min - margin)
        & (sl[:, 0] <= s_max + margin)
        & (sl[:, 1] >= lo - margin)
        & (sl[:, 1] <= hi + margin)
    )


def _format(tracks: pd.DataFrame) -> str:
    cols: Sequence[str] = RAW_COLUMNS
    missing = [c for c in cols if c not in tracks.columns]
    if missing:
        raise ValueError(f"tracks: missing column(s) {', '.join(missing)}")
    t = tracks[list(cols)].copy()
    for c in ("x", "y", "vx", "vy", "psi_rad"):
        t[c] = t[c].map(lambda v: f"{v:.3f}")
    for c in ("length", "width"):
        t[c] = t[c].map(lambda v: f"{v:.2f}")
    return frame_csv(t).replace("-0.000", "0.000")


def write_tracks(tracks: pd.DataFrame, path: str | os.PathLike[str]) -> Path:
    """Write track rows atomically (temp file in the same directory, then ``os.replace``).

    A name ending in ``.gz`` is gzip-compressed (with a zero mtime, so that the bytes
    depend only on the content). Floats are written with 3 decimals (length and width 2),
    as in the dataset.

    Returns:
        The written path.
    """
    data = _format(tracks).encode()
    if Path(path).name.endswith(".gz"):
        data = gzip.compress(data, compresslevel=9, mtime=0)
    return write_atomic(path, data)
